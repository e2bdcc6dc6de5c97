//! The files of a check: `results.json` (everything, read back by `esrl plot heatmap`),
//! `results.csv` (one row per region) and heat maps per property (PNG and SVG).

use crate::write_atomic;
use esrl_check::{ChainSize, CheckTask, Estimate, Method, Property, RegionResult, Summary};
use esrl_env::{EnvKind, Environment};
use esrl_plot::mapview::{HeatValues, MapPicture};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// Everything a check wrote, as results.json.
#[derive(Serialize, Deserialize, Debug)]
pub struct ResultsFile {
    /// esrl version.
    pub esrl_version: String,
    /// The policy file.
    pub policy: String,
    /// The FNV-1a hash of the checked policy file's bytes ([`policy_hash`]): what binds these
    /// results to their policy. Absent in files of older esrl and for Python callables.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy_hash: Option<String>,
    /// Environment name.
    pub env: String,
    /// Map name or path.
    pub map: String,
    /// Environment kind (racetrack, minigrid).
    #[serde(default = "racetrack_kind")]
    pub env_kind: EnvKind,
    /// Racetrack noise as given (none: the map's default, or not Racetrack).
    pub noise: Option<f64>,
    /// MiniGrid obstacles.
    #[serde(default)]
    pub obstacles: usize,
    /// Action rule.
    pub action_rule: String,
    /// The task.
    pub task: CheckTask,
    /// The guarantee of each property.
    pub guarantees: Vec<(Property, String)>,
    /// Exact analysis: size of the chain.
    pub chain: Option<ChainSize>,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Threads used.
    pub threads: usize,
    /// Summary of the goal probability.
    pub goal_summary: Option<Summary>,
    /// Summary of the return.
    pub return_summary: Option<Summary>,
    /// Per-region results.
    pub regions: Vec<RegionResult>,
    /// The optimum over all policies on the same regions (finite environments; absent in
    /// files of older esrl and where the MDP is too large).
    #[serde(default)]
    pub optimum: Option<OptimumBeside>,
}

/// The best any policy can do on a check's regions (value iteration on the full MDP,
/// `esrl optimal`), kept beside the policy's results.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct OptimumBeside {
    /// Summary of the optimal goal probability over the checked regions.
    pub goal_summary: Option<Summary>,
    /// Summary of the optimal discounted return over the checked regions.
    pub return_summary: Option<Summary>,
    /// Per checked region, in the order of the results: the optimal goal probability and the
    /// optimal discounted return.
    pub regions: Vec<(f64, f64)>,
}

impl OptimumBeside {
    /// From per-region optimal values (results of [`esrl_check::optimal::optimal_within`]).
    pub fn from_results(opt: &[RegionResult]) -> OptimumBeside {
        let v = |e: &Option<Estimate>| e.as_ref().map_or(f64::NAN, |e| e.value);
        OptimumBeside {
            goal_summary: esrl_check::summarize(opt, Property::Goal),
            return_summary: esrl_check::summarize(opt, Property::Return),
            regions: opt.iter().map(|r| (v(&r.goal), v(&r.ret))).collect(),
        }
    }
}

/// The hash that binds results to a policy file: FNV-1a over its bytes, 16 hex digits.
pub fn policy_hash(bytes: &[u8]) -> String {
    format!("{:016x}", esrl_env::Fnv::hash(bytes))
}

fn racetrack_kind() -> EnvKind {
    EnvKind::Racetrack
}

/// Why a results file cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    /// Unreadable.
    #[error("cannot read {path}: {cause}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        cause: std::io::Error,
    },
    /// Not a results file of esrl.
    #[error("{path} is not an esrl results.json: {cause}")]
    Format {
        /// The file.
        path: String,
        /// The cause.
        cause: serde_json::Error,
    },
}

/// Reads a results.json.
pub fn read_results(path: &Path) -> Result<ResultsFile, ResultsError> {
    let p = path.display().to_string();
    let text = esrl_env::files::read_text_limited(path, 1 << 30, "results file")
        .map_err(|cause| ResultsError::Io { path: p.clone(), cause })?;
    serde_json::from_str(&text).map_err(|cause| ResultsError::Format { path: p, cause })
}

/// `results.csv`: one row per region.
pub fn results_csv(f: &ResultsFile) -> String {
    let mut s =
        String::from("region,row,col,selected,goal,goal_lo,goal_hi,goal_runs,return,return_lo,return_hi,return_runs\n");
    for r in &f.regions {
        let cols = |e: &Option<Estimate>| match e {
            Some(e) => format!("{},{},{},{}", e.value, e.lo, e.hi, e.runs),
            None => ",,,".into(),
        };
        let _ = writeln!(
            s,
            "{},{},{},{},{},{}",
            r.region,
            r.cell.0,
            r.cell.1,
            r.selected as u8,
            cols(&r.goal),
            cols(&r.ret)
        );
    }
    s
}

/// Writes the CSV, the heat maps and, last, results.json: where results.json exists, the
/// check's other files do too (a run's final check is redone until it does).
pub fn write_results<E: Environment>(env: &E, f: &ResultsFile, out: &Path) -> std::io::Result<()> {
    // Heat maps of a property an earlier check in this folder had and this one has not.
    for p in [Property::Goal, Property::Return] {
        if !f.task.properties.contains(&p) {
            for ext in ["png", "svg"] {
                match std::fs::remove_file(out.join(format!("heatmap-{}.{ext}", p.as_str()))) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
                    _ => {}
                }
            }
        }
    }
    write_atomic(&out.join("results.csv"), results_csv(f).as_bytes())?;
    write_heatmaps(env, f, out)?;
    write_regret_maps(env, f, out)?;
    let json = serde_json::to_string_pretty(f).map_err(std::io::Error::other)?;
    write_atomic(&out.join("results.json"), json.as_bytes())
}

/// The regret of each checked property per region, optimum − policy (`regret-goal.png`,
/// `.svg`, ...), where the results carry the optimum; stale regret maps are removed where
/// they do not.
pub fn write_regret_maps<E: Environment>(env: &E, f: &ResultsFile, out: &Path) -> std::io::Result<()> {
    let bounds = env.rewards().return_bounds(f.task.gamma, f.task.horizon);
    for p in [Property::Goal, Property::Return] {
        let stem = format!("regret-{}", p.as_str());
        let (Some(opt), true) = (&f.optimum, f.task.properties.contains(&p)) else {
            for ext in ["png", "svg"] {
                match std::fs::remove_file(out.join(format!("{stem}.{ext}"))) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
                    _ => {}
                }
            }
            continue;
        };
        let mut values = vec![f64::NAN; env.n_regions()];
        for (r, &(g, ret)) in f.regions.iter().zip(&opt.regions) {
            let (est, best) = match p {
                Property::Goal => (&r.goal, g),
                Property::Return => (&r.ret, ret),
            };
            if let Some(e) = est {
                values[r.region] = best - e.value;
            }
        }
        let (hi, label) = match p {
            Property::Goal => (1.0, "regret: optimal - policy goal probability"),
            Property::Return => (bounds.1 - bounds.0, "regret: optimal - policy discounted return"),
        };
        let mean = |s: &Option<esrl_check::Summary>| s.map_or(f64::NAN, |s| s.mean);
        let (policy_mean, opt_mean) = match p {
            Property::Goal => (mean(&f.goal_summary), mean(&opt.goal_summary)),
            Property::Return => (mean(&f.return_summary), mean(&opt.return_summary)),
        };
        let pic = MapPicture {
            layout: env.layout(),
            region_cells: env.region_cells(),
            selected: Some(env.selected()),
            heat: Some(HeatValues { values, lo: 0.0, hi, label: label.into(), diverging: false }),
            title: vec![
                format!(
                    "{} on {} - {} regret",
                    Path::new(&f.policy).file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
                    f.env,
                    p.as_str()
                ),
                format!("mean: policy {policy_mean:.4}, optimum {opt_mean:.4}"),
            ],
        };
        write_atomic(&out.join(format!("{stem}.png")), &pic.to_png())?;
        write_atomic(&out.join(format!("{stem}.svg")), pic.to_svg().as_bytes())?;
    }
    Ok(())
}

/// The heat map of each checked property (`heatmap-goal.png`, `.svg`, ...).
pub fn write_heatmaps<E: Environment>(env: &E, f: &ResultsFile, out: &Path) -> std::io::Result<()> {
    let bounds = env.rewards().return_bounds(f.task.gamma, f.task.horizon);
    for p in &f.task.properties {
        let mut values = vec![f64::NAN; env.n_regions()];
        for r in &f.regions {
            let e = match p {
                Property::Goal => &r.goal,
                Property::Return => &r.ret,
            };
            if let Some(e) = e {
                values[r.region] = e.value;
            }
        }
        let (lo, hi, label) = match p {
            Property::Goal => (0.0, 1.0, "goal probability".to_string()),
            Property::Return => (bounds.0, bounds.1, "expected discounted return".to_string()),
        };
        let guarantee = f.guarantees.iter().find(|g| g.0 == *p).map(|g| g.1.clone()).unwrap_or_default();
        let eps = match p {
            Property::Goal => f.task.eps_goal,
            Property::Return => f.task.eps_return,
        };
        let method_line = if f.task.method == Method::Exact {
            "method: exact".to_string()
        } else {
            format!("method: {}  eps {}  kappa {}", f.task.method.as_str(), eps, f.task.kappa)
        };
        let pic = MapPicture {
            layout: env.layout(),
            region_cells: env.region_cells(),
            selected: Some(env.selected()),
            heat: Some(HeatValues { values, lo, hi, label, diverging: false }),
            title: vec![
                format!(
                    "{} on {} - {}",
                    Path::new(&f.policy).file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
                    f.env,
                    p.as_str()
                ),
                method_line,
                guarantee,
            ],
        };
        let stem = format!("heatmap-{}", p.as_str());
        write_atomic(&out.join(format!("{stem}.png")), &pic.to_png())?;
        write_atomic(&out.join(format!("{stem}.svg")), pic.to_svg().as_bytes())?;
    }
    Ok(())
}
