//! The files of a comparison: `table.md` and `table.csv` (per map and variant: mean ± 95%
//! interval over seeds and each measure's best seed, for each of the paper's measures), the
//! paper's "best training" reading (`best.csv` and a section of `table.md`: per variant the
//! one training that is best by a criterion fixed in advance, with all its measures), every
//! run, and one bar chart per measure (PNG and SVG).
//!
//! Two best-of readings, labelled: the paper performs several trainings and reports "the
//! best result achieved". The per-measure best takes each measure's best seed on its own (the
//! largest value; the smallest for the variance of the per-region return), so it can mix
//! trainings in one row; the best training is one run, chosen by its variant's objective,
//! with all its measures.

use crate::write_atomic;
use esrl_check::stats::mean_interval;
use esrl_check::Method;
use esrl_plot::barchart::{Bar, BarChart};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// The measures of one run, in the order of [`MEASURES`].
#[derive(Clone, Debug)]
pub struct RunMeasures {
    /// Run directory.
    pub dir: String,
    /// Variant name (DQN, EID^G_DQN, ...).
    pub variant: String,
    /// Map or layout name.
    pub map: String,
    /// Seed.
    pub seed: u64,
    /// The measures.
    pub values: [f64; 5],
    /// The measure (index into [`MEASURES`]) that picks this variant's best training: what its
    /// objective optimises (goal probability for ^G variants, average return for ^R variants
    /// and the baselines), fixed before any result is seen.
    pub criterion: usize,
}

/// The paper's measures: file name, title, and whether higher is better.
pub const MEASURES: [(&str, &str, bool); 5] = [
    ("return_mean", "average return over the map", true),
    ("return_variance", "variance of the per-cell return", false),
    ("return_mean_selected", "average return, selected regions", true),
    ("goal_mean", "average goal probability", true),
    ("goal_mean_selected", "average goal probability, selected regions", true),
];

/// Per group and measure: mean, 95% interval, best value and its seed.
type MeasureStats = (f64, f64, f64, f64, u64);

/// Writes table.md, table.csv and the bar charts into `out`; returns the Markdown table.
/// `methods` are the checking methods used (the first names the charts' axis), `eps` and
/// `kappa` their precision.
/// The optimum over all policies on a map (value iteration, finite maps): the means of the
/// optimal goal probability and discounted return over all regions and over the selected.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapOptimum {
    /// Mean optimal return over the map.
    pub ret: f64,
    /// Mean optimal return over the selected regions.
    pub ret_selected: f64,
    /// Mean optimal goal probability over the map.
    pub goal: f64,
    /// Mean optimal goal probability over the selected regions.
    pub goal_selected: f64,
}

impl MapOptimum {
    /// The optimum's value of each of [`MEASURES`] (none for the variance, which the optimum
    /// does not judge).
    fn values(&self) -> [f64; 5] {
        [self.ret, f64::NAN, self.ret_selected, self.goal, self.goal_selected]
    }
}

/// `value / optimum`: the share of a positive optimum reached; NaN where the optimum is not
/// positive (a share of it would rank a worse policy higher) or not a number.
pub fn share(value: f64, optimum: f64) -> f64 {
    if optimum > 0.0 && optimum.is_finite() {
        value / optimum
    } else {
        f64::NAN
    }
}

/// Writes the comparison; `optimum` holds the optimum of each finite map, shown as a row of
/// its own and as each variant's share of it.
pub fn write_comparison(
    runs: &[RunMeasures],
    methods: &[Method],
    eps: f64,
    kappa: f64,
    optimum: &BTreeMap<String, MapOptimum>,
    out: &Path,
) -> std::io::Result<String> {
    // Group by (map, variant), in order of first appearance.
    let mut order: Vec<(String, String)> = Vec::new();
    let mut groups: BTreeMap<(String, String), Vec<&RunMeasures>> = BTreeMap::new();
    for r in runs {
        let key = (r.map.clone(), r.variant.clone());
        if !groups.contains_key(&key) {
            order.push(key.clone());
        }
        groups.entry(key).or_default().push(r);
    }
    let method = methods[0];
    let mut csv = String::from("map,variant,seeds,measure,mean,ci95_low,ci95_high,best,best_seed\n");
    let mut md = format!(
        "# esrl compare\n\nFinal policies checked with `{}`{}. Each cell: mean ± 95% interval over seeds (Student t), then in brackets each measure's best value over seeds: the largest, but for the variance of the per-region return the smallest (each measure's best seed on its own, so one row can mix trainings; see the best training per variant below for the paper's best-of reading).\n\n",
        methods.iter().map(|m| m.as_str()).collect::<Vec<_>>().join("`, `"),
        if method == Method::Exact { String::new() } else { format!(" (ε = {eps}, κ = {kappa})") }
    );
    let _ =
        writeln!(md, "| map | variant | seeds | {} |", MEASURES.iter().map(|m| m.1).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(md, "|---|---|---|{}", "---|".repeat(MEASURES.len()));
    let mut stats: BTreeMap<(String, String), Vec<MeasureStats>> = BTreeMap::new();
    for key in &order {
        let g = &groups[key];
        let mut cells = Vec::new();
        for (m, (name, _, higher_better)) in MEASURES.iter().enumerate() {
            let vals: Vec<f64> = g.iter().map(|r| r.values[m]).filter(|v| !v.is_nan()).collect();
            let mi = mean_interval(&vals);
            let (n, mean, half) = (mi.n, mi.mean, mi.half);
            let best = g.iter().filter(|r| !r.values[m].is_nan()).max_by(|x, y| {
                let o = x.values[m].total_cmp(&y.values[m]);
                if *higher_better {
                    o
                } else {
                    o.reverse()
                }
            });
            let (best_v, best_seed) = best.map_or((f64::NAN, 0), |r| (r.values[m], r.seed));
            let _ = writeln!(
                csv,
                "{},{},{},{name},{mean},{},{},{best_v},{best_seed}",
                key.0,
                key.1,
                n,
                mean - half,
                mean + half
            );
            cells.push(if n == 0 {
                "–".to_string()
            } else if n == 1 {
                format!("{mean:.4}")
            } else {
                format!("{mean:.4} ± {half:.4} [{best_v:.4}]")
            });
            stats.entry(key.clone()).or_default().push((mean, mean - half, mean + half, best_v, best_seed));
        }
        let _ = writeln!(md, "| {} | {} | {} | {} |", key.0, key.1, g.len(), cells.join(" | "));
        // The map's optimum after its last variant.
        let last_of_map = order.iter().rposition(|k| k.0 == key.0).is_some_and(|i| &order[i] == key);
        if let (true, Some(o)) = (last_of_map, optimum.get(&key.0)) {
            let cells: Vec<String> =
                o.values().iter().map(|v| if v.is_nan() { "–".into() } else { format!("{v:.4}") }).collect();
            let _ = writeln!(md, "| {} | *optimum (value iteration)* | – | {} |", key.0, cells.join(" | "));
            for ((name, _, _), v) in MEASURES.iter().zip(o.values()) {
                if !v.is_nan() {
                    let _ = writeln!(csv, "{},optimum,,{name},{v},{v},{v},{v},", key.0);
                }
            }
        }
    }
    if !optimum.is_empty() {
        md.push_str("\n## Share of the optimum\n\nPer variant, the mean over seeds of each run's share of the optimum on its map (value iteration on the MDP, `esrl optimal`): G/G* and R/R* over all regions and over the selected ones, and the calibration's score (G/G* + R/R*)/2 (`docs/decisions.md#baseline-calibration`); – where the optimum is not positive or there are no selected regions.\n\n| map | variant | seeds | R/R* | R/R*, selected | G/G* | G/G*, selected | score |\n|---|---|---|---|---|---|---|---|\n");
        for key in &order {
            let Some(o) = optimum.get(&key.0) else { continue };
            let g = &groups[key];
            let mean = |f: &dyn Fn(&RunMeasures) -> f64| {
                let v = g.iter().map(|r| f(r)).sum::<f64>() / g.len() as f64;
                if v.is_finite() {
                    format!("{v:.3}")
                } else {
                    "–".into()
                }
            };
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                key.0,
                key.1,
                g.len(),
                mean(&|r| share(r.values[0], o.ret)),
                mean(&|r| share(r.values[2], o.ret_selected)),
                mean(&|r| share(r.values[3], o.goal)),
                mean(&|r| share(r.values[4], o.goal_selected)),
                mean(&|r| (share(r.values[3], o.goal) + share(r.values[0], o.ret)) / 2.0)
            );
        }
    }
    let best_csv = best_training(&order, &groups, &mut md);
    let _ = writeln!(
        md,
        "\n## Runs\n\n| run | variant | seed | {} |\n|---|---|---|{}",
        MEASURES.iter().map(|m| m.0).collect::<Vec<_>>().join(" | "),
        "---|".repeat(MEASURES.len())
    );
    for r in runs {
        let values = r.values.iter().map(|v| format!("{v:.4}")).collect::<Vec<_>>().join(" | ");
        let _ = writeln!(md, "| {} | {} | {} | {values} |", r.dir, r.variant, r.seed);
    }
    write_atomic(&out.join("table.csv"), csv.as_bytes())?;
    write_atomic(&out.join("table.md"), md.as_bytes())?;
    write_atomic(&out.join("best.csv"), best_csv.as_bytes())?;
    for (m, (name, title, _)) in MEASURES.iter().enumerate() {
        let bars: Vec<Bar> = order
            .iter()
            .map(|key| {
                let (mean, lo, hi, best, _) = stats[key][m];
                let (lo, hi) = if lo.is_nan() { (mean, mean) } else { (lo, hi) };
                let label =
                    if order.iter().any(|k| k.0 != key.0) { format!("{} {}", key.0, key.1) } else { key.1.clone() };
                let seeds = groups[key].iter().map(|r| (r.seed, r.values[m])).collect();
                Bar { label, value: mean, lo, hi, marker: Some(best), seeds }
            })
            .collect();
        if bars.iter().all(|b| b.value.is_nan()) {
            continue;
        }
        let chart = BarChart {
            title: title.to_string(),
            ylabel: format!("{name} (method {})", method.as_str()),
            bars,
            note: "bar: mean over seeds; whiskers: 95% interval; dots: each seed, grey lines join one seed's runs; red square: each measure's best seed (largest; smallest for the variance)".into(),
        };
        write_atomic(&out.join(format!("{name}.png")), &chart.to_png())?;
        write_atomic(&out.join(format!("{name}.svg")), chart.to_svg().as_bytes())?;
    }
    Ok(md)
}

/// The paper's best-of reading, with the rule stated: per group, the one run that is best by
/// its criterion (ties: the first given), with all its measures. Appends a section to `md`;
/// returns `best.csv`.
fn best_training(
    order: &[(String, String)],
    groups: &BTreeMap<(String, String), Vec<&RunMeasures>>,
    md: &mut String,
) -> String {
    let mut csv = String::from("map,variant,seeds,criterion,run,seed");
    for m in MEASURES {
        let _ = write!(csv, ",{}", m.0);
    }
    csv.push('\n');
    let _ = writeln!(
        md,
        "\n## Best training per variant\n\nThe paper reports the best of several trainings. Rule, fixed in advance: per variant, the one training with the highest value of what its objective optimises (goal probability for ^G variants, average return for ^R variants and the baselines); all its measures in one row.\n\n| map | variant | seeds | chosen by | run | seed | {} |\n|---|---|---|---|---|---|{}",
        MEASURES.iter().map(|m| m.1).collect::<Vec<_>>().join(" | "),
        "---|".repeat(MEASURES.len())
    );
    for key in order {
        let g = &groups[key];
        let c = g[0].criterion;
        let Some(best) = g.iter().filter(|r| !r.values[c].is_nan()).fold(None::<&&RunMeasures>, |b, r| match b {
            Some(b) if b.values[c] >= r.values[c] => Some(b),
            _ => Some(r),
        }) else {
            continue;
        };
        let values = best.values.iter().map(|v| format!("{v:.4}")).collect::<Vec<_>>();
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} |",
            key.0,
            key.1,
            g.len(),
            MEASURES[c].0,
            best.dir,
            best.seed,
            values.join(" | ")
        );
        let _ = write!(csv, "{},{},{},{},{},{}", key.0, key.1, g.len(), MEASURES[c].0, best.dir, best.seed);
        for v in best.values {
            let _ = write!(csv, ",{v}");
        }
        csv.push('\n');
    }
    csv
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(dir: &str, variant: &str, seed: u64, values: [f64; 5], criterion: usize) -> RunMeasures {
        RunMeasures { dir: dir.into(), variant: variant.into(), map: "maze".into(), seed, values, criterion }
    }

    #[test]
    fn best_training_is_one_run_chosen_by_the_objective_and_the_maximum_is_per_measure() {
        let out = std::env::temp_dir().join(format!("esrl-compare-test-{}", std::process::id()));
        std::fs::create_dir_all(&out).unwrap();
        // Seed 1 has the higher goal probability, seed 2 the higher return.
        let runs = vec![
            run("a1", "EID^G_DQN", 1, [10.0, 5.0, 1.0, 0.9, 0.5], 3),
            run("a2", "EID^G_DQN", 2, [20.0, 4.0, 2.0, 0.7, 0.6], 3),
            run("b1", "DQN", 1, [10.0, 5.0, 1.0, 0.9, 0.5], 0),
            run("b2", "DQN", 2, [20.0, 4.0, 2.0, 0.7, 0.6], 0),
        ];
        let opt = MapOptimum { ret: 40.0, ret_selected: 20.0, goal: 1.0, goal_selected: 0.8 };
        let md = write_comparison(&runs, &[Method::Exact], 0.01, 0.05, &BTreeMap::from([("maze".into(), opt)]), &out)
            .unwrap();
        // The optimum's row, and each variant's share of it: EID^G_DQN's returns 10 and 20 of
        // 40 (0.375), goal 0.9 and 0.7 of 1 (0.8): score (0.8 + 0.375)/2 = 0.5875 (printed 0.587: 0.5875 lies just below in binary).
        assert!(
            md.contains("| maze | *optimum (value iteration)* | – | 40.0000 | – | 20.0000 | 1.0000 | 0.8000 |"),
            "{md}"
        );
        assert!(md.contains("| maze | EID^G_DQN | 2 | 0.375 | 0.075 | 0.800 | 0.688 | 0.587 |"), "{md}");
        let best = std::fs::read_to_string(out.join("best.csv")).unwrap();
        let lines: Vec<&str> = best.lines().collect();
        // ^G picks seed 1 by goal probability, with seed 1's return (10), not the maximum 20.
        assert_eq!(lines[1], "maze,EID^G_DQN,2,goal_mean,a1,1,10,5,1,0.9,0.5");
        // The baseline picks by average return: seed 2, with its goal probability 0.7.
        assert_eq!(lines[2], "maze,DQN,2,return_mean,b2,2,20,4,2,0.7,0.6");
        // The per-measure maximum mixes seeds: return 20 (seed 2) beside goal 0.9 (seed 1).
        let table = std::fs::read_to_string(out.join("table.csv")).unwrap();
        assert!(table.contains("maze,EID^G_DQN,2,return_mean,15,") && table.contains(",20,2\n"), "{table}");
        assert!(table.contains("maze,EID^G_DQN,2,goal_mean,") && table.contains(",0.9,1\n"), "{table}");
        assert!(
            md.contains("best value over seeds")
                && md.contains("the smallest")
                && md.contains("Rule, fixed in advance")
        );
        // The variance's bracket is its smallest value: 4 (seed 2), not 5.
        assert!(table.contains("maze,EID^G_DQN,2,return_variance,4.5,") && table.contains(",4,2\n"), "{table}");
        std::fs::remove_dir_all(&out).unwrap();
    }
}
