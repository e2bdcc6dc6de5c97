//! Training a run into its run directory, resumable and bit-reproducible: the plan
//! ([`TrainPlan`]: configuration, environment, directory, resolved before the directory is
//! touched), then under the directory's lock the training loop with its stages, the
//! checkpoints, the final files and the final check. Progress and notes go to an
//! [`Observer`].

use crate::check::{check_finished_run, resolve_threads};
use crate::interrupt;
use crate::observe::{NotesOnly, Observer};
use crate::runconfig::{read_run_config, same_values};
use crate::subject::Subject;
use anyhow::{bail, Context, Result};
use esrl_check::Method;
use esrl_env::{with_env, with_finite_env, AnyEnv, Environment};
use esrl_learn::{EpisodeEnd, Trainer, BEST_WINDOW};
use esrl_nn::Policy;
use esrl_report::tensorboard::{EventWriter, EVENTS_FILE};
use esrl_report::write_atomic;
use esrl_stages::{Evaluator, RunConfig, StageKind};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// How a training command ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrainEnd {
    /// Every episode trained and the final files written.
    Complete,
    /// Stopped at `--stop-after` with a checkpoint.
    StoppedAfter,
    /// Stopped by Ctrl-C or SIGTERM with a checkpoint.
    Interrupted,
    /// Stopped at its deadline with a checkpoint (a sweep task near its time limit), after
    /// training this many episodes in this process.
    Deadline(u64),
}

/// Largest checkpoint read (a replay buffer of 10^8 MiniGrid transitions is about 6 GB).
const MAX_CHECKPOINT_BYTES: u64 = 64 << 30;

/// A training run, resolved and validated: [`TrainPlan::fresh`] or [`TrainPlan::resume`].
pub struct TrainPlan {
    cfg: RunConfig,
    /// config.toml as written (or as found, when resuming).
    text: String,
    dir: PathBuf,
    env: AnyEnv,
    resuming: bool,
    options: TrainOptions,
    /// Worker threads, resolved.
    threads: usize,
    /// Stop with a checkpoint at the first episode boundary after this instant.
    deadline: Option<std::time::Instant>,
    /// Print `progress EPISODE TOTAL` lines on stdout (the sweep executor's protocol).
    progress_lines: bool,
}

/// How a run is trained, beside its configuration.
#[derive(Clone, Debug, Default)]
pub struct TrainOptions {
    /// Stop (with a checkpoint) once this many episodes are done in total.
    pub stop_after: Option<u64>,
    /// Skip the check of the final policy.
    pub no_check: bool,
    /// Worker threads of the stages and the final check (results do not depend on it);
    /// default: all cores.
    pub threads: Option<usize>,
}

/// Refuses a directory that is neither new, nor empty, nor a run directory.
fn writable_run_dir(dir: &Path) -> Result<()> {
    if !esrl_report::rundir::is_run_dir_or_new(dir) {
        bail!(
            "{} is neither empty nor a run directory (it has no config.toml); esrl writes runs only into new or empty directories and its own run directories: choose another --out",
            dir.display()
        );
    }
    Ok(())
}

/// The run's environment; a stage that could need hours of simulation fails here, before
/// the first episode, not at the first stage.
pub fn load_env(cfg: &RunConfig) -> Result<AnyEnv> {
    let t = &cfg.train;
    let env = t.env_spec().load()?;
    if !cfg.stages.stage_points().is_empty() {
        with_env!(&env, e => esrl_stages::stage_task(e, &cfg.stages, t.seed, t.horizon, t.gamma, 1)
            .check_work(e, esrl_check::DEFAULT_MAX_STEPS)
            .context("stages: every evaluation stage would take hours; loosen stages.eps or stages.kappa")?);
    }
    Ok(env)
}

impl TrainPlan {
    /// A fresh run of `cfg` (whose config.toml is `text`) into `out`, by default
    /// `runs/MAP-VARIANT-seedS`; an existing run there is replaced only with `force`.
    pub fn fresh(
        cfg: RunConfig,
        text: String,
        out: Option<PathBuf>,
        force: bool,
        options: TrainOptions,
    ) -> Result<TrainPlan> {
        let map_stem =
            Path::new(&cfg.train.map).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let dir = out.unwrap_or_else(|| {
            PathBuf::from(format!("runs/{}-{}-seed{}", map_stem, cfg.variant_slug(), cfg.train.seed))
        });
        writable_run_dir(&dir)?;
        if dir.join("config.toml").exists() && !force {
            bail!(
                "run directory {} already exists; continue it with --resume {}, replace it with --force, or choose --out",
                dir.display(),
                dir.display()
            );
        }
        let env = load_env(&cfg)?;
        let threads = resolve_threads(options.threads)?;
        Ok(TrainPlan { cfg, text, dir, env, resuming: false, options, threads, deadline: None, progress_lines: false })
    }

    /// The run in `dir`, continued from its last checkpoint with its own configuration; a
    /// warning about the arithmetic it was trained with goes to `observer`.
    pub fn resume(dir: PathBuf, options: TrainOptions, observer: &dyn Observer) -> Result<TrainPlan> {
        let (cfg, text) = read_run_config(&dir)?;
        if let Some(w) = crate::runconfig::arithmetic_warning(&dir, &text) {
            observer.note(&w);
        }
        writable_run_dir(&dir)?;
        let env = load_env(&cfg)?;
        let threads = resolve_threads(options.threads)?;
        Ok(TrainPlan { cfg, text, dir, env, resuming: true, options, threads, deadline: None, progress_lines: false })
    }

    /// The run's directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Stops training with a checkpoint at the first episode boundary after `deadline`.
    pub fn with_deadline(mut self, deadline: Option<std::time::Instant>) -> TrainPlan {
        self.deadline = deadline;
        self
    }

    /// Prints `progress EPISODE TOTAL` lines on stdout, at most twice a second.
    pub fn with_progress_lines(mut self) -> TrainPlan {
        self.progress_lines = true;
        self
    }
}

/// Runs a planned training: takes the run directory's lock, trains (with stages), writes
/// the final files and checks the final policy.
pub fn execute(plan: TrainPlan, observer: &dyn Observer) -> Result<TrainEnd> {
    // One writer per run directory, from here until the process ends.
    let lock = esrl_report::rundir::RunLock::acquire(&plan.dir)?;
    execute_locked(plan, lock, observer)
}

/// [`execute`] with the run directory's lock already held (a sweep task takes it before it
/// decides how to start the run).
pub fn execute_locked(
    plan: TrainPlan,
    _lock: esrl_report::rundir::RunLock,
    observer: &dyn Observer,
) -> Result<TrainEnd> {
    let statistical = esrl_stages::Statistical { threads: plan.threads };
    let exact_stages = plan.cfg.stages.method == Method::Exact && plan.cfg.stages.kind != StageKind::None;
    let outcome = if exact_stages {
        with_finite_env!(&plan.env, e => train(e, &plan, &esrl_stages::Exact, observer)?,
            _ => bail!("stages.method = exact needs a finite environment"))
    } else {
        with_env!(&plan.env, e => train(e, &plan, &statistical, observer)?)
    };
    // The final check is part of finishing a run: a resumed finished run without it gets it.
    // The best network by the training window is checked the same way, into check-best/.
    let (end, policies) = outcome;
    if let Some((policy, best)) = policies {
        if plan.options.no_check {
            return Ok(end);
        }
        let TrainPlan { cfg, env, dir, threads, .. } = plan;
        let notes = NotesOnly(observer);
        if let Some(best) = best.filter(|_| !dir.join(BEST_CHECK_DIR).join("results.json").exists()) {
            let mut subject = Subject::of_run(&cfg, load_env(&cfg)?, best, &dir);
            subject.policy_file = dir.join(BEST_POLICY_FILE);
            check_finished_run(subject, threads, BEST_CHECK_DIR, &notes)?;
        }
        if esrl_report::rundir::FINAL_CHECK.iter().all(|f| !dir.join(f).exists()) {
            let subject = Subject::of_run(&cfg, env, policy, &dir);
            check_finished_run(subject, threads, "check", &notes)?;
        }
        board_final_checks(&dir, cfg.train.episodes)?;
    }
    Ok(end)
}

/// The final checks' measures into the run's event file, at the last episode (those of an
/// earlier completion are replaced): from `check/results.json` and `check-best/results.json`.
fn board_final_checks(dir: &Path, episodes: u64) -> Result<()> {
    let mut scalars: Vec<(String, f64)> = Vec::new();
    for (sub, prefix) in [("check", "check/final"), (BEST_CHECK_DIR, "check/best")] {
        let path = dir.join(sub).join("results.json");
        if !path.is_file() {
            continue;
        }
        let f = esrl_report::results::read_results(&path).with_context(|| format!("cannot read {}", path.display()))?;
        for (name, s) in [("goal", &f.goal_summary), ("return", &f.return_summary)] {
            let Some(s) = s else { continue };
            scalars.push((format!("{prefix}_{name}_mean"), s.mean));
            scalars.push((format!("{prefix}_{name}_mean_selected"), s.mean_selected));
            scalars.push((format!("{prefix}_{name}_variance"), s.variance));
        }
    }
    let path = dir.join(EVENTS_FILE);
    let mut board = EventWriter::resume(&path, episodes).with_context(|| format!("cannot write {}", path.display()))?;
    let refs: Vec<(&str, f64)> = scalars.iter().map(|(t, v)| (t.as_str(), *v)).collect();
    board
        .scalars(episodes, &refs)
        .and_then(|_| board.flush())
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Episodes in each window of training scalars written to the event file.
pub const BOARD_WINDOW: u64 = 100;

/// The training window that ends now, into the event file: the mean return, discounted
/// return, goal share and loss of the [`BOARD_WINDOW`] episodes before episode `n`, ε at the window's end
/// and the steps per second of wall time (stages included). From the trainer's records, so a
/// resumed run writes what an uninterrupted one would.
fn board_window<E: Environment>(t: &Trainer<E>, n: usize, board: &mut EventWriter) -> std::io::Result<()> {
    let w = (BOARD_WINDOW as usize).min(n);
    if w == 0 {
        return Ok(());
    }
    let window = &t.records[n - w..n];
    let mean = |f: &dyn Fn(&esrl_learn::trainer::EpisodeRecord) -> f64| window.iter().map(f).sum::<f64>() / w as f64;
    let losses: Vec<f64> = window.iter().map(|r| r.stats.mean_loss).filter(|l| l.is_finite()).collect();
    let loss = if losses.is_empty() { f64::NAN } else { losses.iter().sum::<f64>() / losses.len() as f64 };
    let steps: u64 = window.iter().map(|r| u64::from(r.stats.steps)).sum();
    let before = if n > w { t.records[n - w - 1].elapsed } else { 0.0 };
    let seconds = window[w - 1].elapsed - before;
    let last = &window[w - 1];
    board.scalars(
        n as u64,
        &[
            ("train/return", mean(&|r| r.stats.ret)),
            ("train/discounted_return", mean(&|r| r.stats.disc_ret)),
            ("train/goal_share", mean(&|r| f64::from(u8::from(r.stats.end == EpisodeEnd::Goal)))),
            ("train/epsilon", last.epsilon),
            ("train/loss", loss),
            ("train/steps_per_second", if seconds > 0.0 { steps as f64 / seconds } else { f64::NAN }),
        ],
    )
}

/// A stage's measures into the event file, at the episode it came after: mean E over the
/// map and the selected regions, its seconds, and the new distribution's normalised entropy
/// and share of the selected regions (EID: start regions; EPR: replay mass).
fn board_stage<E: Environment>(
    env: &E,
    kind: StageKind,
    o: &esrl_stages::StageOutcome,
    board: &mut EventWriter,
) -> std::io::Result<()> {
    let selected = env.selected();
    let mean = |v: &[f64], sel: bool| {
        let xs: Vec<f64> = v.iter().zip(selected).filter(|(_, &s)| s || !sel).map(|(x, _)| *x).collect();
        if xs.is_empty() {
            f64::NAN
        } else {
            xs.iter().sum::<f64>() / xs.len() as f64
        }
    };
    let d = &o.distribution;
    let entropy = -d.iter().filter(|&&p| p > 0.0).map(|&p| p * p.ln()).sum::<f64>();
    let normalised = if d.len() > 1 { entropy / (d.len() as f64).ln() } else { f64::NAN };
    let share: f64 = d.iter().zip(selected).filter(|(_, &s)| s).map(|(p, _)| *p).sum();
    let (entropy_tag, share_tag) = match kind {
        StageKind::Eid => ("stage/start_entropy", "stage/start_share_selected"),
        StageKind::Epr => ("stage/replay_entropy", "stage/replay_share_selected"),
        StageKind::None => return Ok(()),
    };
    board.scalars(
        o.episode,
        &[
            ("stage/mean_E", mean(&o.values, false)),
            ("stage/mean_E_selected", mean(&o.values, true)),
            ("stage/seconds", o.seconds),
            (entropy_tag, normalised),
            (share_tag, share),
        ],
    )
}

/// The run's directory as training starts: a resumed trainer, or a fresh one in a fresh (or
/// cleared) directory.
fn start<'e, E: Environment>(env: &'e E, p: &TrainPlan, observer: &dyn Observer) -> Result<Trainer<'e, E>> {
    let dir = &p.dir;
    let ckpt_path = dir.join("checkpoint.bin");
    // Temporary files of writes that a kill interrupted (this process holds the lock).
    esrl_report::rundir::remove_stale_temporaries(dir).with_context(|| format!("cleaning {}", dir.display()))?;
    if p.resuming && ckpt_path.exists() {
        let bytes = esrl_env::files::read_limited(&ckpt_path, MAX_CHECKPOINT_BYTES, "checkpoint")
            .with_context(|| format!("cannot read {}", ckpt_path.display()))?;
        return Trainer::resume(env, &p.cfg.train, &|stored| same_values(&p.cfg, stored), &bytes).with_context(|| {
            format!(
                "{} (replace the run with: esrl train --force --out {} [same settings])",
                ckpt_path.display(),
                dir.display()
            )
        });
    }
    if p.resuming {
        // Stopped before its first checkpoint: the run starts again from episode 0, which
        // gives the same run as if it had never stopped.
        observer.note(&format!("{}: no checkpoint yet, starting the run from its first episode", dir.display()));
    }
    // A fresh start: whatever esrl files a killed or replaced run left go (config.toml is
    // replaced, never removed, so the directory stays a run directory throughout).
    esrl_report::rundir::clear_run_files(dir).with_context(|| format!("cannot clear {}", dir.display()))?;
    write_atomic(&dir.join("config.toml"), p.text.as_bytes())?;
    std::fs::create_dir_all(dir.join("checkpoints")).with_context(|| format!("cannot create {}", dir.display()))?;
    Ok(Trainer::new(env, &p.cfg.train))
}

/// The final policy of a complete run, and the best one by the training window if there is one.
type FinalPolicies = Option<(Policy, Option<Policy>)>;

/// The best network by the training window, beside `policy.safetensors`.
pub const BEST_POLICY_FILE: &str = "policy-best.safetensors";

/// Where the final check of [`BEST_POLICY_FILE`] writes.
pub const BEST_CHECK_DIR: &str = "check-best";

/// Trains; returns how it ended, with the final policies once the run is complete.
fn train<E: Environment, V: Evaluator<E>>(
    env: &E,
    p: &TrainPlan,
    evaluator: &V,
    observer: &dyn Observer,
) -> Result<(TrainEnd, FinalPolicies)> {
    let (cfg, dir, text) = (&p.cfg, p.dir.as_path(), p.text.as_str());
    let mut trainer = start(env, p, observer)?;
    let episodes = cfg.train.episodes;
    if trainer.episode >= episodes {
        // Finishing is idempotent: a run killed while writing its final files gets them now.
        finish(&trainer, cfg, dir, text)?;
        observer.note(&format!(
            "run {} is complete ({} episodes); its final files are in place",
            dir.display(),
            trainer.episode
        ));
        return Ok((TrainEnd::Complete, Some(final_policies(&trainer))));
    }
    // The event file: a fresh run's new, a resumed run's cut back to its checkpoint.
    let events = dir.join(EVENTS_FILE);
    let board =
        if trainer.episode == 0 { EventWriter::create(&events) } else { EventWriter::resume(&events, trainer.episode) }
            .with_context(|| format!("cannot write {}", events.display()))?;
    let mut board = board;
    if trainer.episode > 0 && board.afresh() {
        // A resumed run whose stream is missing or unreadable (a run of an older esrl, a
        // damaged file): its training windows so far, from the trainer's records.
        for end in (BOARD_WINDOW..=trainer.episode).step_by(BOARD_WINDOW as usize) {
            board_window(&trainer, end as usize, &mut board)
                .with_context(|| format!("cannot write {}", events.display()))?;
        }
        board.flush().with_context(|| format!("cannot write {}", events.display()))?;
    }
    let board = std::cell::RefCell::new(board);
    let board_error = |e: std::io::Error| format!("cannot write {}: {e}", events.display());
    observer.start(&format!("{} {}", cfg.variant_name(), env.name()), episodes);
    observer.progress(trainer.episode, "");
    let mut recent = std::collections::VecDeque::with_capacity(100);
    let curve_points = crate::curve::curve_points(cfg);
    let every = if cfg.train.checkpoint_every == 0 { u64::MAX } else { cfg.train.checkpoint_every };
    let every_time = (cfg.train.checkpoint_minutes > 0.0)
        .then(|| std::time::Duration::from_secs_f64(cfg.train.checkpoint_minutes * 60.0));
    let mut last_checkpoint = std::time::Instant::now();
    let started = std::time::Instant::now();
    let first = trainer.episode;
    let mut steps = 0u64;
    let stop = p.options.stop_after.unwrap_or(u64::MAX).min(episodes);
    let mut stage_seconds = 0.0;
    let mut end = TrainEnd::StoppedAfter;
    let mut last_progress: Option<std::time::Instant> = None;
    let result = esrl_stages::train(
        &mut trainer,
        &cfg.stages,
        evaluator,
        stop,
        |t, rec| {
            steps += rec.stats.steps as u64;
            if recent.len() == 100 {
                recent.pop_front();
            }
            recent.push_back(rec.stats.end == EpisodeEnd::Goal);
            if t.episode % 50 == 0 || t.episode == episodes {
                let success = recent.iter().filter(|&&g| g).count() as f64 / recent.len() as f64;
                let eps = if rec.epsilon.is_nan() { String::new() } else { format!("ε {:.3}  ", rec.epsilon) };
                observer.progress(t.episode, &format!("{eps}goal {:.0}% (last 100)", 100.0 * success));
            }
            if t.episode % BOARD_WINDOW == 0 || t.episode == episodes {
                // Flushed at once: TensorBoard shows a run as it trains, and every event up
                // to a checkpoint's episode is in the file before the checkpoint lands.
                let mut b = board.borrow_mut();
                board_window(t, t.records.len(), &mut b).and_then(|_| b.flush()).map_err(board_error)?;
            }
            let checkpoint_now = t.episode % every == 0 && t.episode < episodes;
            let state_due = every_time.is_some_and(|d| last_checkpoint.elapsed() >= d) && t.episode < episodes;
            if checkpoint_now {
                save(t, cfg, dir, text, false).map_err(|e| format!("{e:#}"))?;
                last_checkpoint = std::time::Instant::now();
            } else if state_due {
                // Time-based: the trainer state only; the policy snapshots in checkpoints/
                // stay at fixed episode counts, so the run's files do not depend on timing.
                save_state(t, dir, text).map_err(|e| format!("{e:#}"))?;
                last_checkpoint = std::time::Instant::now();
            }
            if !checkpoint_now && t.episode < episodes && curve_points.contains(&t.episode) {
                // At every stage point a snapshot, with stages or without: a baseline's
                // learning curve is read from them (`crate::curve`).
                write_snapshot(t, cfg, dir).map_err(|e| format!("{e:#}"))?;
            }
            if p.progress_lines && last_progress.is_none_or(|l| l.elapsed().as_secs_f64() >= 0.5) {
                // The executor reads these; when it is gone, stop as if interrupted.
                use std::io::Write;
                if writeln!(std::io::stdout(), "progress {} {episodes}", t.episode)
                    .and_then(|_| std::io::stdout().flush())
                    .is_err()
                {
                    interrupt::request();
                }
                last_progress = Some(std::time::Instant::now());
            }
            if interrupt::requested() {
                end = TrainEnd::Interrupted;
                return Ok(std::ops::ControlFlow::Break(()));
            }
            if p.deadline.is_some_and(|d| std::time::Instant::now() >= d) {
                end = TrainEnd::Deadline(t.episode - first);
                return Ok(std::ops::ControlFlow::Break(()));
            }
            Ok(std::ops::ControlFlow::Continue(()))
        },
        |t, outcome| {
            stage_seconds += outcome.seconds;
            let mean = outcome.values.iter().sum::<f64>() / outcome.values.len().max(1) as f64;
            observer.detail(&format!(
                "stage {}/{} after {} episodes: mean E {:.4} ({:.2} s)",
                outcome.index, cfg.stages.count, outcome.episode, mean, outcome.seconds
            ));
            let record = esrl_report::stagefiles::StageRecord {
                index: outcome.index,
                episode: outcome.episode,
                seconds: outcome.seconds,
                results: &outcome.results,
                values: &outcome.values,
                distribution: &outcome.distribution,
            };
            esrl_report::stagefiles::write_stage(t.env(), &stage_header(t.env(), cfg), dir, &record)
                .map_err(|e| format!("{e:#}"))?;
            let mut b = board.borrow_mut();
            board_stage(t.env(), cfg.stages.kind, outcome, &mut b).and_then(|_| b.flush()).map_err(board_error)?;
            replay_shares(t, cfg, dir, outcome.index).map_err(|e| format!("{e:#}"))
        },
    );
    result?;
    board.into_inner().flush().with_context(|| format!("cannot write {}", events.display()))?;
    let complete = trainer.episode >= episodes;
    if complete {
        end = TrainEnd::Complete;
    }
    if complete {
        finish(&trainer, cfg, dir, text)?;
    } else {
        // Stopped early (interrupt, deadline, --stop-after): the state only, unless this is
        // one of the fixed snapshot counts, so the run's files do not depend on when it stopped.
        if cfg.train.checkpoint_every > 0 && trainer.episode % cfg.train.checkpoint_every == 0 {
            save(&trainer, cfg, dir, text, false)?;
        } else {
            save_state(&trainer, dir, text)?;
        }
        write_intensity(&trainer, cfg, dir)?;
    }
    observer.finish();
    if !complete {
        observer.note(&format!(
            "stopped after {} of {} episodes; continue with: esrl train --resume {}",
            trainer.episode,
            episodes,
            dir.display()
        ));
    }
    let secs = started.elapsed().as_secs_f64();
    let success = recent.iter().filter(|&&g| g).count() as f64 / recent.len().max(1) as f64;
    observer.note(&format!(
        "{}: trained {} episodes ({steps} steps) in {secs:.1} s ({stage_seconds:.1} s in evaluation stages): {:.0} steps/s; goal in {:.0}% of the last {} episodes",
        cfg.variant_name(),
        trainer.episode - first,
        steps as f64 / (secs - stage_seconds).max(1e-9),
        100.0 * success,
        recent.len()
    ));
    observer.note(&format!("run directory: {}", dir.display()));
    Ok((end, complete.then(|| final_policies(&trainer))))
}

/// The run's training intensity files (`intensity.csv` and its heat maps).
fn write_intensity<E: Environment>(t: &Trainer<E>, cfg: &RunConfig, dir: &Path) -> Result<()> {
    let intensity = esrl_report::stagefiles::Intensity {
        starts_per_region: &t.start_counts,
        used_per_cell: t.used_per_cell(),
        episode: t.episode,
    };
    Ok(esrl_report::stagefiles::write_intensity(t.env(), &intensity, &cfg.variant_name(), dir)?)
}

/// What the stage files say of this run, from its configuration.
fn stage_header<E: Environment>(env: &E, cfg: &RunConfig) -> esrl_report::stagefiles::StageHeader {
    let st = &cfg.stages;
    esrl_report::stagefiles::StageHeader {
        variant: cfg.variant_name(),
        distribution_kind: match st.kind {
            StageKind::Eid => "start",
            StageKind::Epr => "replay",
            StageKind::None => "none",
        },
        objective: st.objective,
        method: st.method,
        eps: st.eps,
        kappa: st.kappa,
        return_range: st.return_range.as_str(),
        clamp_each_run: st.clamp_each_run,
        return_interval: st.return_range.interval(env.rewards(), cfg.train.gamma, cfg.train.horizon),
    }
}

/// The final policy and the best one by the training window.
fn final_policies<E: Environment>(t: &Trainer<E>) -> (Policy, Option<Policy>) {
    (t.policy(), t.best_policy().map(|(p, _)| p))
}

/// EPR: the replay shares of the interval that ends now (after stage `index − 1`), and the
/// counters that start the next interval (at stage `index`; at the end, `index` is past the
/// last stage and only the last interval is written).
fn replay_shares<E: Environment>(t: &Trainer<E>, cfg: &RunConfig, dir: &Path, index: usize) -> Result<()> {
    if cfg.stages.kind != StageKind::Epr {
        return Ok(());
    }
    let Some(now) = t.replay_draws() else { return Ok(()) };
    if index > 1 {
        esrl_report::stagefiles::write_replay_shares(t.env(), &cfg.variant_name(), dir, index - 1, &now)?;
    }
    if index as u64 <= cfg.stages.count {
        esrl_report::stagefiles::write_replay_counters(dir, index, &now.0, &now.1)?;
    }
    Ok(())
}

/// Policy file metadata: what the network is for and where it came from.
pub fn policy_metadata<E: Environment>(env: &E, cfg: &RunConfig, rule: &str, episode: u64) -> BTreeMap<String, String> {
    let t = &cfg.train;
    let mut m = BTreeMap::new();
    m.insert("env".into(), env.name());
    m.insert("obstacles".into(), t.obstacles.to_string());
    m.insert("map".into(), t.map.clone());
    if let Some(noise) = t.noise {
        m.insert("noise".into(), noise.to_string());
    }
    m.insert("horizon".into(), t.horizon.to_string());
    m.insert("gamma".into(), t.gamma.to_string());
    m.insert("observation".into(), env.obs_layout());
    m.insert("n_actions".into(), env.n_actions().to_string());
    m.insert("algorithm".into(), t.algo.as_str().into());
    m.insert("variant".into(), cfg.variant_name());
    m.insert("action_rule".into(), rule.into());
    m.insert("seed".into(), t.seed.to_string());
    m.insert("episodes".into(), episode.to_string());
    m.insert("esrl_version".into(), env!("CARGO_PKG_VERSION").into());
    m
}

/// A checkpoint at a fixed episode count: the policy snapshot, then the trainer state; with
/// `last`, the final policy.safetensors before the state that marks the run complete.
fn save<E: Environment>(t: &Trainer<E>, cfg: &RunConfig, dir: &Path, text: &str, last: bool) -> Result<()> {
    check_finite(t)?;
    let bytes = write_snapshot(t, cfg, dir)?;
    if last {
        // The best network by the training window, beside the final one (written first: the
        // final policy marks a finished run's files as in place).
        if let Some((best, b)) = t.best_policy() {
            let mut meta = policy_metadata(t.env(), cfg, best.rule.as_str(), b.episode);
            meta.insert("selected_by".into(), format!("best mean training return of {BEST_WINDOW} episodes"));
            meta.insert("window_mean_return".into(), format!("{}", b.score));
            write_atomic(&dir.join(BEST_POLICY_FILE), &esrl_nn::to_safetensors(&best.net, &meta))?;
        }
        write_atomic(&dir.join("policy.safetensors"), &bytes)?;
    }
    save_state(t, dir, text)
}

/// Writes the policy snapshot of the current episode (`checkpoints/policy-EPISODE.safetensors`)
/// and returns its bytes.
fn write_snapshot<E: Environment>(t: &Trainer<E>, cfg: &RunConfig, dir: &Path) -> Result<Vec<u8>> {
    let policy = t.policy();
    let meta = policy_metadata(t.env(), cfg, policy.rule.as_str(), t.episode);
    let bytes = esrl_nn::to_safetensors(&policy.net, &meta);
    write_atomic(&dir.join("checkpoints").join(format!("policy-{:07}.safetensors", t.episode)), &bytes)?;
    Ok(bytes)
}

/// Refuses to save a diverged network (it would replace the last good checkpoint).
fn check_finite<E: Environment>(t: &Trainer<E>) -> Result<()> {
    if t.policy().net.params.iter().any(|v| !v.is_finite()) {
        bail!(
            "training diverged: the network has non-finite weights after {} episodes; lower the learning rate (dqn.lr, or a2c.actor_lr and a2c.critic_lr) and train again with --force",
            t.episode
        );
    }
    Ok(())
}

/// The trainer state and the metrics so far.
fn save_state<E: Environment>(t: &Trainer<E>, dir: &Path, text: &str) -> Result<()> {
    check_finite(t)?;
    write_atomic(&dir.join("metrics.csv"), t.metrics_csv().as_bytes())?;
    write_atomic(&dir.join("checkpoint.bin"), &t.checkpoint(text))?;
    Ok(())
}

/// Writes every final file of a complete run (policy, metrics, checkpoint, intensity, stage
/// summary). Idempotent: the bytes depend on the trainer state only, so `--resume` of a run
/// killed half-way through finishing writes the same files again.
fn finish<E: Environment>(t: &Trainer<E>, cfg: &RunConfig, dir: &Path, text: &str) -> Result<()> {
    std::fs::create_dir_all(dir.join("checkpoints")).with_context(|| format!("cannot create {}", dir.display()))?;
    save(t, cfg, dir, text, true)?;
    write_intensity(t, cfg, dir)?;
    if !cfg.stages.stage_points().is_empty() {
        esrl_report::stagefiles::write_stage_summary(dir)?;
        replay_shares(t, cfg, dir, cfg.stages.count as usize + 1)?;
    }
    Ok(())
}
