//! The files of a comparison: `table.md` and `table.csv` (per map and variant: mean ± 95%
//! interval over seeds and the best seed, for each of the paper's measures; then every run),
//! and one bar chart per measure (PNG and SVG).

use crate::barchart::{Bar, BarChart};
use crate::write_atomic;
use esrl_check::stats::mean_interval;
use esrl_check::Method;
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
pub fn write_comparison(
    runs: &[RunMeasures],
    methods: &[Method],
    eps: f64,
    kappa: f64,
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
        "# esrl compare\n\nFinal policies checked with `{}`{}. Each cell: mean ± 95% interval over seeds (Student t), then the best seed in brackets (the paper reports the best).\n\n",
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
    }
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
    for (m, (name, title, _)) in MEASURES.iter().enumerate() {
        let bars: Vec<Bar> = order
            .iter()
            .map(|key| {
                let (mean, lo, hi, best, _) = stats[key][m];
                let (lo, hi) = if lo.is_nan() { (mean, mean) } else { (lo, hi) };
                let label =
                    if order.iter().any(|k| k.0 != key.0) { format!("{} {}", key.0, key.1) } else { key.1.clone() };
                Bar { label, value: mean, lo, hi, marker: Some(best) }
            })
            .collect();
        if bars.iter().all(|b| b.value.is_nan()) {
            continue;
        }
        let chart = BarChart {
            title: title.to_string(),
            ylabel: format!("{name} (method {})", method.as_str()),
            bars,
            note: "bar: mean over seeds; whiskers: 95% interval; red square: best seed".into(),
        };
        write_atomic(&out.join(format!("{name}.png")), &chart.to_png())?;
        write_atomic(&out.join(format!("{name}.svg")), chart.to_svg().as_bytes())?;
    }
    Ok(md)
}
