//! Sweeps as esrl runs them: a sweep file resolved into a [`SweepPlan`] (every run's
//! configuration validated exactly as `esrl train` validates it, every run named, so a bad
//! value fails in the first second naming the sweep file's line), each run's state against
//! the plan, one run of a sweep ([`run_one`], what every task executes) and the local
//! executor ([`execute`]), which reports through an [`Observer`]; each run's state
//! ([`status`]) and the sweep as Slurm job arrays ([`submit`]).

use crate::interrupt::{self, Exit};
use crate::observe::Observer;
use crate::runconfig::{read_run_config, same_values};
use crate::subject::MAX_POLICY_BYTES;
use crate::train::{execute_locked, load_env, TrainEnd, TrainOptions, TrainPlan};
use anyhow::{anyhow, bail, Context, Result};
use esrl_stages::RunConfig;
use esrl_sweep::local::{self, Ended, Event, Task};
use esrl_sweep::slurm::{self, JobScript};
use esrl_sweep::state::{unix_now, Record, RunStatus, SweepDir};
use esrl_sweep::{run_name, NamedRun, Plan, SweepFile};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A sweep resolved: every run's configuration validated and named.
pub struct SweepPlan {
    /// The sweep file.
    pub file: SweepFile,
    /// Its directory.
    pub dir: SweepDir,
    /// The named runs and the plan's fingerprint.
    pub plan: Plan,
    /// Each run's configuration, in plan order.
    pub configs: Vec<RunConfig>,
    /// What the expansion left out.
    pub left: esrl_sweep::file::LeftOut,
}

/// The configuration `--set` values resolve to, as `esrl train` resolves them.
fn resolve(set: Vec<String>) -> Result<(RunConfig, String)> {
    let (cfg, text) = crate::runconfig::resolve(toml::Table::new(), &set, "command line")?;
    load_env(&cfg)?;
    Ok((cfg, text))
}

/// `KEY=VALUE` of one setting.
fn set_arg(key: &str, value: &toml::Value) -> String {
    format!("{key}={value}")
}

/// A sweep file and where its directory is.
#[derive(Clone, Debug)]
pub struct Target {
    /// The sweep file.
    pub file: PathBuf,
    /// Its directory [default: the file's `out`].
    pub out: Option<PathBuf>,
}

impl Target {
    /// Reads, expands and validates the sweep.
    pub fn plan(&self) -> Result<SweepPlan> {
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
    pub fn plan_one(&self, index: usize, expect: Option<&str>) -> Result<OneRun> {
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
pub struct OneRun {
    /// The sweep's directory.
    pub dir: SweepDir,
    /// The run.
    pub run: NamedRun,
    /// Its configuration.
    pub config: RunConfig,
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
pub fn policy_reads_back(run_dir: &Path) -> bool {
    let reads = |name: &str| {
        esrl_env::files::read_limited(&run_dir.join(name), MAX_POLICY_BYTES, "policy file")
            .is_ok_and(|b| esrl_nn::from_safetensors(&b).is_ok())
    };
    // The best-window network, where the run has one, too.
    reads("policy.safetensors")
        && (!run_dir.join("policy-best.safetensors").exists() || reads("policy-best.safetensors"))
}

/// A run directory's state; one trained with other settings than `config` is `Err` with
/// the fields that differ.
pub fn run_status(dir: &SweepDir, name: &str, config: &RunConfig) -> std::result::Result<RunStatus, String> {
    let run_dir = dir.run_dir(name);
    if run_dir.join("config.toml").exists() {
        match read_run_config(&run_dir) {
            Ok((_, text)) if same_values(config, &text) => {}
            Ok((stored, _)) => {
                let mut fields = crate::runconfig::differing_fields(&stored, config);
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
    pub fn status(&self, i: usize) -> std::result::Result<RunStatus, String> {
        run_status(&self.dir, &self.plan.runs[i].name, &self.configs[i])
    }

    /// Refuses to go on while any run directory holds other settings than the plan's.
    pub fn refuse_stale(&self) -> Result<()> {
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
    Target { file: file.to_path_buf(), out: None }.plan().map(|_| ())
}

/// The runs a sweep file gives, in plan order: each run's name and resolved configuration
/// (what `esrl reproduce` checks every run directory against).
pub fn planned_runs(file: &Path) -> Result<Vec<(String, RunConfig)>> {
    let p = Target { file: file.to_path_buf(), out: None }.plan()?;
    Ok(p.plan.runs.iter().map(|r| r.name.clone()).zip(p.configs).collect())
}

/// Seconds as `1 h 02 min`, `3 min 20 s` or `12 s`.
pub fn human(secs: f64) -> String {
    let s = secs.round() as u64;
    if s >= 3600 {
        format!("{} h {:02} min", s / 3600, s / 60 % 60)
    } else if s >= 60 {
        format!("{} min {:02} s", s / 60, s % 60)
    } else {
        format!("{s} s")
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

/// One run of a sweep, what every task executes (`esrl sweep run-one`): run `index` of the
/// plan, refused when the plan's fingerprint is not `expect`, trained (or resumed) under its
/// lock with `threads` worker threads, stopped with a checkpoint after `deadline_seconds`,
/// its outcome recorded in the sweep's state. With `progress`, `progress EPISODE TOTAL`
/// lines go to standard output for the executor.
pub fn run_one(
    target: &Target,
    index: usize,
    expect: Option<&str>,
    threads: Option<usize>,
    deadline_seconds: Option<u64>,
    progress: bool,
    observer: &dyn Observer,
) -> Result<()> {
    let started = std::time::Instant::now();
    let started_unix = unix_now();
    let p = target.plan_one(index, expect)?;
    let run = &p.run;
    let threads = task_threads(threads)?;
    let name = &run.name;
    let dir = p.dir.run_dir(name);
    let stale = |e: String| anyhow!("{e}; remove that directory to train the run afresh, or restore the sweep file");
    // Done with a policy that reads back: nothing to do (a damaged policy trains again).
    let finished = || -> Result<bool> {
        if let RunStatus::Done(_) = run_status(&p.dir, name, &p.config).map_err(stale)? {
            if policy_reads_back(&dir) {
                observer.note(&format!("run {name} is done already"));
                return Ok(true);
            }
            observer.note(&format!(
                "run {name}: its policy.safetensors does not read back; resuming the run writes it again"
            ));
        }
        Ok(false)
    };
    if finished()? {
        return Ok(());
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
    if finished()? {
        return Ok(());
    }
    let resume = dir.join("config.toml").exists();
    p.dir.clear_record(name)?;
    observer.note(&format!("run {index} ({name}): {}", run.spec.set_args().join(" ")));
    let options = TrainOptions { stop_after: None, no_check: false, threads: Some(threads) };
    let plan = if resume {
        TrainPlan::resume(dir.clone(), options, observer)?
    } else {
        let (cfg, text) = crate::runconfig::resolve(toml::Table::new(), &run.spec.set_args(), "command line")?;
        TrainPlan::fresh(cfg, text, Some(dir.clone()), false, options)?
    };
    let deadline = deadline_seconds.and_then(|s| started.checked_add(std::time::Duration::from_secs(s)));
    let mut plan = plan.with_deadline(deadline);
    if progress {
        plan = plan.with_progress_lines();
    }
    let failed = |e: &anyhow::Error| -> Result<()> {
        p.dir.write_record(name, &Record::Failed { error: format!("{e:#}"), exit: None, finished: unix_now() })?;
        Ok(())
    };
    match execute_locked(plan, lock, observer) {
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

/// Default worker threads of a task: Slurm's allocation, else every core.
fn task_threads(threads: Option<usize>) -> Result<usize> {
    let from_slurm = std::env::var("SLURM_CPUS_PER_TASK").ok().and_then(|v| v.parse::<usize>().ok()).filter(|&n| n > 0);
    crate::check::resolve_threads(threads.or(from_slurm))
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

/// The local executor (`esrl sweep run`): every run of the sweep not done yet, `jobs` at a
/// time (default one per core), each a child process `esrl sweep run-one` logging into the
/// sweep's logs/; runs that failed before only with `retry_failed`. Progress (episodes of
/// all runs) and each run's end go to `observer`. Interrupts are counted and passed on to
/// the children, which stop with a checkpoint; the sweep then ends with status 130.
pub fn execute(target: &Target, jobs: Option<usize>, retry_failed: bool, observer: &dyn Observer) -> Result<()> {
    let p = target.plan()?;
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let jobs = resolve_jobs(jobs)?;
    let threads = (cores / jobs).max(1);
    p.refuse_stale()?;
    p.dir.create()?;
    let _lock = executor_lock(&p.dir)?;
    crate::process::self_command()?;
    interrupt::install_counting();
    let mut todo = Vec::new();
    let (mut done_before, mut failed_before) = (0, Vec::new());
    let mut tally = Tally::default();
    for (i, r) in p.plan.runs.iter().enumerate() {
        match p.dir.status(&r.name) {
            RunStatus::Done(_) if policy_reads_back(&p.dir.run_dir(&r.name)) => done_before += 1,
            RunStatus::Failed(_) if !retry_failed => failed_before.push(r.name.clone()),
            RunStatus::Running { holder } => tally.elsewhere.push(format!("{} (process {holder})", r.name)),
            _ => todo.push(i),
        }
    }
    let total = p.plan.runs.len();
    observer.note(&format!(
        "sweep {}: {total} runs, {done_before} done before, {} to run, {jobs} at a time ({threads} thread{} each); logs in {}/logs/",
        p.file.name,
        todo.len(),
        if threads == 1 { "" } else { "s" },
        p.dir.root().display()
    ));
    if !failed_before.is_empty() {
        observer.note(&format!(
            "skipping {} runs that failed before (--retry-failed runs them): {}",
            failed_before.len(),
            failed_before.join(", ")
        ));
    }
    if !tally.elsewhere.is_empty() {
        observer.note(&format!(
            "skipping {} runs another process is training: {}",
            tally.elsewhere.len(),
            tally.elsewhere.join(", ")
        ));
    }
    let n_todo = todo.len() + tally.elsewhere.len();
    let tasks: Vec<Task> = todo
        .iter()
        .map(|&i| {
            let mut command = crate::process::self_command().expect("found above");
            command.arg("sweep").arg("run-one").arg(&target.file).arg("--out").arg(p.dir.root());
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
    // Episodes of all runs to train, and trained: a resumed run's first progress line says
    // where it starts (only what it trains counts), a run that ends early takes its rest off.
    let mut length: u64 = todo.iter().map(|&i| p.plan.runs[i].episodes).sum();
    let mut position = 0u64;
    observer.start("sweep", length);
    let mut progress: BTreeMap<usize, u64> = BTreeMap::new();
    observer.progress(position, &tally.message(n_todo));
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
                    None => {
                        length = length.saturating_sub(episode);
                        observer.total(length);
                    }
                    Some(before) => position += episode.saturating_sub(before),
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
                    Some(&last) if ended == Ended::Exit(0) => position += episodes.saturating_sub(last),
                    Some(&last) => length = length.saturating_sub(episodes.saturating_sub(last)),
                    None => length = length.saturating_sub(episodes),
                }
                observer.total(length);
                let say = |line: String| observer.note(&line);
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
        observer.progress(position, &tally.message(n_todo));
    });
    observer.finish();
    let not_done = total - done_before - tally.done;
    observer.note(&format!(
        "sweep {}: {} of {total} runs done, {} failed, {not_done} not done",
        p.file.name,
        done_before + tally.done,
        tally.failed.len() + failed_before.len(),
    ));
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
    observer.note(&format!("compare them with: esrl sweep collect {}", target.file.display()));
    Ok(())
}

/// What `esrl sweep status` calls a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum RowState {
    /// Trained, its final files in place.
    Done,
    /// Being trained by a process here.
    Running,
    /// Waiting in Slurm's queue, or running there.
    Queued,
    /// Held in Slurm's queue until someone acts.
    Held,
    /// Failed, here or in Slurm.
    Failed,
    /// Stopped part-way; resumes from its checkpoint.
    Stopped,
    /// Trained for other settings than the sweep file's.
    Stale,
    /// Not started.
    Waiting,
}

impl RowState {
    /// Every state, in the order of the status summary.
    pub const ALL: [RowState; 8] = [
        RowState::Done,
        RowState::Running,
        RowState::Queued,
        RowState::Held,
        RowState::Failed,
        RowState::Stopped,
        RowState::Stale,
        RowState::Waiting,
    ];

    /// Its word in the status table.
    pub fn as_str(self) -> &'static str {
        match self {
            RowState::Done => "done",
            RowState::Running => "running",
            RowState::Queued => "queued",
            RowState::Held => "held",
            RowState::Failed => "failed",
            RowState::Stopped => "stopped",
            RowState::Stale => "stale",
            RowState::Waiting => "waiting",
        }
    }
}

/// One run's line in `esrl sweep status`: its index, state and detail.
pub struct StatusRow {
    /// The run's index in the plan.
    pub index: usize,
    /// Its state.
    pub state: RowState,
    /// What goes with it (time taken, process, Slurm's state, the error and the log).
    pub detail: String,
}

/// Each run's state (from the run directories, the sweep's records and Slurm's queue),
/// whether any is still running or queued, and the process running the sweep, if any.
pub fn status(p: &SweepPlan) -> (Vec<StatusRow>, bool, Option<String>) {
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
    let mut out = Vec::with_capacity(rows.len());
    for (i, status, queued) in &rows {
        let name = &p.plan.runs[*i].name;
        let slurm_note = |q: Option<&slurm::TaskState>| q.map(|q| format!(" (slurm {q})")).unwrap_or_default();
        let (state, detail) = match (status, *queued) {
            (Err(e), _) => (RowState::Stale, e.clone()),
            // As `execute` sees it: a done run whose policy does not read back trains again.
            (Ok(RunStatus::Done(_)), _) if !policy_reads_back(&p.dir.run_dir(name)) => (
                RowState::Stopped,
                "its policy does not read back; esrl sweep run trains it to its files again".to_string(),
            ),
            (Ok(RunStatus::Done(Record::Done { seconds, .. })), _) => (RowState::Done, human(*seconds)),
            (Ok(RunStatus::Running { holder }), q) => {
                (RowState::Running, format!("process {holder}{}", slurm_note(q.and(*queued))))
            }
            (Ok(RunStatus::Failed(Record::Failed { error, .. })), q) => (
                RowState::Failed,
                format!(
                    "{}{}; log {}",
                    error.lines().next().unwrap_or(""),
                    slurm_note(q.and(*queued)),
                    p.dir.log(name).display()
                ),
            ),
            (_, Some(q)) if q.is_active() => (RowState::Queued, format!("slurm {q}")),
            (_, Some(q)) if q.is_held() => (
                RowState::Held,
                format!("slurm {q}: release or resume it (scontrol release/resume), or cancel it and submit again"),
            ),
            (Ok(s), Some(q)) if !q.is_completed() => (
                RowState::Failed,
                format!(
                    "slurm {q}{}; log {}/logs/slurm-*",
                    if matches!(s, RunStatus::Stopped) { ", resumable" } else { "" },
                    p.dir.root().display()
                ),
            ),
            (Ok(RunStatus::Stopped), _) => (RowState::Stopped, "resumes from its checkpoint".to_string()),
            _ => (RowState::Waiting, String::new()),
        };
        out.push(StatusRow { index: *i, state, detail });
    }
    (out, active, executor)
}

/// `submit`'s settings: the Slurm resources of each task and what to do.
#[derive(Clone, Debug)]
pub struct SubmitSettings {
    /// Slurm partition.
    pub partition: Option<String>,
    /// Time limit per task, in Slurm's notation.
    pub time: String,
    /// CPUs per task.
    pub cpus_per_task: usize,
    /// Most tasks at a time.
    pub max_parallel: Option<usize>,
    /// Seconds before the limit at which a task stops with a checkpoint (default: a tenth).
    pub stop_before: Option<u64>,
    /// Write the job scripts (to `out` as well) without submitting them.
    pub dry_run: bool,
    /// Submit the runs that failed before too.
    pub retry_failed: bool,
}

/// The sweep as Slurm job arrays (`esrl sweep submit`): every run not done, not queued and
/// not running becomes a task of a job script under the sweep's slurm/ folder, submitted with
/// `sbatch` (or, with `dry_run`, written to `out`). Notes go to `observer`.
pub fn submit(target: &Target, a: &SubmitSettings, out: &mut dyn Write, observer: &dyn Observer) -> Result<()> {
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
    let p = target.plan()?;
    p.refuse_stale()?;
    let workdir = std::env::current_dir().context("cannot read the working directory")?;
    // #SBATCH lines take no shell quoting, and Slurm expands % in file names.
    for (what, path) in [
        ("the working directory", workdir.clone()),
        ("the sweep directory", p.dir.root().to_path_buf()),
        ("the sweep file", target.file.clone()),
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
    observer.note(&format!(
        "sweep {}: {} runs; {} done, {} failed before (--retry-failed submits them), {} running or queued; submitting {}",
        p.file.name,
        p.plan.runs.len(),
        skipped.0,
        skipped.1,
        skipped.2,
        pending.len()
    ));
    if pending.is_empty() {
        return Ok(());
    }
    let abs = |path: &Path| -> Result<PathBuf> {
        std::fs::canonicalize(path).with_context(|| format!("cannot resolve {}", path.display()))
    };
    let esrl = crate::process::self_command_words()?;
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
            sweep_file: abs(&target.file)?,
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
            writeln!(out, "# {}\n{}", path.display(), script.text())?;
            continue;
        }
        let sbatch = Command::new("sbatch").arg("--parsable").arg(&path).output().map_err(|e| {
            anyhow!(
                "cannot run sbatch ({e}): is this a Slurm login node? the job script is {}; submit it with: sbatch {}",
                path.display(),
                path.display()
            )
        })?;
        if !sbatch.status.success() {
            bail!("sbatch refused {}: {}", path.display(), String::from_utf8_lossy(&sbatch.stderr).trim());
        }
        let job = String::from_utf8_lossy(&sbatch.stdout).trim().split(';').next().unwrap_or("").to_string();
        if job.is_empty() || !job.bytes().all(|b| b.is_ascii_digit()) {
            bail!("sbatch printed {:?}, not a job id", String::from_utf8_lossy(&sbatch.stdout));
        }
        previous = Some(job.clone());
        slurm::record_job(
            p.dir.root(),
            &slurm::SubmittedJob { job: job.clone(), offset, plan: p.plan.fingerprint.clone() },
        )?;
        observer.note(&format!(
            "submitted job {job}: {} tasks (array {}), script {}",
            indices.len(),
            slurm::array_spec(&script.indices),
            path.display()
        ));
    }
    if !a.dry_run {
        observer.note(&format!("follow it with: esrl sweep status {}", target.file.display()));
    }
    Ok(())
}
