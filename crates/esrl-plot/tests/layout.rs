//! Every kind of figure esrl draws, with the longest labels its callers give, passes the
//! layout check: no label leaves its canvas or overlaps another.

use esrl_env::{Environment, MiniGrid, Racetrack};
use esrl_plot::barchart::{Bar, BarChart};
use esrl_plot::curves::{CurveChart, Series};
use esrl_plot::mapview::{HeatValues, MapPanels, MapPicture, Panel};

const VARIANTS: [&str; 6] = ["DQN", "DQNPR", "EID^R_DQN", "EPR^R_DQN", "EID^G_DQN", "EPR^G_DQN"];

fn heat(n: usize, label: &str) -> HeatValues {
    HeatValues {
        values: (0..n).map(|i| i as f64 / n as f64 * 150.0 - 50.0).collect(),
        lo: -95.67,
        hi: 99.33,
        label: label.into(),
        diverging: false,
    }
}

#[test]
fn bar_charts_of_a_comparison_read() {
    for n in [1, 2, 6, 11] {
        let bars = (0..n)
            .map(|i| Bar {
                label: format!("{} (8)", VARIANTS[i % 6]),
                value: 40.0 + i as f64,
                lo: -12.5,
                hi: 61.25,
                marker: Some(57.0),
                seeds: (1..=8).map(|s| (s, 30.0 + s as f64)).collect(),
            })
            .collect();
        let chart = BarChart {
            title: "average goal probability, selected regions on river-deadend".into(),
            ylabel: "mean over seeds with 95 % t interval (exact quantile); marker: best seed".into(),
            bars,
            note: "method okamoto eps 0.05 kappa 0.05; 8 seeds per variant".into(),
        };
        assert_eq!(chart.layout_problems(), Vec::<String>::new(), "{n} bars");
    }
}

#[test]
fn learning_curves_with_every_series_of_a_map_read() {
    let series = VARIANTS
        .iter()
        .map(|v| {
            let label = if v.contains('^') { format!("{v} (8 seeds)") } else { format!("{v} (8 seeds, snapshots)") };
            let points = (1..=10).map(|k| (k as f64 * 10_000.0, 0.5, 0.4, 0.6)).collect();
            Series { label, points }
        })
        .collect();
    let chart = CurveChart {
        title: "Stage evaluations on river-deadend, objective G".into(),
        xlabel: "episode of the stage".into(),
        ylabel: "mean E over all regions: median and interquartile range over seeds".into(),
        series,
    };
    assert_eq!(chart.layout_problems(), Vec::<String>::new());
}

#[test]
fn heat_maps_and_panels_of_every_shipped_map_read() {
    let maze = Racetrack::load("maze", None).unwrap();
    let barto = Racetrack::load("barto-big", None).unwrap();
    let river = Racetrack::load("river-deadend", None).unwrap();
    let grid = MiniGrid::load(None, 6).unwrap();
    let maps: [(&dyn Fn() -> (String, usize), _, _, _); 4] = [
        (&|| (maze.name(), maze.n_regions()), maze.layout(), maze.region_cells(), maze.selected()),
        (&|| (barto.name(), barto.n_regions()), barto.layout(), barto.region_cells(), barto.selected()),
        (&|| (river.name(), river.n_regions()), river.layout(), river.region_cells(), river.selected()),
        (&|| (grid.name(), grid.n_regions()), grid.layout(), grid.region_cells(), grid.selected()),
    ];
    for (about, layout, cells, selected) in maps {
        let (name, n) = about();
        // A stage's evaluation map, with the title the stage files give it.
        let stage = MapPicture {
            layout,
            region_cells: cells,
            selected: Some(selected),
            heat: Some(heat(n, "E = normalised return")),
            title: vec![
                format!("EPR^G_DDQN on {name}: stage 10 after 100000 episodes"),
                "method clopper-pearson  eps 0.05  kappa 0.05".into(),
            ],
        };
        assert_eq!(stage.layout_problems(), Vec::<String>::new(), "{name}: stage map");
        // A check's heat map, with the title a results file gives it.
        let check = MapPicture {
            title: vec![
                format!("/work/runs/repro-racetrack/sweeps/racetrack-0/runs/{name}-epr-g-dqn-seed8/policy.safetensors"),
                format!("{name}: discounted return, exact, 606 regions"),
            ],
            heat: Some(heat(n, "discounted return (exact)")),
            ..stage.clone()
        };
        assert_eq!(check.layout_problems(), Vec::<String>::new(), "{name}: check map");
        // The map alone, with its legend.
        let plain = MapPicture { heat: None, title: vec![format!("{name}")], ..stage };
        assert_eq!(plain.layout_problems(), Vec::<String>::new(), "{name}: map");
        // A figure's panels: one per variant, and the paired differences.
        for k in [2, 4, 5, 6] {
            let panels = MapPanels {
                layout,
                region_cells: cells,
                selected: Some(selected),
                panels: VARIANTS[..k]
                    .iter()
                    .map(|v| Panel { caption: format!("{v} − DQN (8 seeds)"), values: vec![1.0; n] })
                    .collect(),
                scale: heat(n, "discounted return, mean over seeds"),
                title: vec![format!("Fig. 5: discounted return per region on {name}, mean over seeds; one scale")],
            };
            assert_eq!(panels.layout_problems(), Vec::<String>::new(), "{name}: {k} panels");
        }
    }
}
