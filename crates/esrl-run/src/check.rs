//! The one check runner, for `esrl check`, `compare`, the check after training, `reproduce`
//! and the Python package: settings resolved into a validated [`CheckTask`] before any work
//! ([`plan_task`]), the statistical simulation with progress and Ctrl-C ([`statistical`]),
//! the one builder of `results.json` ([`results_file`]), and a whole check written to its
//! folder ([`execute`], [`check_finished_run`]).

use crate::interrupt;
use crate::observe::Observer;
use crate::subject::Subject;
use anyhow::{anyhow, bail, Context, Result};
use esrl_check::{
    check_exact_within, summarize, ChainSize, CheckTask, Controller, Method, Property, RegionResult, TaskError,
    DEFAULT_MAX_STATES, DEFAULT_MAX_STEPS,
};
use esrl_env::{with_env, with_finite_env, EnvKind, Environment, FiniteEnvironment};
use esrl_report::results::{write_results, OptimumBeside, ResultsFile};
use esrl_report::write_atomic;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Which regions to check: every region, the environment's selected ones, or the cells
/// marked `#` in an overlay file of the map's shape (`all`, `selected`, FILE as text).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Regions {
    /// Every region.
    All,
    /// The environment's selected regions.
    Selected,
    /// The cells marked `#` in an overlay file of the map's shape.
    File(PathBuf),
}

impl std::str::FromStr for Regions {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "all" => Regions::All,
            "selected" => Regions::Selected,
            "" => return Err("give all, selected or an overlay file".into()),
            file => Regions::File(PathBuf::from(file)),
        })
    }
}

impl Regions {
    /// The region indices of `env` this selection names (never empty).
    pub fn resolve<E: Environment>(&self, env: &E) -> Result<Vec<usize>> {
        let pick = |mask: &[bool]| (0..env.n_regions()).filter(|&r| mask[r]).collect::<Vec<usize>>();
        Ok(match self {
            Regions::All => (0..env.n_regions()).collect(),
            Regions::Selected => {
                let v = pick(env.selected());
                if v.is_empty() {
                    bail!("--regions selected: {} has no selected regions; give an overlay file", env.name());
                }
                v
            }
            Regions::File(path) => {
                let file = path.display().to_string();
                let text = esrl_env::files::read_text_limited(path, esrl_env::files::MAX_MAP_BYTES, "overlay file")
                    .map_err(|e| anyhow!("--regions {file}: not all, selected, or a readable overlay file: {e}"))?;
                let mask = esrl_env::grid::parse_overlay(&file, &text, env.layout(), env.region_cells())?;
                let v = pick(&mask);
                if v.is_empty() {
                    bail!("{file}: no region cell is marked with #");
                }
                v
            }
        })
    }
}

/// A checking method as asked for: a method, or the environment's default.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MethodChoice {
    /// Exact where the state space is finite, else betting (the fewest runs of the sound
    /// statistical methods).
    Auto,
    /// This method.
    Given(Method),
}

impl MethodChoice {
    /// The method for an environment that is (or is not) finite; exact on an infinite one is
    /// refused.
    pub fn resolve(self, finite: bool) -> Result<Method> {
        Ok(match self {
            MethodChoice::Auto if finite => Method::Exact,
            MethodChoice::Auto => Method::Betting,
            MethodChoice::Given(Method::Exact) if !finite => {
                bail!("--method exact needs a finite environment (Racetrack); use a statistical method such as clopper-pearson")
            }
            MethodChoice::Given(m) => m,
        })
    }
}

/// How a check is made: method, precision, and the bounds on its work.
#[derive(Clone, Debug, PartialEq)]
pub struct MethodSettings {
    /// The method.
    pub method: MethodChoice,
    /// Half-width ε for the goal probability.
    pub eps: f64,
    /// Half-width ε for the discounted return (None: the environment's, see
    /// [`MethodSettings::eps_return`]).
    pub eps_return: Option<f64>,
    /// Error probability κ: P(error > ε) < κ.
    pub kappa: f64,
    /// Most simulated steps a statistical check may need in the worst case.
    pub max_steps: f64,
    /// Most states of an exact analysis.
    pub max_states: usize,
}

impl MethodSettings {
    /// The check a finished run gets: exact where the environment is finite (ε 0.01 if it
    /// came to that); else sequential at ε = 0.05 (the default method's).
    pub fn final_check(finite: bool) -> MethodSettings {
        MethodSettings {
            method: MethodChoice::Auto,
            eps: if finite { 0.01 } else { 0.05 },
            eps_return: None,
            kappa: 0.05,
            max_steps: DEFAULT_MAX_STEPS,
            max_states: DEFAULT_MAX_STATES,
        }
    }

    /// The return half-width for `kind`: as given, or the kind's own
    /// ([`esrl_env::TaskDefaults::eps_return`]).
    pub fn eps_return(&self, kind: EnvKind) -> f64 {
        self.eps_return.unwrap_or(kind.task_defaults().eps_return)
    }

    /// Checks the work bounds and the goal precision themselves.
    pub fn validate(&self) -> Result<()> {
        if self.max_steps.is_nan() || self.max_steps <= 0.0 || self.max_states == 0 {
            bail!("--max-steps and --max-states must be positive");
        }
        if !(self.eps > 0.0 && self.eps < 1.0) {
            bail!("--eps {}: the half-width of a probability lies strictly between 0 and 1, e.g. 0.01", self.eps);
        }
        Ok(())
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

/// Builds and validates the task of `subject` (work bound included).
pub fn plan_task(
    subject: &Subject,
    m: &MethodSettings,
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
}

/// How often a host program is asked whether its user wants to stop.
const HOST_POLL: std::time::Duration = std::time::Duration::from_millis(20);

/// A statistical check of `task`, reported to `observer` region by region (labelled `what`),
/// on `pool` or the current thread pool. Inside a host ([`interrupt::embedded`]) a Ctrl-C does
/// not end the process: the check runs beside this thread, which asks the host. An
/// interrupted check is an [`interrupt::Exit`] with status 130.
pub fn statistical<E: Environment, P: Controller + ?Sized>(
    env: &E,
    policy: &P,
    task: &CheckTask,
    pool: Option<&rayon::ThreadPool>,
    what: &str,
    observer: &dyn Observer,
) -> Result<Vec<RegionResult>> {
    let stop = Arc::new(AtomicBool::new(false));
    observer.start(what, task.regions.len() as u64);
    let work = || {
        let check = || esrl_check::check_statistical_until(env, policy, task, &|| observer.advance(), &stop);
        match pool {
            Some(p) => p.install(check),
            None => check(),
        }
    };
    let r = if interrupt::embedded() {
        let r = interrupt::beside(HOST_POLL, &stop, interrupt::requested, work);
        let Ok(r) = r else {
            observer.finish();
            bail!("the check's worker thread panicked");
        };
        r
    } else {
        work()
    };
    observer.finish();
    match r {
        Err(TaskError::Interrupted) => Err(interrupt::Exit::interrupted(
            "interrupted: the check stopped before its end; nothing was written".into(),
        )),
        other => Ok(other?),
    }
}

/// What results are about, beside the environment and the task: the facts `results.json`
/// records of the policy and the environment's settings.
pub struct About {
    /// The policy as named in the results (a file path, or a label).
    pub policy: String,
    /// The hash of the policy file's bytes ([`esrl_report::results::policy_hash`]).
    pub policy_hash: Option<String>,
    /// The environment's kind.
    pub env_kind: EnvKind,
    /// Map name or path as given.
    pub map: String,
    /// Racetrack noise in effect.
    pub noise: Option<f64>,
    /// MiniGrid obstacles.
    pub obstacles: usize,
    /// The action rule (`greedy`, `sample`, or what a Python callable is).
    pub action_rule: String,
}

/// How a check went, beside its per-region results.
pub struct Outcome {
    /// Exact analysis: the induced chain's size.
    pub chain: Option<ChainSize>,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Threads used.
    pub threads: usize,
    /// The optimum on the same regions, where it was computed.
    pub optimum: Option<OptimumBeside>,
}

/// The one builder of a check's `results.json`.
pub fn results_file<E: Environment>(
    env: &E,
    about: About,
    task: CheckTask,
    results: Vec<RegionResult>,
    outcome: Outcome,
) -> ResultsFile {
    ResultsFile {
        esrl_version: env!("CARGO_PKG_VERSION").into(),
        policy: about.policy,
        policy_hash: about.policy_hash,
        env: env.name(),
        env_kind: about.env_kind,
        map: about.map,
        noise: about.noise,
        obstacles: about.obstacles,
        action_rule: about.action_rule,
        guarantees: task.guarantees(env),
        goal_summary: summarize(&results, Property::Goal),
        return_summary: summarize(&results, Property::Return),
        chain: outcome.chain,
        seconds: outcome.seconds,
        threads: if task.method == Method::Exact { 1 } else { outcome.threads },
        regions: results,
        optimum: outcome.optimum,
        task,
    }
}

/// Runs a planned check and writes its files (results.json, results.csv, heat maps) into
/// the plan's folder; returns what it wrote.
pub fn execute(p: CheckPlan, observer: &dyn Observer) -> Result<ResultsFile> {
    let CheckPlan { subject, task, threads, max_states, max_steps, lock, out } = p;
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
            .map_err(|e| anyhow!("cannot start {threads} worker threads: {e}"))?;
        let r =
            with_env!(&subject.env, e => statistical(e, &subject.policy, &task, Some(&pool), "checking", observer)?);
        (r, None)
    };
    let seconds = started.elapsed().as_secs_f64();
    let optimum = with_finite_env!(&subject.env, e => optimum_beside(e, &task, max_states, observer), _ => None);
    // A policy in memory was written to its file by this process, which holds the run's lock.
    let policy_hash = match &subject.policy_hash {
        Some(h) => h.clone(),
        None => esrl_report::results::policy_hash(
            &esrl_env::files::read_limited(&subject.policy_file, crate::subject::MAX_POLICY_BYTES, "policy file")
                .with_context(|| format!("cannot read {}", subject.policy_file.display()))?,
        ),
    };
    let about = About {
        policy: subject.policy_file.display().to_string(),
        policy_hash: Some(policy_hash),
        env_kind: subject.env.kind(),
        map: subject.map.clone(),
        noise: subject.noise,
        obstacles: subject.obstacles,
        action_rule: subject.policy.rule.as_str().into(),
    };
    let outcome = Outcome { chain, seconds, threads, optimum };
    let file = with_env!(&subject.env, e => results_file(e, about, task, results, outcome));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    with_env!(&subject.env, e => write_results(e, &file, &out))?;
    Ok(file)
}

/// The check a finished run gets, into RUN/`out` (`check`, or `check-best` for the best
/// network by the training window), with [`MethodSettings::final_check`]: both properties
/// where the environment is finite, else the goal probability. A chain too large to
/// enumerate skips the check: `skipped.txt` in its folder stands for the results (the run
/// is finished without them), and the observer is told.
pub fn check_finished_run(subject: Subject, threads: usize, out: &str, observer: &dyn Observer) -> Result<()> {
    let finite = subject.env.kind().is_finite();
    let m = MethodSettings::final_check(finite);
    let properties = if finite { vec![Property::Goal, Property::Return] } else { vec![Property::Goal] };
    let task = plan_task(&subject, &m, properties, &Regions::All, false, 1)?;
    let dir = subject.run_dir.clone().ok_or_else(|| anyhow!("a run's final check needs its run directory"))?;
    let plan = CheckPlan {
        subject,
        task,
        threads,
        max_states: m.max_states,
        max_steps: m.max_steps,
        lock: false,
        out: dir.join(out),
    };
    match execute(plan, observer) {
        Ok(file) => {
            for line in summary_lines(&file, &dir.join(out)) {
                observer.note(&line);
            }
            Ok(())
        }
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
            observer.note(note.trim_end());
            std::fs::create_dir_all(dir.join(out))
                .with_context(|| format!("cannot create {}", dir.join(out).display()))?;
            write_atomic(&dir.join(out).join("skipped.txt"), note.as_bytes())?;
            Ok(())
        }
        Err(e) => Err(e),
    }
}

/// What a check says of its results for people: the subject, the chain, each property's
/// means, the share of the optimum, the guarantees and where the files are.
pub fn summary_lines(f: &ResultsFile, out: &Path) -> Vec<String> {
    let mut lines = Vec::new();
    let noise = f.noise.map(|n| format!(" (noise {n})")).unwrap_or_default();
    lines.push(format!(
        "{} on {}{noise}, {} regions, method {}",
        f.policy,
        f.env,
        f.regions.len(),
        f.task.method.as_str()
    ));
    if let Some(c) = &f.chain {
        lines.push(format!("induced chain: {} states, {} transitions", c.states, c.transitions));
    }
    for (name, s) in [("goal probability", &f.goal_summary), ("discounted return", &f.return_summary)] {
        if let Some(s) = s {
            let sel = if s.selected > 0 {
                format!(", selected ({}) mean {:.4}", s.selected, s.mean_selected)
            } else {
                String::new()
            };
            let runs = if s.runs > 0 { format!(", {} runs", s.runs) } else { String::new() };
            lines.push(format!("{name}: mean {:.4}, variance {:.4}{sel}{runs}", s.mean, s.variance));
        }
    }
    if let Some(o) = &f.optimum {
        let mut share = |name: &str, policy: &Option<esrl_check::Summary>, best: &Option<esrl_check::Summary>| {
            if let (Some(p), Some(b)) = (policy, best) {
                if b.mean.is_nan() || b.mean <= 0.0 {
                    lines.push(format!("{name}: optimum mean {:.4} (no share: the optimum is not positive)", b.mean));
                    return;
                }
                lines.push(format!(
                    "{name}: optimum mean {:.4} (policy reaches {:.1} %), selected {:.4} ({:.1} %); regret maps regret-*.png",
                    b.mean,
                    100.0 * p.mean / b.mean,
                    b.mean_selected,
                    100.0 * p.mean_selected / b.mean_selected
                ));
            }
        };
        share("goal probability", &f.goal_summary, &o.goal_summary);
        share("discounted return", &f.return_summary, &o.return_summary);
    }
    for (p, g) in &f.guarantees {
        lines.push(format!("guarantee ({}): {g}", p.as_str()));
    }
    lines.push(format!("{:.2} s; results in {}", f.seconds, out.display()));
    lines
}

/// Most states of the MDP solved for the optimum beside a check's results.
pub const BESIDE_MAX_STATES: usize = 1_000_000;

/// Most choice updates of its value iteration (a few seconds at most): a larger optimum is
/// left to `esrl optimal`, whose limits are the user's.
pub const BESIDE_MAX_UPDATES: f64 = 5e8;

/// The optimum over all policies on the task's regions, for the results to carry beside the
/// policy's, within the check's own state limit and at most [`BESIDE_MAX_STATES`] states and
/// [`BESIDE_MAX_UPDATES`] updates (None beyond them, with a note to the observer).
pub fn optimum_beside<E: FiniteEnvironment>(
    env: &E,
    task: &CheckTask,
    max_states: usize,
    observer: &dyn Observer,
) -> Option<OptimumBeside> {
    let all = CheckTask::exact(vec![Property::Goal, Property::Return], task.regions.clone(), task.horizon, task.gamma);
    let states = max_states.min(BESIDE_MAX_STATES);
    match esrl_check::optimal::optimal_within(env, &all, states, BESIDE_MAX_UPDATES) {
        Ok((opt, _, _)) => Some(OptimumBeside::from_results(&opt)),
        Err(_) => {
            observer.note(&format!(
                "note: the optimum is not shown beside the results: its MDP exceeds {states} states or {BESIDE_MAX_UPDATES:.0e} updates (esrl optimal computes it with limits of your choice)"
            ));
            None
        }
    }
}
