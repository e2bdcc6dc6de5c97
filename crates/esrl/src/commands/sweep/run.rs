//! `esrl sweep run` (the local executor: child processes N at a time, their outcomes
//! recorded) and `esrl sweep run-one` (one run of a sweep, what every task executes).

use super::*;

/// Default worker threads of a task: Slurm's allocation, else every core.
fn task_threads(threads: Option<usize>) -> Result<usize> {
    let from_slurm = std::env::var("SLURM_CPUS_PER_TASK").ok().and_then(|v| v.parse::<usize>().ok()).filter(|&n| n > 0);
    crate::args::resolve_threads(threads.or(from_slurm))
}

pub(super) fn run_one_cmd(a: RunOneArgs) -> Result<()> {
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
    // Quiet (no bar), with the notes in the run's log.
    let observer = crate::terminal::Terminal::new(true, "episodes");
    let mut plan = args.plan(&observer)?.with_deadline(deadline);
    if a.progress {
        plan = plan.with_progress_lines();
    }
    let failed = |e: &anyhow::Error| -> Result<()> {
        p.dir.write_record(name, &Record::Failed { error: format!("{e:#}"), exit: None, finished: unix_now() })?;
        Ok(())
    };
    match train::execute_locked(plan, lock, &observer) {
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

pub(super) fn run_cmd(a: RunArgs) -> Result<()> {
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
