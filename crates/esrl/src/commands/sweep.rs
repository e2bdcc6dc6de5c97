//! `esrl sweep`: experiment grids from a sweep file (see `esrl_sweep` for the format).
//!
//! Every subcommand first resolves the whole sweep into a [`SweepPlan`]: each run's
//! configuration validated exactly as `esrl train` validates it, each run named, so a bad
//! value fails in the first second, naming the sweep file's line. `run` then executes runs
//! as child processes (`esrl sweep run-one`), `submit` writes and submits a Slurm job array
//! whose tasks run the same command, `status` reads the run directories (and `squeue`),
//! `collect` compares the finished runs.

use crate::args::MethodArgs;
use crate::commands::compare::CompareArgs;
use crate::commands::train::{self, TrainArgs, TrainEnd};
use crate::interrupt::{self, Exit};
use crate::runconfig::{read_run_config, same_values};
use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Subcommand};
use esrl_stages::{RunConfig, StageKind};
use esrl_sweep::local::{self, Ended, Event, Task};
use esrl_sweep::slurm::{self, JobScript};
use esrl_sweep::state::{unix_now, Record, RunStatus, SweepDir};
use esrl_sweep::{run_name, NamedRun, Plan, SweepFile};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// `esrl sweep` subcommands.
#[derive(Subcommand, Debug)]
pub enum SweepCommand {
    /// List the runs a sweep file expands to, with their directory names and estimated cost.
    Plan(PlanArgs),
    /// Run the sweep on this machine, N runs at a time (resumable: run it again to continue).
    Run(RunArgs),
    /// Submit the sweep to Slurm as a job array (one task per run, requeued at its time limit).
    Submit(SubmitArgs),
    /// Show which runs are done, running, failed, stopped or waiting (and queued on Slurm).
    Status(StatusArgs),
    /// Compare the finished runs: one table per map (and per value of the other axes), into
    /// SWEEP/collect/GROUP/ (table.md, table.csv, best.csv, bar charts) with collect/index.md.
    Collect(CollectArgs),
    /// Train one run of the sweep (what `run` and each Slurm task execute).
    RunOne(RunOneArgs),
}

/// The sweep file and where its runs go.
#[derive(Args, Debug, Clone)]
pub struct SweepTarget {
    /// The sweep file (TOML: [fixed] settings, [axes], [[exclude]]; see README "Sweeps").
    file: PathBuf,
    /// The sweep directory [default: the file's `out`, else sweeps/NAME].
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Arguments of `esrl sweep plan`.
#[derive(Args, Debug)]
pub struct PlanArgs {
    #[command(flatten)]
    target: SweepTarget,
}

/// Arguments of `esrl sweep run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    target: SweepTarget,
    /// Runs at a time [default: one per core]; each gets cores / jobs threads for its stages
    /// and final check (results do not depend on it).
    #[arg(long, short)]
    jobs: Option<usize>,
    /// Run the runs that failed before again (by default they are reported and skipped).
    #[arg(long)]
    retry_failed: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// Arguments of `esrl sweep submit`.
#[derive(Args, Debug)]
pub struct SubmitArgs {
    #[command(flatten)]
    target: SweepTarget,
    /// Submit to Slurm (the scheduler esrl supports; the default).
    #[arg(long)]
    slurm: bool,
    /// Slurm partition [default: the cluster's default partition].
    #[arg(long)]
    partition: Option<String>,
    /// Time limit per task (HH:MM:SS, D-HH:MM:SS, ...). A run longer than this checkpoints
    /// before the limit and is requeued, so it need not cover a whole run.
    #[arg(long, default_value = "04:00:00")]
    time: String,
    /// Cores per task (its stages and final check use them all).
    #[arg(long, default_value_t = 1)]
    cpus_per_task: usize,
    /// At most this many tasks at once (`--array=...%K`) [default: no limit].
    #[arg(long)]
    max_parallel: Option<usize>,
    /// Seconds before the time limit at which a task checkpoints and requeues [default: a
    /// tenth of --time, at least 60, at most 900].
    #[arg(long)]
    stop_before: Option<u64>,
    /// Write the job script and print it, without submitting.
    #[arg(long)]
    dry_run: bool,
    /// Submit the runs that failed before too.
    #[arg(long)]
    retry_failed: bool,
}

/// Arguments of `esrl sweep status`.
#[derive(Args, Debug)]
pub struct StatusArgs {
    #[command(flatten)]
    target: SweepTarget,
    /// List every run, not only those that are not done.
    #[arg(long)]
    all: bool,
    /// Wait until no run is running or queued (and no `sweep run` is at work), then show the
    /// status (exit status 0 when every run is done, 1 otherwise).
    #[arg(long)]
    wait: bool,
    /// With --wait: give up after this many seconds (exit status 2).
    #[arg(long, value_name = "SECONDS", requires = "wait")]
    timeout: Option<u64>,
}

/// Arguments of `esrl sweep collect`.
#[derive(Args, Debug)]
pub struct CollectArgs {
    #[command(flatten)]
    target: SweepTarget,
    #[command(flatten)]
    method: MethodArgs,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

/// Arguments of `esrl sweep run-one`.
#[derive(Args, Debug)]
pub struct RunOneArgs {
    #[command(flatten)]
    target: SweepTarget,
    /// The run's index in the plan (`esrl sweep plan` lists them).
    #[arg(long)]
    index: usize,
    /// Refuse to run unless the plan's fingerprint is this (job scripts pass the one they
    /// were written for, so an edited sweep file cannot shift a task onto another run).
    #[arg(long)]
    expect: Option<String>,
    /// Worker threads of the stages and the final check [default: $SLURM_CPUS_PER_TASK, else
    /// all cores].
    #[arg(long)]
    threads: Option<usize>,
    /// Stop with a checkpoint once this many seconds have passed (exit status 75, resumable).
    #[arg(long, value_name = "SECONDS", value_parser = clap::value_parser!(u64).range(..=10 * 365 * 86400))]
    deadline_seconds: Option<u64>,
    /// Print `progress EPISODE TOTAL` lines on stdout.
    #[arg(long)]
    progress: bool,
}

/// `esrl sweep`.
pub fn run(c: SweepCommand) -> Result<()> {
    match c {
        SweepCommand::Plan(a) => plan_cmd(a),
        SweepCommand::Run(a) => run_cmd(a),
        SweepCommand::Submit(a) => submit_cmd(a),
        SweepCommand::Status(a) => status_cmd(a),
        SweepCommand::Collect(a) => collect_cmd(a),
        SweepCommand::RunOne(a) => run_one_cmd(a),
    }
}

/// A sweep resolved: every run's configuration validated and named.
struct SweepPlan {
    file: SweepFile,
    dir: SweepDir,
    plan: Plan,
    configs: Vec<RunConfig>,
    left: esrl_sweep::file::LeftOut,
}

/// The configuration `--set` values resolve to, as `esrl train` resolves them.
fn resolve(set: Vec<String>) -> Result<(RunConfig, String)> {
    TrainArgs::for_sweep(set, PathBuf::new(), false, 1).resolved_config()
}

/// `KEY=VALUE` of one setting.
fn set_arg(key: &str, value: &toml::Value) -> String {
    format!("{key}={value}")
}

impl SweepTarget {
    /// Reads, expands and validates the sweep.
    fn plan(&self) -> Result<SweepPlan> {
        let file = SweepFile::read(&self.file)?;
        let path = file.path.display().to_string();
        // Each value alone first, so that a bad one is reported at its line.
        let fixed: Vec<String> = file.fixed.iter().map(|s| set_arg(&s.key, &s.value)).collect();
        for s in &file.fixed {
            resolve(vec![set_arg(&s.key, &s.value)])
                .map_err(|e| anyhow!("{path}:{}: [fixed] {}: {e:#}", s.line, s.key))?;
        }
        resolve(fixed.clone()).map_err(|e| anyhow!("{path}: the [fixed] settings together: {e:#}"))?;
        for axis in &file.axes {
            for v in &axis.values {
                let mut set = fixed.clone();
                set.push(set_arg(&axis.key, v));
                // The objective is tried with the stages the sweep runs.
                if axis.key == "stages.objective" {
                    let with_stages = file
                        .axes
                        .iter()
                        .find(|a| a.key == "stages.kind")
                        .and_then(|a| a.values.iter().find(|v| v.as_str() != Some("none")).cloned())
                        .or_else(|| file.fixed.iter().find(|s| s.key == "stages.kind").map(|s| s.value.clone()))
                        .filter(|v| v.as_str() != Some("none"));
                    let Some(kind) = with_stages else {
                        bail!(
                            "{path}:{}: axis objective: no run of this sweep has stages, and the objective applies only to them; add stages = [\"none\", \"eid\", \"epr\"] to [axes] or remove the objective",
                            axis.line
                        );
                    };
                    set.push(set_arg("stages.kind", &kind));
                }
                resolve(set).map_err(|e| {
                    anyhow!("{path}:{}: axis {} = {v}: {e:#}", axis.line, esrl_sweep::file::display_key(&axis.key))
                })?;
            }
        }
        let (specs, left) = file.expand()?;
        let mut runs: Vec<NamedRun> = Vec::with_capacity(specs.len());
        let mut configs = Vec::with_capacity(specs.len());
        let mut same: BTreeMap<String, usize> = BTreeMap::new();
        for (i, spec) in specs.into_iter().enumerate() {
            let (run, cfg, text) = named_run(&path, i, spec)?;
            // Two values that resolve to the same setting (1 and 1.0) would train one run twice.
            if let Some(j) = same.insert(text, i) {
                bail!(
                    "{path}: runs {j} and {i} have the same configuration ({} and {}); an axis lists one value twice in different forms",
                    runs[j].spec.set_args().join(" "),
                    run.spec.set_args().join(" ")
                );
            }
            runs.push(run);
            configs.push(cfg);
        }
        let plan = Plan::new(&file, runs)?;
        let out = self.out.clone().unwrap_or_else(|| file.out.clone());
        Ok(SweepPlan { dir: SweepDir::new(&out), file, plan, configs, left })
    }

    /// Reads and expands the sweep and resolves run `index` alone (what a task needs): the
    /// whole plan was validated by the `sweep run` or `sweep submit` that started the task,
    /// and the fingerprint, taken over the expanded settings, says whether the file still
    /// gives that plan. With `expect`, a file that cannot be read, parsed or resolved now
    /// counts as a changed plan: the task stops and records nothing.
    fn plan_one(&self, index: usize, expect: Option<&str>) -> Result<OneRun> {
        let changed = |why: String| -> anyhow::Error {
            Exit {
                code: esrl_sweep::EXIT_PLAN_CHANGED,
                message: format!(
                    "error: {why}; so this task cannot tell which run index {index} names now. Nothing was recorded: restore the file and start the sweep again (esrl sweep run, or esrl sweep submit on Slurm)"
                ),
            }
            .into()
        };
        let read = SweepFile::read(&self.file).and_then(|file| file.expand().map(|(specs, _)| (file, specs)));
        let (file, mut specs) = match (read, expect) {
            (Ok(r), _) => r,
            (Err(e), Some(_)) => return Err(changed(format!("the sweep file cannot be used now ({e})"))),
            (Err(e), None) => return Err(e.into()),
        };
        let path = file.path.display().to_string();
        let now = esrl_sweep::file::fingerprint(&specs);
        if let Some(expect) = expect {
            if expect != now {
                return Err(changed(format!("{path} changed since this task was started (plan {expect}, now {now})")));
            }
        }
        if index >= specs.len() {
            bail!("--index {index}: the sweep has runs 0 to {}", specs.len().saturating_sub(1));
        }
        let spec = specs.swap_remove(index);
        let (run, config, _) = match (named_run(&path, index, spec), expect) {
            (Ok(r), _) => r,
            (Err(e), Some(_)) => return Err(changed(format!("{e:#}"))),
            (Err(e), None) => return Err(e),
        };
        let out = self.out.clone().unwrap_or_else(|| file.out.clone());
        Ok(OneRun { dir: SweepDir::new(&out), run, config })
    }
}

/// One run of a sweep, resolved and named (what `sweep run-one` trains).
struct OneRun {
    dir: SweepDir,
    run: NamedRun,
    config: RunConfig,
}

/// Resolves run `i` of a sweep as `esrl train` would and names it: the run, its
/// configuration and that configuration's canonical text.
fn named_run(path: &str, i: usize, spec: esrl_sweep::RunSpec) -> Result<(NamedRun, RunConfig, String)> {
    let (cfg, text) =
        resolve(spec.set_args()).map_err(|e| anyhow!("{path}: run {i} ({}): {e:#}", spec.set_args().join(" ")))?;
    let stem = Path::new(&cfg.train.map).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = run_name(&stem, &cfg.variant_slug(), &spec.extras(), cfg.train.seed);
    Ok((NamedRun { name, spec, episodes: cfg.train.episodes }, cfg, text))
}

/// Whether a run's final policy reads back whole (its checksum matches): a damaged one makes a
/// done run one to resume, which writes it again.
fn policy_reads_back(run_dir: &Path) -> bool {
    esrl_env::files::read_limited(&run_dir.join("policy.safetensors"), crate::subject::MAX_POLICY_BYTES, "policy file")
        .is_ok_and(|b| esrl_nn::from_safetensors(&b).is_ok())
}

/// A run directory's state; one trained with other settings than `config` is `Err` with
/// the fields that differ.
pub fn run_status(dir: &SweepDir, name: &str, config: &RunConfig) -> std::result::Result<RunStatus, String> {
    let run_dir = dir.run_dir(name);
    if run_dir.join("config.toml").exists() {
        match read_run_config(&run_dir) {
            Ok((_, text)) if same_values(config, &text) => {}
            Ok((stored, _)) => {
                let mut fields = crate::commands::compare::differing_fields(&stored, config);
                if stored.train.seed != config.train.seed {
                    fields.insert(0, "seed".into());
                }
                return Err(format!(
                    "{} was trained with other settings than the sweep file gives it ({})",
                    run_dir.display(),
                    if fields.is_empty() { "checkpoint frequency".to_string() } else { fields.join(", ") }
                ));
            }
            Err(e) => return Err(format!("{e:#}")),
        }
    }
    Ok(dir.status(name))
}

impl SweepPlan {
    /// Run `i`'s state; a run directory trained with other settings than the plan's is
    /// `Err` with the fields that differ.
    fn status(&self, i: usize) -> std::result::Result<RunStatus, String> {
        run_status(&self.dir, &self.plan.runs[i].name, &self.configs[i])
    }

    /// Refuses to go on while any run directory holds other settings than the plan's.
    fn refuse_stale(&self) -> Result<()> {
        let stale: Vec<String> = (0..self.plan.runs.len()).filter_map(|i| self.status(i).err()).collect();
        if !stale.is_empty() {
            bail!(
                "{} runs of {} do not match the sweep file (edited since they ran, or another sweep file uses the same directory):\n  {}\nremove those run directories to train them afresh, restore the file, or give this sweep another --out",
                stale.len(),
                self.file.path.display(),
                stale.iter().take(10).cloned().collect::<Vec<_>>().join("\n  ")
            );
        }
        Ok(())
    }
}

/// Reads, expands and validates a sweep file as every subcommand does, without touching
/// its directory (for `esrl reproduce`, which writes sweep files).
pub fn validate(file: &Path) -> Result<()> {
    SweepTarget { file: file.to_path_buf(), out: None }.plan().map(|_| ())
}

/// The runs a sweep file gives, in plan order: each run's name and resolved configuration
/// (what `esrl reproduce` checks every run directory against).
pub fn planned_runs(file: &Path) -> Result<Vec<(String, RunConfig)>> {
    let p = SweepTarget { file: file.to_path_buf(), out: None }.plan()?;
    Ok(p.plan.runs.iter().map(|r| r.name.clone()).zip(p.configs).collect())
}

/// Rough single-core seconds per episode for `sweep plan`'s estimate: DQN and dueling DQN
/// on maze and DQN on zigzag from the full-schedule rates of the README's speed table
/// (2-core reference machine); DQNPR and A2C are rough guesses. Other maps differ with
/// their episode lengths.
fn seconds_per_episode(cfg: &RunConfig) -> f64 {
    use esrl_learn::Algo;
    let racetrack = cfg.train.env == esrl_env::EnvKind::Racetrack;
    match (racetrack, cfg.train.algo) {
        (true, Algo::Dqn) => 0.0024,
        (true, Algo::Dqnpr) => 0.0031,
        (true, Algo::Ddqn) => 0.0055,
        (true, Algo::A2c) => 0.0012,
        (false, Algo::A2c) => 0.006,
        (false, _) => 0.025,
    }
}

/// Seconds per evaluation stage (okamoto at the paper's ε on 2 cores; exact stages are
/// faster still).
fn seconds_per_stage(cfg: &RunConfig) -> f64 {
    if cfg.stages.kind == StageKind::None {
        0.0
    } else if cfg.train.env == esrl_env::EnvKind::Racetrack {
        2.5
    } else {
        3.0
    }
}

/// A run's estimated wall time on one core.
fn estimate(cfg: &RunConfig) -> f64 {
    cfg.train.episodes as f64 * seconds_per_episode(cfg)
        + cfg.stages.stage_points().len() as f64 * seconds_per_stage(cfg)
}

/// Seconds as `1 h 02 min`, `3 min 20 s` or `12 s`.
fn human(secs: f64) -> String {
    let s = secs.round() as u64;
    if s >= 3600 {
        format!("{} h {:02} min", s / 3600, s / 60 % 60)
    } else if s >= 60 {
        format!("{} min {:02} s", s / 60, s % 60)
    } else {
        format!("{s} s")
    }
}

fn plan_cmd(a: PlanArgs) -> Result<()> {
    let p = a.target.plan()?;
    let width = p.plan.runs.iter().map(|r| r.name.len()).max().unwrap_or(4).max(4);
    println!("{:>5}  {:<width$}  {:>9}  {:>12}  {:<8}", "index", "run", "episodes", "est. time", "state");
    let mut total = 0.0;
    for (i, (r, cfg)) in p.plan.runs.iter().zip(&p.configs).enumerate() {
        let est = estimate(cfg);
        total += est;
        println!(
            "{i:>5}  {:<width$}  {:>9}  {:>12}  {:<8}",
            r.name,
            r.episodes,
            human(est),
            p.status(i).map(|s| s.word()).unwrap_or("stale")
        );
    }
    let l = &p.left;
    println!(
        "\n{} runs in {}/runs/ (plan {}); left out: {} baseline duplicates (objective only with stages), {} EPR runs with A2C or DQNPR (EPR only with DQN and DDQN), {} by [[exclude]]",
        p.plan.runs.len(),
        p.dir.root().display(),
        p.plan.fingerprint,
        l.objective_without_stages,
        l.epr_algorithm,
        l.excluded
    );
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    println!(
        "estimated: {} on one core, about {} with `esrl sweep run` on this machine's {cores} cores (rough: from maze/zigzag rates; other maps differ)",
        human(total),
        human(total / cores as f64)
    );
    Ok(())
}

/// Default worker threads of a task: Slurm's allocation, else every core.
fn task_threads(threads: Option<usize>) -> Result<usize> {
    let from_slurm = std::env::var("SLURM_CPUS_PER_TASK").ok().and_then(|v| v.parse::<usize>().ok()).filter(|&n| n > 0);
    crate::args::resolve_threads(threads.or(from_slurm))
}

fn run_one_cmd(a: RunOneArgs) -> Result<()> {
    interrupt::install();
    let started = std::time::Instant::now();
    let started_unix = unix_now();
    let p = a.target.plan_one(a.index, a.expect.as_deref())?;
    let run = &p.run;
    let threads = task_threads(a.threads)?;
    let name = &run.name;
    let dir = p.dir.run_dir(name);
    let stale = |e: String| anyhow!("{e}; remove that directory to train the run afresh, or restore the sweep file");
    if let RunStatus::Done(_) = run_status(&p.dir, name, &p.config).map_err(stale)? {
        if policy_reads_back(&dir) {
            eprintln!("run {name} is done already");
            return Ok(());
        }
        eprintln!("run {name}: its policy.safetensors does not read back; resuming the run writes it again");
    }
    p.dir.create()?;
    // The run's lock, held from the decision how to start it to the end of training.
    let lock = match esrl_report::rundir::RunLock::acquire(&dir) {
        Err(esrl_report::rundir::LockError::Held { pid, .. }) => {
            return Err(Exit {
                code: esrl_sweep::EXIT_BUSY,
                message: format!("run {name} is being trained by process {pid}; not starting it twice"),
            }
            .into())
        }
        other => other?,
    };
    // Decided under the lock: done (by a process that finished meanwhile), or how to start.
    if let RunStatus::Done(_) = run_status(&p.dir, name, &p.config).map_err(stale)? {
        if policy_reads_back(&dir) {
            eprintln!("run {name} is done already");
            return Ok(());
        }
        eprintln!("run {name}: its policy.safetensors does not read back; resuming the run writes it again");
    }
    let resume = dir.join("config.toml").exists();
    p.dir.clear_record(name)?;
    eprintln!("run {} ({name}): {}", a.index, run.spec.set_args().join(" "));
    let args = TrainArgs::for_sweep(run.spec.set_args(), dir.clone(), resume, threads);
    let deadline = a.deadline_seconds.and_then(|s| started.checked_add(std::time::Duration::from_secs(s)));
    let mut plan = args.plan()?.with_deadline(deadline);
    if a.progress {
        plan = plan.with_progress_lines();
    }
    let failed = |e: &anyhow::Error| -> Result<()> {
        p.dir.write_record(name, &Record::Failed { error: format!("{e:#}"), exit: None, finished: unix_now() })?;
        Ok(())
    };
    match train::execute_locked(plan, lock) {
        Ok(TrainEnd::Complete) | Ok(TrainEnd::StoppedAfter) => {
            let finished = unix_now();
            p.dir.write_record(
                name,
                &Record::Done {
                    seconds: finished - started_unix,
                    started: started_unix,
                    finished,
                    episodes: run.episodes,
                    esrl_version: env!("CARGO_PKG_VERSION").into(),
                },
            )?;
            Ok(())
        }
        Ok(TrainEnd::Interrupted) => Err(Exit::interrupted(format!(
            "run {name} interrupted; it resumes from its checkpoint when the sweep runs again"
        ))),
        // Each attempt trains at least one episode before it looks at the deadline, so a
        // run requeued again and again still ends.
        Ok(TrainEnd::Deadline(n)) => Err(Exit {
            code: esrl_sweep::EXIT_DEADLINE,
            message: format!(
                "run {name}: {n} episodes trained before the deadline; checkpoint saved, it resumes when started again"
            ),
        }
        .into()),
        Err(e) => {
            failed(&e)?;
            Err(e)
        }
    }
}

/// Takes the sweep directory's executor lock (one `sweep run` at a time per directory).
fn executor_lock(dir: &SweepDir) -> Result<esrl_report::rundir::RunLock> {
    esrl_report::rundir::RunLock::acquire(&dir.lock_dir()).map_err(|e| match e {
        esrl_report::rundir::LockError::Held { pid, .. } => anyhow!(
            "the sweep in {} is being run by esrl process {pid}; wait for it or stop it (Ctrl-C there) first",
            dir.root().display()
        ),
        other => other.into(),
    })
}

/// How the runs of one `sweep run` ended, counted for the display and the exit status.
#[derive(Default)]
struct Tally {
    running: usize,
    done: usize,
    failed: Vec<String>,
    /// Interrupted, or stopped because the sweep file changed: they resume later.
    stopped: usize,
    /// Being trained by another process.
    elsewhere: Vec<String>,
}

impl Tally {
    fn message(&self, todo: usize) -> String {
        let ended = self.running + self.done + self.failed.len() + self.stopped + self.elsewhere.len();
        format!(
            "runs: {} done, {} running, {} failed, {} waiting",
            self.done,
            self.running,
            self.failed.len(),
            todo.saturating_sub(ended)
        )
    }
}

/// Runs at a time for `--jobs`: at least 1, at most 64 per core; one per core by default.
pub fn resolve_jobs(jobs: Option<usize>) -> Result<usize> {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    match jobs {
        Some(0) => bail!("--jobs 0: give at least 1 (default: one per core, {cores} here)"),
        Some(n) if n > 64 * cores => bail!("--jobs {n}: at most {} on this machine ({cores} cores)", 64 * cores),
        Some(n) => Ok(n),
        None => Ok(cores),
    }
}

fn run_cmd(a: RunArgs) -> Result<()> {
    let p = a.target.plan()?;
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let jobs = resolve_jobs(a.jobs)?;
    let threads = (cores / jobs).max(1);
    p.refuse_stale()?;
    p.dir.create()?;
    let _lock = executor_lock(&p.dir)?;
    crate::self_command()?;
    interrupt::install_counting();
    let mut todo = Vec::new();
    let (mut done_before, mut failed_before) = (0, Vec::new());
    let mut tally = Tally::default();
    for (i, r) in p.plan.runs.iter().enumerate() {
        match p.dir.status(&r.name) {
            RunStatus::Done(_) if policy_reads_back(&p.dir.run_dir(&r.name)) => done_before += 1,
            RunStatus::Failed(_) if !a.retry_failed => failed_before.push(r.name.clone()),
            RunStatus::Running { holder } => tally.elsewhere.push(format!("{} (process {holder})", r.name)),
            _ => todo.push(i),
        }
    }
    let total = p.plan.runs.len();
    eprintln!(
        "sweep {}: {total} runs, {done_before} done before, {} to run, {jobs} at a time ({threads} thread{} each); logs in {}/logs/",
        p.file.name,
        todo.len(),
        if threads == 1 { "" } else { "s" },
        p.dir.root().display()
    );
    if !failed_before.is_empty() {
        eprintln!(
            "skipping {} runs that failed before (--retry-failed runs them): {}",
            failed_before.len(),
            failed_before.join(", ")
        );
    }
    if !tally.elsewhere.is_empty() {
        eprintln!(
            "skipping {} runs another process is training: {}",
            tally.elsewhere.len(),
            tally.elsewhere.join(", ")
        );
    }
    let n_todo = todo.len() + tally.elsewhere.len();
    let tasks: Vec<Task> = todo
        .iter()
        .map(|&i| {
            let mut command = crate::self_command().expect("found above");
            command.arg("sweep").arg("run-one").arg(&a.target.file).arg("--out").arg(p.dir.root());
            command.args([
                "--index",
                &i.to_string(),
                "--expect",
                &p.plan.fingerprint,
                "--threads",
                &threads.to_string(),
            ]);
            command.arg("--progress");
            let name = &p.plan.runs[i].name;
            Task {
                index: i,
                command,
                log: p.dir.log(name),
                header: format!("=== esrl sweep run: run {i} ({name}), started at unix time {:.0}", unix_now()),
            }
        })
        .collect();
    let length: u64 = todo.iter().map(|&i| p.plan.runs[i].episodes).sum();
    let bar = if a.quiet { ProgressBar::hidden() } else { ProgressBar::new(length) };
    bar.set_style(
        ProgressStyle::with_template("sweep [{bar:30}] {pos}/{len} episodes  {per_sec}  eta {eta}  {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let mut progress: BTreeMap<usize, u64> = BTreeMap::new();
    bar.set_message(tally.message(n_todo));
    // An edited sweep file stops the sweep as an interrupt would: every later task would
    // refuse to run.
    let plan_changed = std::cell::Cell::new(false);
    // Inside a host (Python), its own stop request counts as an interrupt.
    let stops = || interrupt::count() + plan_changed.get() as usize + interrupt::requested() as usize;
    local::run(jobs, tasks, &stops, |event| {
        match event {
            Event::Started(_) => tally.running += 1,
            Event::Progress { index, episode, .. } => {
                // A resumed run's first line says where it starts: count only what it trains.
                match progress.insert(index, episode) {
                    None => bar.set_length(bar.length().unwrap_or(0).saturating_sub(episode)),
                    Some(before) => bar.inc(episode.saturating_sub(before)),
                }
            }
            Event::Ended(i, ended) => {
                let name = &p.plan.runs[i].name;
                if !matches!(ended, Ended::NotStarted(_)) {
                    tally.running = tally.running.saturating_sub(1);
                }
                // What a run trained after its last progress line, or all of it.
                let episodes = p.plan.runs[i].episodes;
                match progress.get(&i) {
                    Some(&last) if ended == Ended::Exit(0) => bar.inc(episodes.saturating_sub(last)),
                    Some(&last) => {
                        bar.set_length(bar.length().unwrap_or(0).saturating_sub(episodes.saturating_sub(last)))
                    }
                    None => bar.set_length(bar.length().unwrap_or(0).saturating_sub(episodes)),
                }
                let say = |line: String| bar.suspend(|| eprintln!("{line}"));
                match &ended {
                    Ended::Exit(0) => {
                        tally.done += 1;
                        let secs = match p.dir.record(name) {
                            Some(Record::Done { seconds, .. }) => format!(" in {}", human(seconds)),
                            _ => String::new(),
                        };
                        say(format!("done     {name}{secs}"));
                    }
                    Ended::Exit(c) if *c == esrl_sweep::EXIT_PLAN_CHANGED => {
                        plan_changed.set(true);
                        tally.stopped += 1;
                        say(format!("stopped  {name}: {} changed while the sweep ran", p.file.path.display()));
                    }
                    Ended::Exit(c) if *c == esrl_sweep::EXIT_BUSY => {
                        tally.elsewhere.push(name.clone());
                        say(format!("skipped  {name}: another process is training it"));
                    }
                    // Whatever ends after an interrupt (or a changed file) was stopped by it,
                    // killed at the second Ctrl-C included: it resumes from its checkpoint.
                    _ if stops() > 0 => {
                        tally.stopped += 1;
                        say(format!("stopped  {name} (resumes from its checkpoint)"));
                    }
                    other => {
                        let (why, exit) = match other {
                            Ended::Exit(c) => (format!("exit status {c}"), Some(*c)),
                            Ended::Signal(s) => (format!("killed by signal {s}"), None),
                            Ended::NotStarted(e) | Ended::Lost(e) => (e.clone(), None),
                        };
                        if !matches!(p.dir.record(name), Some(Record::Failed { .. })) {
                            let record = Record::Failed { error: why.clone(), exit, finished: unix_now() };
                            if let Err(e) = p.dir.write_record(name, &record) {
                                say(format!("warning: cannot record that {name} failed: {e}"));
                            }
                        }
                        let tail = p.dir.log_tail(name, 8);
                        let mut text = format!("FAILED   {name} ({why}); log {}:", p.dir.log(name).display());
                        for l in tail.lines() {
                            text.push_str(&format!("\n    {l}"));
                        }
                        say(text);
                        tally.failed.push(name.clone());
                    }
                }
            }
        }
        bar.set_message(tally.message(n_todo));
    });
    bar.finish_and_clear();
    let not_done = total - done_before - tally.done;
    eprintln!(
        "sweep {}: {} of {total} runs done, {} failed, {not_done} not done",
        p.file.name,
        done_before + tally.done,
        tally.failed.len() + failed_before.len(),
    );
    if plan_changed.get() {
        bail!(
            "{} changed while the sweep ran; run the same command again to continue with the new plan",
            p.file.path.display()
        );
    }
    if interrupt::count() > 0 || interrupt::requested() {
        return Err(Exit::interrupted("interrupted: run the same command again to continue the sweep".into()));
    }
    if !tally.failed.is_empty() || !failed_before.is_empty() {
        bail!(
            "{} runs failed (their logs are in {}/logs/); fix the cause and run again with --retry-failed",
            tally.failed.len() + failed_before.len(),
            p.dir.root().display()
        );
    }
    if !tally.elsewhere.is_empty() {
        bail!("{} runs are being trained by other processes; run the sweep again when they end", tally.elsewhere.len());
    }
    eprintln!("compare them with: esrl sweep collect {}", a.target.file.display());
    Ok(())
}

fn submit_cmd(a: SubmitArgs) -> Result<()> {
    let _ = a.slurm; // Slurm is the one scheduler; the flag states it.
    let time = slurm::parse_time(&a.time).map_err(|e| anyhow!(e))?;
    let stop_before = a.stop_before.unwrap_or_else(|| slurm::default_stop_before(time));
    if stop_before >= time {
        bail!("--stop-before {stop_before}: must be shorter than --time {} ({time} s)", a.time);
    }
    if stop_before == 0 {
        bail!("--stop-before 0 leaves a task no time to save its checkpoint before the limit; give at least 1 (default: a tenth of --time)");
    }
    if a.cpus_per_task == 0 {
        bail!("--cpus-per-task 0: give at least 1");
    }
    if a.max_parallel == Some(0) {
        bail!("--max-parallel 0: give at least 1 (or leave it out for no limit)");
    }
    if let Some(p) = &a.partition {
        if p.is_empty() || !p.bytes().all(|b| b.is_ascii_alphanumeric() || b"-_,.".contains(&b)) {
            bail!("--partition {p:?}: a partition name has letters, digits, '-', '_' and '.' only");
        }
    }
    let p = a.target.plan()?;
    p.refuse_stale()?;
    let workdir = std::env::current_dir().context("cannot read the working directory")?;
    // #SBATCH lines take no shell quoting, and Slurm expands % in file names.
    for (what, path) in [
        ("the working directory", workdir.clone()),
        ("the sweep directory", p.dir.root().to_path_buf()),
        ("the sweep file", a.target.file.clone()),
    ] {
        let text = path.display().to_string();
        if text.chars().any(|c| c.is_whitespace() || c.is_control() || "'\"\\%$`".contains(c)) {
            bail!("{what} {text:?} has a space, quote, %, $ or control character, which a Slurm job script cannot carry; submit from (and to) a path without them");
        }
    }
    p.dir.create()?;
    let active = slurm::queue_states(p.dir.root(), &p.plan.fingerprint);
    let mut pending = Vec::new();
    let mut skipped = (0, 0, 0);
    for (i, r) in p.plan.runs.iter().enumerate() {
        match p.dir.status(&r.name) {
            RunStatus::Done(_) => skipped.0 += 1,
            RunStatus::Failed(_) if !a.retry_failed => skipped.1 += 1,
            RunStatus::Running { .. } => skipped.2 += 1,
            _ if active.get(&i).is_some_and(|s| s.is_active() || s.is_held()) => skipped.2 += 1,
            _ => pending.push(i),
        }
    }
    eprintln!(
        "sweep {}: {} runs; {} done, {} failed before (--retry-failed submits them), {} running or queued; submitting {}",
        p.file.name,
        p.plan.runs.len(),
        skipped.0,
        skipped.1,
        skipped.2,
        pending.len()
    );
    if pending.is_empty() {
        return Ok(());
    }
    let abs = |path: &Path| -> Result<PathBuf> {
        std::fs::canonicalize(path).with_context(|| format!("cannot resolve {}", path.display()))
    };
    let esrl = crate::self_command_words()?;
    let slurm_dir = p.dir.root().join("slurm");
    std::fs::create_dir_all(&slurm_dir).with_context(|| format!("cannot create {}", slurm_dir.display()))?;
    let chunk = slurm::MAX_ARRAY_INDEX + 1;
    let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for &i in &pending {
        groups.entry(i / chunk * chunk).or_default().push(i);
    }
    // With a limit on parallel tasks, the arrays run one after another so the limit holds
    // for the whole sweep.
    let mut previous: Option<String> = None;
    for (offset, indices) in groups {
        let script = JobScript {
            name: format!("esrl-{}", p.file.name),
            esrl: esrl.clone(),
            sweep_file: abs(&a.target.file)?,
            out: abs(p.dir.root())?,
            workdir: workdir.clone(),
            fingerprint: p.plan.fingerprint.clone(),
            n_runs: p.plan.runs.len(),
            indices: indices.iter().map(|i| i - offset).collect(),
            offset,
            partition: a.partition.clone(),
            time,
            cpus_per_task: a.cpus_per_task,
            max_parallel: a.max_parallel,
            after: if a.max_parallel.is_some() { previous.clone() } else { None },
            stop_before,
            version: env!("CARGO_PKG_VERSION").into(),
        };
        let n = std::fs::read_dir(&slurm_dir).map(|d| d.count()).unwrap_or(0);
        let path = slurm_dir.join(format!("job-{n:03}-{offset}.sbatch"));
        esrl_report::write_atomic(&path, script.text().as_bytes())?;
        if a.dry_run {
            println!("# {}\n{}", path.display(), script.text());
            continue;
        }
        let out = Command::new("sbatch").arg("--parsable").arg(&path).output().map_err(|e| {
            anyhow!(
                "cannot run sbatch ({e}): is this a Slurm login node? the job script is {}; submit it with: sbatch {}",
                path.display(),
                path.display()
            )
        })?;
        if !out.status.success() {
            bail!("sbatch refused {}: {}", path.display(), String::from_utf8_lossy(&out.stderr).trim());
        }
        let job = String::from_utf8_lossy(&out.stdout).trim().split(';').next().unwrap_or("").to_string();
        if job.is_empty() || !job.bytes().all(|b| b.is_ascii_digit()) {
            bail!("sbatch printed {:?}, not a job id", String::from_utf8_lossy(&out.stdout));
        }
        previous = Some(job.clone());
        slurm::record_job(
            p.dir.root(),
            &slurm::SubmittedJob { job: job.clone(), offset, plan: p.plan.fingerprint.clone() },
        )?;
        eprintln!(
            "submitted job {job}: {} tasks (array {}), script {}",
            indices.len(),
            slurm::array_spec(&script.indices),
            path.display()
        );
    }
    if !a.dry_run {
        eprintln!("follow it with: esrl sweep status {}", a.target.file.display());
    }
    Ok(())
}

fn status_cmd(a: StatusArgs) -> Result<()> {
    let p = a.target.plan()?;
    let started = std::time::Instant::now();
    loop {
        let slurm = slurm::queue_states(p.dir.root(), &p.plan.fingerprint);
        let executor = p.dir.executor();
        let rows: Vec<(usize, std::result::Result<RunStatus, String>, Option<&slurm::TaskState>)> =
            (0..p.plan.runs.len()).map(|i| (i, p.status(i), slurm.get(&i))).collect();
        let active = executor.is_some()
            || rows.iter().any(|(_, s, q)| match s {
                Ok(RunStatus::Running { .. }) => true,
                Ok(RunStatus::Done(_)) | Err(_) => false,
                Ok(_) => q.is_some_and(|q| q.is_active()),
            });
        let timed_out = a.timeout.is_some_and(|t| started.elapsed().as_secs_f64() >= t as f64);
        if a.wait && active && !timed_out {
            std::thread::sleep(std::time::Duration::from_millis(500));
            continue;
        }
        let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
        let width = p.plan.runs.iter().map(|r| r.name.len()).max().unwrap_or(4);
        let mut lines = Vec::new();
        for (i, status, queued) in &rows {
            let name = &p.plan.runs[*i].name;
            let slurm_note = |q: Option<&slurm::TaskState>| q.map(|q| format!(" (slurm {q})")).unwrap_or_default();
            let (word, detail) = match (status, *queued) {
                (Err(e), _) => ("stale", e.clone()),
                (Ok(RunStatus::Done(Record::Done { seconds, .. })), _) => ("done", human(*seconds)),
                (Ok(RunStatus::Running { holder }), q) => {
                    ("running", format!("process {holder}{}", slurm_note(q.and(*queued))))
                }
                (Ok(RunStatus::Failed(Record::Failed { error, .. })), q) => (
                    "failed",
                    format!(
                        "{}{}; log {}",
                        error.lines().next().unwrap_or(""),
                        slurm_note(q.and(*queued)),
                        p.dir.log(name).display()
                    ),
                ),
                (_, Some(q)) if q.is_active() => ("queued", format!("slurm {q}")),
                (_, Some(q)) if q.is_held() => (
                    "held",
                    format!("slurm {q}: release or resume it (scontrol release/resume), or cancel it and submit again"),
                ),
                (Ok(s), Some(q)) if !q.is_completed() => (
                    "failed",
                    format!(
                        "slurm {q}{}; log {}/logs/slurm-*",
                        if matches!(s, RunStatus::Stopped) { ", resumable" } else { "" },
                        p.dir.root().display()
                    ),
                ),
                (Ok(RunStatus::Stopped), _) => ("stopped", "resumes from its checkpoint".to_string()),
                _ => ("waiting", String::new()),
            };
            *counts.entry(word).or_default() += 1;
            if a.all || word != "done" {
                lines.push(format!("{i:>5}  {name:<width$}  {word:<8}  {detail}"));
            }
        }
        for l in &lines {
            println!("{l}");
        }
        let summary: Vec<String> = ["done", "running", "queued", "held", "failed", "stopped", "stale", "waiting"]
            .iter()
            .map(|w| format!("{} {w}", counts.get(w).copied().unwrap_or(0)))
            .collect();
        println!("sweep {}: {} runs: {}", p.file.name, p.plan.runs.len(), summary.join(", "));
        if let Some(pid) = &executor {
            println!("esrl sweep run (process {pid}) is running this sweep");
        }
        if a.wait {
            if timed_out && active {
                return Err(Exit {
                    code: 2,
                    message: format!("--timeout {}: runs are still running or queued", a.timeout.unwrap_or(0)),
                }
                .into());
            }
            if counts.get("done").copied().unwrap_or(0) != p.plan.runs.len() {
                return Err(Exit { code: 1, message: String::new() }.into());
            }
        }
        return Ok(());
    }
}

fn collect_cmd(a: CollectArgs) -> Result<()> {
    let p = a.target.plan()?;
    p.refuse_stale()?;
    // One table per map and per value of the axes beyond variant and seed.
    let mut groups: BTreeMap<String, (String, Vec<PathBuf>)> = BTreeMap::new();
    let mut missing = Vec::new();
    for (r, cfg) in p.plan.runs.iter().zip(&p.configs) {
        if !matches!(p.dir.status(&r.name), RunStatus::Done(_)) {
            missing.push(r.name.clone());
            continue;
        }
        let stem = Path::new(&cfg.train.map).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let group = esrl_sweep::file::group_name(&stem, &r.spec.extras());
        // Two maps whose file names look alike must not share a table.
        let key = format!("{} {:?}", cfg.train.map, r.spec.extras());
        let entry = groups.entry(group.clone()).or_insert_with(|| (key.clone(), Vec::new()));
        if entry.0 != key {
            bail!(
                "two groups of runs would share the table {group} (maps {} and {}); give the map files distinct names",
                entry.0,
                key
            );
        }
        entry.1.push(p.dir.run_dir(&r.name));
    }
    if groups.is_empty() {
        bail!("no run of {} is done yet (esrl sweep status {} shows them)", p.file.name, a.target.file.display());
    }
    let collect = p.dir.root().join("collect");
    let mut index = format!("# Sweep {}: comparison tables\n\n", p.file.name);
    for (group, (_, runs)) in &groups {
        let out = collect.join(group);
        eprintln!("== {group}: {} runs", runs.len());
        println!("## {group}\n");
        crate::commands::compare::run(CompareArgs::for_collect(runs.clone(), a.method.clone(), out.clone(), a.quiet))
            .with_context(|| format!("comparing the runs of {group}"))?;
        println!();
        index.push_str(&format!("* [{group}]({group}/table.md): {} runs\n", runs.len()));
    }
    if !missing.is_empty() {
        index.push_str(&format!("\nNot done when collected ({}): {}\n", missing.len(), missing.join(", ")));
        eprintln!("note: {} of {} runs are not done and are not in the tables", missing.len(), p.plan.runs.len());
    }
    esrl_report::write_atomic(&collect.join("index.md"), index.as_bytes())?;
    eprintln!("wrote {} tables under {}", groups.len(), collect.display());
    Ok(())
}
