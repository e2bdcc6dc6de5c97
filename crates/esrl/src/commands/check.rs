//! `esrl check`, `esrl plot heatmap` and `esrl export-chain`.

use crate::maparg::{load_env, AnyEnv};
use crate::policyarg::{load_policy, LoadedPolicy};
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use esrl_check::{
    check_exact_within, check_statistical, summarize, ChainSize, CheckTask, Method, Property, RegionResult, Summary,
    TaskError, DEFAULT_MAX_STATES, DEFAULT_MAX_STEPS,
};
use esrl_env::{Environment, Racetrack};
use esrl_report::mapview::{HeatValues, MapPicture};
use esrl_report::write_atomic;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Arguments of `esrl check`.
#[derive(Args, Debug)]
pub struct CheckArgs {
    /// A policy file (safetensors) or a run directory (uses its policy.safetensors and config).
    policy: String,
    /// Map (default: the one the policy was trained on).
    #[arg(long)]
    map: Option<String>,
    /// Racetrack noise (default: the run's, else the map's).
    #[arg(long)]
    noise: Option<f64>,
    /// What to estimate per region: goal (probability of reaching the goal within T steps
    /// without crashing), return (expected discounted return) or both.
    #[arg(long, default_value = "both")]
    property: String,
    /// Regions: all, selected, or an overlay FILE of the map's shape with `#` on the cells to check.
    #[arg(long, default_value = "all")]
    regions: String,
    /// auto (exact where the state space is finite, else clopper-pearson), okamoto (the
    /// paper's fixed n), clopper-pearson (sequential, sound; bernstein for returns), bernstein
    /// (sequential, sound), wilson or chow-robbins (approximate), exact.
    #[arg(long, default_value = "auto")]
    method: String,
    /// Half-width ε for the goal probability (the paper's final evaluation: 0.01).
    #[arg(long, default_value_t = 0.01)]
    eps: f64,
    /// Half-width ε for the discounted return [default: 1 for Racetrack, as in the paper;
    /// 0.01 for MiniGrid].
    #[arg(long)]
    eps_return: Option<f64>,
    /// Error probability κ: P(error > ε) < κ.
    #[arg(long, default_value_t = 0.05)]
    kappa: f64,
    /// One guarantee for all regions together (κ divided over them) instead of per region.
    #[arg(long)]
    simultaneous: bool,
    /// Seed of the simulation streams.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Evaluate a stochastic (A2C) policy by its most likely action instead of sampling.
    #[arg(long)]
    greedy: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Refuse, before starting, a statistical check that could need more simulated steps than
    /// this in the worst case (regions × most runs × T).
    #[arg(long, default_value_t = DEFAULT_MAX_STEPS, value_name = "STEPS")]
    max_steps: f64,
    /// Give up an exact analysis whose induced chain reaches more states than this (memory
    /// stays bounded; a few GB at the default).
    #[arg(long, default_value_t = DEFAULT_MAX_STATES, value_name = "STATES")]
    max_states: usize,
    /// Output directory [default: RUN/check (RUN/check-MAP with --map or --noise), or POLICY.check].
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// `esrl plot ...`
#[derive(Subcommand, Debug)]
pub enum PlotCommand {
    /// Redraw the heat maps of a results.json.
    Heatmap(HeatmapArgs),
}

/// Arguments of `esrl plot heatmap`.
#[derive(Args, Debug)]
pub struct HeatmapArgs {
    /// A results.json written by `esrl check`.
    results: PathBuf,
    /// Output folder [default: beside results.json].
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Arguments of `esrl export-chain`.
#[derive(Args, Debug)]
pub struct ExportArgs {
    /// A policy file or run directory.
    policy: String,
    /// Map (default: the one the policy was trained on).
    #[arg(long)]
    map: Option<String>,
    /// Racetrack noise (default: the run's, else the map's).
    #[arg(long)]
    noise: Option<f64>,
    /// Evaluate a stochastic policy by its most likely action.
    #[arg(long)]
    greedy: bool,
    /// Output directory (chain.drn for Storm; chain.tra/.lab/.sta/.srew for PRISM).
    #[arg(long)]
    out: PathBuf,
}

/// Everything a check wrote, as results.json.
#[derive(Serialize, Deserialize, Debug)]
pub struct ResultsFile {
    /// esrl version.
    pub esrl_version: String,
    /// The policy file.
    pub policy: String,
    /// Environment name.
    pub env: String,
    /// Map name or path.
    pub map: String,
    /// Environment kind (racetrack, minigrid).
    #[serde(default = "racetrack_kind")]
    pub env_kind: String,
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
}

fn racetrack_kind() -> String {
    "racetrack".into()
}

fn parse_properties(s: &str) -> Result<Vec<Property>> {
    Ok(match s {
        "goal" => vec![Property::Goal],
        "return" => vec![Property::Return],
        "both" => vec![Property::Goal, Property::Return],
        other => bail!("--property {other}: use goal, return or both"),
    })
}

fn parse_regions<E: Environment>(s: &str, env: &E) -> Result<Vec<usize>> {
    Ok(match s {
        "all" => (0..env.n_regions()).collect(),
        "selected" => {
            let v: Vec<usize> = (0..env.n_regions()).filter(|&r| env.selected()[r]).collect();
            if v.is_empty() {
                bail!("--regions selected: {} has no selected regions; give an overlay file", env.name());
            }
            v
        }
        file => {
            let text = std::fs::read_to_string(file)
                .with_context(|| format!("--regions {file}: not all, selected, or a readable overlay file"))?;
            let mask = esrl_env::grid::parse_overlay(file, &text, env.layout(), env.region_cells())?;
            let v: Vec<usize> = (0..env.n_regions()).filter(|&r| mask[r]).collect();
            if v.is_empty() {
                bail!("{file}: no region cell is marked with #");
            }
            v
        }
    })
}

fn resolve_env(lp: &LoadedPolicy) -> Result<AnyEnv> {
    let map = lp.map.clone().with_context(|| {
        format!("{}: the policy does not say which map it was trained on; give --map", lp.path.display())
    })?;
    load_env(&lp.env_kind, &map, lp.noise, lp.obstacles)
}

/// The check of a finished run directory, into RUN/check (used after training): exact for
/// finite environments; else the goal probability by sequential Clopper–Pearson, ε = 0.05.
pub fn check_finished_run(dir: &Path, finite: bool) -> Result<()> {
    let result = run(CheckArgs {
        policy: dir.display().to_string(),
        map: None,
        noise: None,
        property: if finite { "both".into() } else { "goal".into() },
        regions: "all".into(),
        method: "auto".into(),
        eps: if finite { 0.01 } else { 0.05 },
        eps_return: None,
        kappa: 0.05,
        simultaneous: false,
        seed: 1,
        greedy: false,
        threads: None,
        max_steps: DEFAULT_MAX_STEPS,
        max_states: DEFAULT_MAX_STATES,
        out: None,
        quiet: true,
    });
    match result {
        Err(e) if matches!(e.downcast_ref::<TaskError>(), Some(TaskError::ChainTooLarge(_))) => {
            eprintln!(
                "skipped the check after training: {e:#}\n  check the run statistically with: esrl check {} --method clopper-pearson",
                dir.display()
            );
            Ok(())
        }
        other => other,
    }
}

/// Worker threads: all cores by default; at least 1, at most 8 per core (64 at least).
pub fn resolve_threads(threads: Option<usize>) -> Result<usize> {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let max = (8 * cores).max(64);
    match threads {
        None => Ok(cores),
        Some(0) => bail!("--threads 0: give at least 1 worker thread (default: all {cores} cores)"),
        Some(n) if n > max => bail!("--threads {n}: at most {max} on this machine ({cores} cores)"),
        Some(n) => Ok(n),
    }
}

/// The method a `--method` name stands for: `auto` is exact where the environment is finite
/// and sequential Clopper–Pearson (Bernstein for returns) elsewhere.
pub fn resolve_method(name: &str, finite: bool) -> Result<Method> {
    match name {
        "auto" if finite => Ok(Method::Exact),
        "auto" => Ok(Method::ClopperPearson),
        m => Method::parse(m).with_context(|| {
            format!("--method {m}: use auto, okamoto, clopper-pearson, bernstein, wilson, chow-robbins or exact")
        }),
    }
}

/// The default half-width for returns: 1 on Racetrack (the paper's), 0.01 on MiniGrid, whose
/// returns lie in [−1, 1].
pub fn default_eps_return(env_kind: &str) -> f64 {
    if env_kind == "minigrid" {
        0.01
    } else {
        1.0
    }
}

/// A statistical check with a progress bar over the regions (hidden when `quiet`), labelled
/// `what`, on the current thread pool.
pub fn check_with_bar<E: Environment>(
    env: &E,
    policy: &esrl_nn::Policy,
    task: &CheckTask,
    what: &str,
    quiet: bool,
) -> Result<Vec<RegionResult>> {
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(task.regions.len() as u64) };
    bar.set_style(
        ProgressStyle::with_template(&format!("{what} [{{bar:30}}] {{pos}}/{{len}} regions  eta {{eta}}"))
            .expect("template")
            .progress_chars("=> "),
    );
    let r = check_statistical(env, policy, task, &|| bar.inc(1))?;
    bar.finish_and_clear();
    Ok(r)
}

/// Exact analysis, where the environment is finite.
type ExactFn<E> =
    fn(&E, &esrl_nn::Policy, &CheckTask, usize) -> Result<(Vec<RegionResult>, ChainSize), esrl_check::TaskError>;

/// `esrl check`.
pub fn run(a: CheckArgs) -> Result<()> {
    let mut lp = load_policy(&a.policy, a.map.as_deref(), a.noise, a.greedy)?;
    let env = resolve_env(&lp)?;
    if let AnyEnv::Racetrack(e) = &env {
        lp.noise = Some(e.noise());
    }
    match &env {
        AnyEnv::Racetrack(e) => check_env(e, Some(check_exact_within::<Racetrack> as ExactFn<Racetrack>), &lp, &a),
        AnyEnv::MiniGrid(e) => check_env(e, None, &lp, &a),
    }
}

fn check_env<E: Environment>(env: &E, exact: Option<ExactFn<E>>, lp: &LoadedPolicy, a: &CheckArgs) -> Result<()> {
    let method = resolve_method(&a.method, exact.is_some())?;
    let task = CheckTask {
        properties: parse_properties(&a.property)?,
        regions: parse_regions(&a.regions, env)?,
        method,
        eps_goal: a.eps,
        eps_return: a.eps_return.unwrap_or_else(|| default_eps_return(&lp.env_kind)),
        kappa: a.kappa,
        simultaneous: a.simultaneous,
        seed: a.seed,
        horizon: lp.horizon,
        gamma: lp.gamma,
    };
    task.validate(env, &lp.policy)?;
    if a.max_steps.is_nan() || a.max_steps <= 0.0 || a.max_states == 0 {
        bail!("--max-steps and --max-states must be positive");
    }
    task.check_work(env, a.max_steps)?;
    let threads = resolve_threads(a.threads)?;
    let out = a.out.clone().unwrap_or_else(|| match &lp.run_dir {
        // Another map or noise than the run's: beside the run's own check, not over it.
        Some(d) if a.map.is_some() || a.noise.is_some() => {
            let stem = Path::new(lp.map.as_deref().unwrap_or("map"))
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let noise = a.noise.map(|n| format!("-noise{n}")).unwrap_or_default();
            d.join(format!("check-{stem}{noise}"))
        }
        Some(d) => d.join("check"),
        None => lp.path.with_extension("check"),
    });
    let started = std::time::Instant::now();
    let (results, chain) = if method == Method::Exact {
        let exact = exact.ok_or(esrl_check::TaskError::NotFinite)?;
        let (r, c) = exact(env, &lp.policy, &task, a.max_states)?;
        (r, Some(c))
    } else {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| anyhow::anyhow!("cannot start {threads} worker threads: {e}"))?;
        (pool.install(|| check_with_bar(env, &lp.policy, &task, "checking", a.quiet))?, None)
    };
    let seconds = started.elapsed().as_secs_f64();
    let file = ResultsFile {
        esrl_version: env!("CARGO_PKG_VERSION").into(),
        policy: lp.path.display().to_string(),
        env: env.name(),
        env_kind: lp.env_kind.clone(),
        map: lp.map.clone().unwrap_or_default(),
        noise: lp.noise,
        obstacles: lp.obstacles,
        action_rule: lp.policy.rule.as_str().into(),
        guarantees: task.guarantees(env),
        goal_summary: summarize(&results, Property::Goal),
        return_summary: summarize(&results, Property::Return),
        task,
        chain,
        seconds,
        threads: if method == Method::Exact { 1 } else { threads },
        regions: results,
    };
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    write_outputs(env, &file, &out)?;
    print_summary(&file, &out);
    Ok(())
}

fn print_summary(f: &ResultsFile, out: &Path) {
    let noise = f.noise.map(|n| format!(" (noise {n})")).unwrap_or_default();
    eprintln!("{} on {}{noise}, {} regions, method {}", f.policy, f.env, f.regions.len(), f.task.method.as_str());
    if let Some(c) = &f.chain {
        eprintln!("induced chain: {} states, {} transitions", c.states, c.transitions);
    }
    for (name, s) in [("goal probability", &f.goal_summary), ("discounted return", &f.return_summary)] {
        if let Some(s) = s {
            let sel = if s.selected > 0 {
                format!(", selected ({}) mean {:.4}", s.selected, s.mean_selected)
            } else {
                String::new()
            };
            let runs = if s.runs > 0 { format!(", {} runs", s.runs) } else { String::new() };
            eprintln!("{name}: mean {:.4}, variance {:.4}{sel}{runs}", s.mean, s.variance);
        }
    }
    for (p, g) in &f.guarantees {
        eprintln!("guarantee ({}): {g}", p.as_str());
    }
    eprintln!("{:.2} s; results in {}", f.seconds, out.display());
}

fn csv(f: &ResultsFile) -> String {
    let mut s =
        String::from("region,row,col,selected,goal,goal_lo,goal_hi,goal_runs,return,return_lo,return_hi,return_runs\n");
    for r in &f.regions {
        let cols = |e: &Option<esrl_check::Estimate>| match e {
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
fn write_outputs<E: Environment>(env: &E, f: &ResultsFile, out: &Path) -> Result<()> {
    write_atomic(&out.join("results.csv"), csv(f).as_bytes())?;
    write_heatmaps(env, f, out)?;
    write_atomic(&out.join("results.json"), serde_json::to_string_pretty(f)?.as_bytes())?;
    Ok(())
}

fn write_heatmaps<E: Environment>(env: &E, f: &ResultsFile, out: &Path) -> Result<()> {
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
            heat: Some(HeatValues { values, lo, hi, label }),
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

/// `esrl plot ...`.
pub fn plot(c: PlotCommand) -> Result<()> {
    match c {
        PlotCommand::Heatmap(a) => {
            let text =
                std::fs::read_to_string(&a.results).with_context(|| format!("cannot read {}", a.results.display()))?;
            let f: ResultsFile = serde_json::from_str(&text)
                .with_context(|| format!("{} is not an esrl results.json", a.results.display()))?;
            let env = load_env(&f.env_kind, &f.map, f.noise, f.obstacles)?;
            let out = a.out.clone().unwrap_or_else(|| a.results.parent().unwrap_or(Path::new(".")).to_path_buf());
            std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
            crate::with_env!(&env, e => {
                if let Some(r) = f.regions.iter().find(|r| r.region >= e.n_regions() || e.region_cells()[r.region] != r.cell) {
                    bail!("{}: region {} does not match map {} (was the map file changed?)", a.results.display(), r.region, f.map);
                }
                write_heatmaps(e, &f, &out)?
            });
            eprintln!("wrote heat maps to {}", out.display());
            Ok(())
        }
    }
}

/// `esrl export-chain`.
pub fn export(a: ExportArgs) -> Result<()> {
    let lp = load_policy(&a.policy, a.map.as_deref(), a.noise, a.greedy)?;
    let AnyEnv::Racetrack(env) = resolve_env(&lp)? else {
        bail!("export-chain needs a finite environment (Racetrack); MiniGrid's state space is too large to enumerate");
    };
    let task = CheckTask::exact(vec![Property::Goal], (0..env.n_regions()).collect(), lp.horizon, lp.gamma);
    task.validate(&env, &lp.policy)?;
    let chain = esrl_check::exact::build_chain(&env, &lp.policy, lp.horizon);
    std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
    let header = format!(
        "Exported by esrl {} from {} on {} (noise {}); T = {}.\nCheck e.g. P=? [F<={} \"goal\"] per initial state.",
        env!("CARGO_PKG_VERSION"),
        lp.path.display(),
        env.name(),
        env.noise(),
        lp.horizon,
        lp.horizon
    );
    write_atomic(&a.out.join("chain.drn"), esrl_check::export::to_drn(&env, &chain, &header).as_bytes())?;
    let [tra, lab, sta, srew] = esrl_check::export::to_prism(&env, &chain);
    for (ext, text) in [("tra", tra), ("lab", lab), ("sta", sta), ("srew", srew)] {
        write_atomic(&a.out.join(format!("chain.{ext}")), text.as_bytes())?;
    }
    eprintln!(
        "chain with {} states (+ goal, crash) and {} transitions written to {} (chain.drn for Storm; chain.tra/.lab/.sta/.srew for PRISM)",
        chain.states.len(),
        chain.edges.len(),
        a.out.display()
    );
    Ok(())
}
