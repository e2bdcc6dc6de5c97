//! `esrl compare`: check the final policies of several runs with one method and tabulate
//! the paper's measures per variant (mean ± 95% interval over seeds, and the best seed).

use crate::commands::check::{check_with_bar, default_eps_return, resolve_method};
use crate::maparg::{load_env, AnyEnv};
use crate::policyarg::load_policy;
use crate::runconfig::to_config;
use anyhow::{bail, Context, Result};
use clap::Args;
use esrl_check::{check_exact, summarize, CheckTask, Method, Property, RegionResult, DEFAULT_MAX_STEPS};
use esrl_env::Environment;
use esrl_report::barchart::{Bar, BarChart};
use esrl_report::write_atomic;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Arguments of `esrl compare`.
#[derive(Args, Debug)]
pub struct CompareArgs {
    /// Run directories (several variants, several seeds each).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Checking method: auto (as in `esrl check`: exact where the state space is finite, else
    /// sequential Clopper–Pearson, Bernstein for returns), or any method of `esrl check`.
    #[arg(long, default_value = "auto")]
    method: String,
    /// Half-width for goal probabilities (statistical methods; the paper's final: 0.01).
    #[arg(long, default_value_t = 0.01)]
    eps: f64,
    /// Half-width for returns [default: 1 for Racetrack, as in the paper; 0.01 for MiniGrid].
    #[arg(long)]
    eps_return: Option<f64>,
    /// Error probability κ.
    #[arg(long, default_value_t = 0.05)]
    kappa: f64,
    /// Output directory.
    #[arg(long, default_value = "compare")]
    out: PathBuf,
    /// Check every policy afresh, ignoring (and not writing) the per-run cache
    /// RUN/compare-cache/, which otherwise keeps each run's results for the same policy file
    /// and check task (a comparison re-run as more seeds arrive checks only the new runs).
    #[arg(long)]
    no_cache: bool,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

/// A run's check results kept for later comparisons with the same task and policy.
#[derive(serde::Serialize, serde::Deserialize)]
struct CachedCheck {
    esrl_version: String,
    /// FNV-1a hash of the policy file's bytes.
    policy_hash: String,
    task: CheckTask,
    results: Vec<RegionResult>,
}

/// 64-bit FNV-1a (a cache key, not a security measure).
fn fnv1a(parts: &[&[u8]]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for part in parts {
        for &b in *part {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// Checks one run's policy for `task`, or reads the results of an identical earlier check
/// from RUN/compare-cache/ (same esrl version, task and policy bytes).
fn cached_check(
    dir: &Path,
    policy_file: &Path,
    task: &CheckTask,
    use_cache: bool,
    check: impl FnOnce() -> Result<Vec<RegionResult>>,
) -> Result<Vec<RegionResult>> {
    let policy = std::fs::read(policy_file).with_context(|| format!("cannot read {}", policy_file.display()))?;
    let policy_hash = format!("{:016x}", fnv1a(&[&policy]));
    let task_json = serde_json::to_string(task)?;
    let version = env!("CARGO_PKG_VERSION");
    let key = fnv1a(&[version.as_bytes(), task_json.as_bytes(), policy_hash.as_bytes()]);
    let file = dir.join("compare-cache").join(format!("{key:016x}.json"));
    if use_cache {
        if let Some(c) = std::fs::read_to_string(&file).ok().and_then(|t| serde_json::from_str::<CachedCheck>(&t).ok())
        {
            if c.esrl_version == version && c.policy_hash == policy_hash && &c.task == task {
                return Ok(c.results);
            }
        }
    }
    let results = check()?;
    if use_cache {
        let c = CachedCheck { esrl_version: version.into(), policy_hash, task: task.clone(), results };
        // A run directory we may not write (read-only, full) still compares, uncached.
        let stored = std::fs::create_dir_all(file.parent().expect("a parent"))
            .and_then(|()| write_atomic(&file, serde_json::to_string(&c)?.as_bytes()));
        if let Err(e) = stored {
            eprintln!("note: results of {} not cached ({e}); the comparison goes on", dir.display());
        }
        return Ok(c.results);
    }
    Ok(results)
}

/// The check task of a comparison for one run.
fn task_for<E: Environment>(env: &E, method: Method, a: &CompareArgs, cfg: &esrl_learn::TrainConfig) -> CheckTask {
    CheckTask {
        properties: vec![Property::Goal, Property::Return],
        regions: (0..env.n_regions()).collect(),
        method,
        eps_goal: a.eps,
        eps_return: a.eps_return.unwrap_or_else(|| default_eps_return(&cfg.env)),
        kappa: a.kappa,
        simultaneous: false,
        seed: 1,
        horizon: cfg.horizon,
        gamma: cfg.gamma,
    }
}

/// The measures of one run.
#[derive(Clone, Debug)]
struct RunMeasures {
    dir: String,
    variant: String,
    map: String,
    seed: u64,
    values: [f64; 5],
}

const MEASURES: [(&str, &str, bool); 5] = [
    ("return_mean", "average return over the map", true),
    ("return_variance", "variance of the per-cell return", false),
    ("return_mean_selected", "average return, selected regions", true),
    ("goal_mean", "average goal probability", true),
    ("goal_mean_selected", "average goal probability, selected regions", true),
];

/// Per variant and measure: mean, 95% interval, best value and its seed.
type MeasureStats = (f64, f64, f64, f64, u64);

/// Two-sided 95% Student-t quantile for `df` degrees of freedom.
fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    if df == 0 {
        f64::NAN
    } else {
        T.get(df - 1).copied().unwrap_or(1.96)
    }
}

/// `esrl compare`.
pub fn run(a: CompareArgs) -> Result<()> {
    // An unknown method fails here, before any run is read.
    resolve_method(&a.method, false)?;
    // Every run is read and its check task validated (work bound included) before any run is
    // checked, so a bad run directory fails in the first second, not after hours.
    let mut seen: BTreeMap<PathBuf, &PathBuf> = BTreeMap::new();
    let mut prepared = Vec::new();
    for dir in &a.runs {
        let canonical = std::fs::canonicalize(dir)
            .with_context(|| format!("{} is not a run directory (cannot be opened)", dir.display()))?;
        if let Some(first) = seen.insert(canonical, dir) {
            bail!(
                "run {} is given twice (also as {}); each run directory counts as one seed, give it once",
                dir.display(),
                first.display()
            );
        }
        let cfg_path = dir.join("config.toml");
        let text = std::fs::read_to_string(&cfg_path)
            .with_context(|| format!("{} is not a run directory (no config.toml)", dir.display()))?;
        let table = text.parse().map_err(|e| anyhow::anyhow!("{}: {e}", cfg_path.display()))?;
        let cfg = to_config(table, &cfg_path.display().to_string())?;
        let lp = load_policy(&dir.display().to_string(), None, None, false)?;
        let env = load_env(&cfg.env, &cfg.map, cfg.noise, cfg.obstacles)?;
        let m = resolve_method(&a.method, matches!(env, AnyEnv::Racetrack(_)))?;
        if m == Method::Exact && matches!(env, AnyEnv::MiniGrid(_)) {
            bail!("{}: exact analysis needs a finite environment; MiniGrid needs a statistical method", dir.display());
        }
        crate::with_env!(&env, e => {
            let task = task_for(e, m, &a, &cfg);
            task.validate(e, &lp.policy).with_context(|| dir.display().to_string())?;
            task.check_work(e, DEFAULT_MAX_STEPS).with_context(|| dir.display().to_string())?;
        });
        prepared.push((dir, cfg, lp, env, m));
    }
    let mut methods_used = Vec::new();
    let mut runs = Vec::new();
    for (dir, cfg, lp, env, m) in prepared {
        let use_cache = !a.no_cache;
        methods_used.push(m);
        let (results, map_name) = match &env {
            AnyEnv::Racetrack(e) => {
                let task = task_for(e, m, &a, &cfg);
                let r = if m == Method::Exact {
                    check_exact(e, &lp.policy, &task)?.0
                } else {
                    cached_check(dir, &lp.path, &task, use_cache, || {
                        check_with_bar(e, &lp.policy, &task, &dir.display().to_string(), a.quiet)
                    })?
                };
                (r, e.map_name().to_string())
            }
            AnyEnv::MiniGrid(e) => {
                let task = task_for(e, m, &a, &cfg);
                let r = cached_check(dir, &lp.path, &task, use_cache, || {
                    check_with_bar(e, &lp.policy, &task, &dir.display().to_string(), a.quiet)
                })?;
                (r, e.layout_name().to_string())
            }
        };
        let g = summarize(&results, Property::Goal).context("no goal results")?;
        let r = summarize(&results, Property::Return).context("no return results")?;
        eprintln!(
            "{}: {} seed {}: goal {:.4} (selected {:.4}), return {:.2}",
            dir.display(),
            cfg.variant_name(),
            cfg.seed,
            g.mean,
            g.mean_selected,
            r.mean
        );
        runs.push(RunMeasures {
            dir: dir.display().to_string(),
            variant: cfg.variant_name(),
            map: map_name,
            seed: cfg.seed,
            values: [r.mean, r.variance, r.mean_selected, g.mean, g.mean_selected],
        });
    }
    if runs.is_empty() {
        bail!("no runs given");
    }
    // Group by (map, variant), in order of first appearance.
    let mut order: Vec<(String, String)> = Vec::new();
    let mut groups: BTreeMap<(String, String), Vec<&RunMeasures>> = BTreeMap::new();
    for r in &runs {
        let key = (r.map.clone(), r.variant.clone());
        if !groups.contains_key(&key) {
            order.push(key.clone());
        }
        groups.entry(key).or_default().push(r);
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
    let mut csv = String::from("map,variant,seeds,measure,mean,ci95_low,ci95_high,best,best_seed\n");
    methods_used.dedup();
    let method = methods_used[0];
    let mut md = format!(
        "# esrl compare\n\nFinal policies checked with `{}`{}. Each cell: mean ± 95% interval over seeds (Student t), then the best seed in brackets (the paper reports the best).\n\n",
        methods_used.iter().map(|m| m.as_str()).collect::<Vec<_>>().join("`, `"),
        if method == Method::Exact { String::new() } else { format!(" (ε = {}, κ = {})", a.eps, a.kappa) }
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
            let n = vals.len();
            let mean = vals.iter().sum::<f64>() / n.max(1) as f64;
            let sd = if n > 1 {
                (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
            } else {
                f64::NAN
            };
            let half = t975(n.saturating_sub(1)) * sd / (n as f64).sqrt();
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
    for r in &runs {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} |",
            r.dir,
            r.variant,
            r.seed,
            r.values.iter().map(|v| format!("{v:.4}")).collect::<Vec<_>>().join(" | ")
        );
    }
    write_atomic(&a.out.join("table.csv"), csv.as_bytes())?;
    write_atomic(&a.out.join("table.md"), md.as_bytes())?;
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
        write_atomic(&a.out.join(format!("{name}.png")), &chart.to_png())?;
        write_atomic(&a.out.join(format!("{name}.svg")), chart.to_svg().as_bytes())?;
    }
    print!("{md}");
    eprintln!("wrote {}/table.md, table.csv and bar charts", a.out.display());
    Ok(())
}
