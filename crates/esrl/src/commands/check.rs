//! `esrl check`, `esrl plot heatmap` and `esrl export-chain`.

use crate::args::{resolve_threads, MethodArgs, PropertyFlag, Regions};
use crate::subject::Subject;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use esrl_check::{check_exact_within, summarize, CheckTask, Method, Property, RegionResult, TaskError};
use esrl_env::{with_env, with_finite_env, AnyEnv, Environment};
use esrl_report::results::{read_results, write_heatmaps, write_results, OptimumBeside, ResultsFile};
use esrl_report::write_atomic;
use indicatif::{ProgressBar, ProgressStyle};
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
    /// What to estimate per region.
    #[arg(long, value_enum, default_value_t = PropertyFlag::Both)]
    property: PropertyFlag,
    /// Regions: all, selected, or an overlay FILE of the map's shape with `#` on the cells to check.
    #[arg(long, default_value = "all")]
    regions: Regions,
    #[command(flatten)]
    method: MethodArgs,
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
    /// Give up once the chain reaches more states than this (memory stays bounded).
    #[arg(long, default_value_t = esrl_check::DEFAULT_MAX_STATES, value_name = "STATES")]
    max_states: usize,
}

/// A check, resolved and validated: nothing about it can fail for a bad setting any more.
pub struct CheckPlan {
    /// What is checked.
    pub subject: Subject,
    /// The task.
    pub task: CheckTask,
    /// Worker threads (statistical methods).
    pub threads: usize,
    /// Most states of an exact analysis.
    pub max_states: usize,
    /// Most simulated steps (statistical) or state updates (exact).
    pub max_steps: f64,
    /// Take the run directory's lock while writing (not when `train` already holds it).
    pub lock: bool,
    /// Output directory.
    pub out: PathBuf,
    /// No progress bar.
    pub quiet: bool,
}

/// A progress bar over the regions of a check (hidden when `quiet`).
pub fn region_bar(regions: usize, what: &str, quiet: bool) -> ProgressBar {
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(regions as u64) };
    bar.set_style(
        ProgressStyle::with_template(&format!("{what} [{{bar:30}}] {{pos}}/{{len}} regions  eta {{eta}}"))
            .expect("template")
            .progress_chars("=> "),
    );
    bar
}

/// A statistical check with a progress bar over the regions, labelled `what`, on the
/// current thread pool.
pub fn check_with_bar<E: Environment>(
    env: &E,
    policy: &esrl_nn::Policy,
    task: &CheckTask,
    what: &str,
    quiet: bool,
    pool: Option<&rayon::ThreadPool>,
) -> Result<Vec<RegionResult>> {
    let bar = region_bar(task.regions.len(), what, quiet);
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let work = || {
        let check = || esrl_check::check_statistical_until(env, policy, task, &|| bar.inc(1), &stop);
        match pool {
            Some(p) => p.install(check),
            None => check(),
        }
    };
    // Inside a host (Python) a Ctrl-C does not end the process: the check runs beside this
    // thread, which asks the host whether to stop.
    let r = if crate::interrupt::embedded() {
        std::thread::scope(|s| {
            let worker = s.spawn(work);
            while !worker.is_finished() {
                std::thread::sleep(std::time::Duration::from_millis(20));
                if crate::interrupt::requested() {
                    stop.store(true, std::sync::atomic::Ordering::Relaxed);
                }
            }
            worker.join().unwrap_or(Err(TaskError::Interrupted))
        })
    } else {
        work()
    };
    bar.finish_and_clear();
    match r {
        Err(TaskError::Interrupted) => Err(crate::interrupt::Exit::interrupted(
            "interrupted: the check stopped before its end; nothing was written".into(),
        )),
        other => Ok(other?),
    }
}

/// Builds and validates the task of `subject` from the method flags (work bound included).
pub fn plan_task(
    subject: &Subject,
    m: &MethodArgs,
    properties: Vec<Property>,
    regions: &Regions,
    simultaneous: bool,
    seed: u64,
) -> Result<CheckTask> {
    m.validate()?;
    let finite = subject.env.kind().is_finite();
    let task = with_env!(&subject.env, e => {
        let task = CheckTask {
            properties,
            regions: regions.resolve(e)?,
            method: m.method.resolve(finite)?,
            eps_goal: m.eps,
            eps_return: m.eps_return(subject.env.kind()),
            kappa: m.kappa,
            simultaneous,
            seed,
            horizon: subject.horizon,
            gamma: subject.gamma,
            clamp_return: None,
        };
        task.validate(e, &subject.policy)?;
        task.check_work(e, m.max_steps)?;
        task
    });
    Ok(task)
}

impl CheckArgs {
    /// Resolves every setting (policy, environment, task, threads, output) before any work.
    fn plan(self) -> Result<CheckPlan> {
        let subject = Subject::load(&self.policy, self.map.as_deref(), self.noise, self.greedy)?;
        let task =
            plan_task(&subject, &self.method, self.property.properties(), &self.regions, self.simultaneous, self.seed)?;
        let threads = resolve_threads(self.threads)?;
        let out = self.out.clone().unwrap_or_else(|| match &subject.run_dir {
            // Another map or noise than the run's: beside the run's own check, not over it.
            Some(d) if self.map.is_some() || self.noise.is_some() => {
                let stem =
                    Path::new(&subject.map).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                let noise = self.noise.map(|n| format!("-noise{n}")).unwrap_or_default();
                d.join(format!("check-{stem}{noise}"))
            }
            Some(d) => d.join("check"),
            None => subject.policy_file.with_extension("check"),
        });
        // Writing into a run directory: one writer at a time (see esrl_report::rundir).
        let lock = subject.run_dir.as_ref().is_some_and(|d| out.starts_with(d));
        let (max_states, max_steps) = (self.method.max_states, self.method.max_steps);
        Ok(CheckPlan { subject, task, threads, max_states, max_steps, lock, out, quiet: self.quiet })
    }
}

/// `esrl check`.
pub fn run(a: CheckArgs) -> Result<()> {
    execute(a.plan()?)
}

/// The check a finished run gets, into RUN/`out` (`check`, or `check-best` for the best
/// network by the training window): exact where the environment is finite
/// (both properties, ε 0.01 if it came to that); else the goal probability by sequential
/// Clopper–Pearson at ε = 0.05. A chain too large to enumerate skips the check with a note.
pub fn check_finished_run(subject: Subject, threads: usize, out: &str) -> Result<()> {
    let finite = subject.env.kind().is_finite();
    let m = MethodArgs {
        method: crate::args::MethodFlag::Auto,
        eps: if finite { 0.01 } else { 0.05 },
        eps_return: None,
        kappa: 0.05,
        max_steps: esrl_check::DEFAULT_MAX_STEPS,
        max_states: esrl_check::DEFAULT_MAX_STATES,
    };
    let properties = if finite { PropertyFlag::Both } else { PropertyFlag::Goal }.properties();
    let task = plan_task(&subject, &m, properties, &Regions::All, false, 1)?;
    let dir = subject.run_dir.clone().expect("a run's subject has its directory");
    let plan = CheckPlan {
        subject,
        task,
        threads,
        max_states: m.max_states,
        max_steps: m.max_steps,
        lock: false,
        out: dir.join(out),
        quiet: true,
    };
    match execute(plan) {
        Err(e)
            if matches!(
                e.downcast_ref::<TaskError>(),
                Some(TaskError::ChainTooLarge(_) | TaskError::ExactTooLong { .. })
            ) =>
        {
            let note = format!(
                "skipped the check after training: {e:#}\n  check the run statistically with: esrl check {} --method clopper-pearson --property goal\n",
                dir.display()
            );
            eprint!("{note}");
            // The note stands for the results: the run is finished without them.
            std::fs::create_dir_all(dir.join(out))
                .with_context(|| format!("cannot create {}", dir.join(out).display()))?;
            write_atomic(&dir.join(out).join("skipped.txt"), note.as_bytes())?;
            Ok(())
        }
        other => other,
    }
}

/// Runs a planned check and writes its files.
pub fn execute(p: CheckPlan) -> Result<()> {
    let CheckPlan { subject, task, threads, max_states, max_steps, lock, out, quiet } = p;
    let _lock = match (&subject.run_dir, lock) {
        (Some(d), true) => Some(esrl_report::rundir::RunLock::acquire(d)?),
        _ => None,
    };
    let started = std::time::Instant::now();
    let (results, chain) = if task.method == Method::Exact {
        let (r, c) = with_finite_env!(&subject.env, e => check_exact_within(e, &subject.policy, &task, max_states, max_steps)?,
            _ => return Err(TaskError::NotFinite.into()));
        (r, Some(c))
    } else {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| anyhow::anyhow!("cannot start {threads} worker threads: {e}"))?;
        let r =
            with_env!(&subject.env, e => check_with_bar(e, &subject.policy, &task, "checking", quiet, Some(&pool))?);
        (r, None)
    };
    let seconds = started.elapsed().as_secs_f64();
    let optimum = with_finite_env!(&subject.env, e => optimum_beside(e, &task, max_states), _ => None);
    // A policy in memory was written to its file by this process, which holds the run's lock.
    let policy_hash = match &subject.policy_hash {
        Some(h) => h.clone(),
        None => esrl_report::results::policy_hash(
            &esrl_env::files::read_limited(&subject.policy_file, crate::subject::MAX_POLICY_BYTES, "policy file")
                .with_context(|| format!("cannot read {}", subject.policy_file.display()))?,
        ),
    };
    let file = with_env!(&subject.env, e => ResultsFile {
        esrl_version: env!("CARGO_PKG_VERSION").into(),
        policy: subject.policy_file.display().to_string(),
        policy_hash: Some(policy_hash),
        env: e.name(),
        env_kind: subject.env.kind(),
        map: subject.map.clone(),
        noise: subject.noise,
        obstacles: subject.obstacles,
        action_rule: subject.policy.rule.as_str().into(),
        guarantees: task.guarantees(e),
        goal_summary: summarize(&results, Property::Goal),
        return_summary: summarize(&results, Property::Return),
        chain,
        seconds,
        threads: if task.method == Method::Exact { 1 } else { threads },
        regions: results,
        optimum,
        task,
    });
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    with_env!(&subject.env, e => write_results(e, &file, &out))?;
    print_summary(&file, &out);
    Ok(())
}

/// Most states of the MDP solved for the optimum beside a check's results.
pub const BESIDE_MAX_STATES: usize = 1_000_000;

/// Most choice updates of its value iteration (a few seconds at most): a larger optimum is
/// left to `esrl optimal`, whose limits are the user's.
pub const BESIDE_MAX_UPDATES: f64 = 5e8;

/// The optimum over all policies on the task's regions, for the results to carry beside the
/// policy's, within the check's own state limit and at most [`BESIDE_MAX_STATES`] states and
/// [`BESIDE_MAX_UPDATES`] updates (None, with a note, beyond them).
pub fn optimum_beside<E: esrl_env::FiniteEnvironment>(
    env: &E,
    task: &CheckTask,
    max_states: usize,
) -> Option<OptimumBeside> {
    let all = CheckTask::exact(vec![Property::Goal, Property::Return], task.regions.clone(), task.horizon, task.gamma);
    let states = max_states.min(BESIDE_MAX_STATES);
    match esrl_check::optimal::optimal_within(env, &all, states, BESIDE_MAX_UPDATES) {
        Ok((opt, _, _)) => Some(OptimumBeside::from_results(&opt)),
        Err(_) => {
            eprintln!(
                "note: the optimum is not shown beside the results: its MDP exceeds {states} states or {BESIDE_MAX_UPDATES:.0e} updates (esrl optimal computes it with limits of your choice)"
            );
            None
        }
    }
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
    if let Some(o) = &f.optimum {
        let share = |name: &str, policy: &Option<esrl_check::Summary>, best: &Option<esrl_check::Summary>| {
            if let (Some(p), Some(b)) = (policy, best) {
                if b.mean.is_nan() || b.mean <= 0.0 {
                    eprintln!("{name}: optimum mean {:.4} (no share: the optimum is not positive)", b.mean);
                    return;
                }
                eprintln!(
                    "{name}: optimum mean {:.4} (policy reaches {:.1} %), selected {:.4} ({:.1} %); regret maps regret-*.png",
                    b.mean,
                    100.0 * p.mean / b.mean,
                    b.mean_selected,
                    100.0 * p.mean_selected / b.mean_selected
                );
            }
        };
        share("goal probability", &f.goal_summary, &o.goal_summary);
        share("discounted return", &f.return_summary, &o.return_summary);
    }
    for (p, g) in &f.guarantees {
        eprintln!("guarantee ({}): {g}", p.as_str());
    }
    eprintln!("{:.2} s; results in {}", f.seconds, out.display());
}

/// `esrl plot ...`.
pub fn plot(c: PlotCommand) -> Result<()> {
    match c {
        PlotCommand::Heatmap(a) => {
            let f = read_results(&a.results)?;
            let noise = if f.env_kind.is_finite() { f.noise } else { None };
            let env = AnyEnv::load(f.env_kind, &f.map, noise, f.obstacles)?;
            let out = a.out.clone().unwrap_or_else(|| a.results.parent().unwrap_or(Path::new(".")).to_path_buf());
            std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
            with_env!(&env, e => {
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
    let subject = Subject::load(&a.policy, a.map.as_deref(), a.noise, a.greedy)?;
    let AnyEnv::Racetrack(env) = &subject.env else {
        bail!("export-chain needs a finite environment (Racetrack); MiniGrid's state space is too large to enumerate");
    };
    let task = CheckTask::exact(vec![Property::Goal], (0..env.n_regions()).collect(), subject.horizon, subject.gamma);
    task.validate(env, &subject.policy)?;
    if a.max_states == 0 {
        bail!("--max-states must be positive");
    }
    let chain =
        esrl_check::exact::build_chain_within(env, &subject.policy, subject.horizon, a.max_states).map_err(|e| {
            anyhow::anyhow!(
                "the induced Markov chain has more than {} reachable states; raise --max-states to export it",
                e.limit
            )
        })?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
    let header = format!(
        "Exported by esrl {} from {} on {} (noise {}); T = {}.\nCheck e.g. P=? [F<={} \"goal\"] per initial state.",
        env!("CARGO_PKG_VERSION"),
        subject.policy_file.display(),
        env.name(),
        env.noise(),
        subject.horizon,
        subject.horizon
    );
    write_atomic(&a.out.join("chain.drn"), esrl_check::export::to_drn(env, &chain, &header).as_bytes())?;
    let [tra, lab, sta, srew] = esrl_check::export::to_prism(env, &chain);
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
