//! `esrl train`: train a policy into a run directory, resumable and bit-reproducible.

use crate::maparg::{load_env, AnyEnv};
use crate::runconfig::{apply_env_defaults, read_table, set_dotted, to_config, to_config_unchecked, to_toml};
use anyhow::{bail, Context, Result};
use clap::Args;
use esrl_env::Environment;
use esrl_learn::{EpisodeEnd, TrainConfig, Trainer};
use esrl_report::write_atomic;
use esrl_stages::Evaluator;
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Arguments of `esrl train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// TOML configuration (see a run directory's config.toml for every field).
    config: Option<String>,
    /// Environment: racetrack or minigrid [config: env; default racetrack]. MiniGrid takes
    /// the paper's MiniGrid settings unless set: layout zigzag, 6 obstacles, hidden [128,128],
    /// lr 1e-4, 40,000 episodes, 3 stages.
    #[arg(long)]
    env: Option<String>,
    /// Map: a shipped name or a .track file (MiniGrid: a layout file) [config: map; default maze / zigzag].
    #[arg(long)]
    map: Option<String>,
    /// Algorithm: dqn, dqnpr, ddqn (dueling) or a2c [config: algo; default dqn].
    #[arg(long)]
    algo: Option<String>,
    /// Training episodes M [config: episodes; default M = P + N·L of the stage schedule:
    /// 110,000 for Racetrack, 40,000 for MiniGrid, as in the paper; baselines included].
    #[arg(long)]
    episodes: Option<u64>,
    /// Master seed [config: seed; default 1; at most 2^63 − 1, TOML's largest integer].
    #[arg(long, value_parser = clap::value_parser!(u64).range(..=i64::MAX as u64))]
    seed: Option<u64>,
    /// Racetrack noise [config: noise; default the map's].
    #[arg(long)]
    noise: Option<f64>,
    /// Evaluation stages: none, eid (reweight start regions) or epr (reweight replay)
    /// [config: stages.kind].
    #[arg(long)]
    stages: Option<String>,
    /// Objective of the stages: goal (probability) or return [config: stages.objective].
    #[arg(long)]
    objective: Option<String>,
    /// Override any field, e.g. --set dqn.lr=0.001 --set hidden=[128,128] (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Run directory [default runs/MAP-VARIANT-seedS, e.g. runs/maze-dqn-seed1 or
    /// runs/maze-eid-g-dqn-seed1].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its last checkpoint (from the start if it was
    /// stopped before its first one; a finished run gets its final files and check completed).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "map", "algo", "episodes", "seed", "noise", "set", "out", "stages", "objective"])]
    resume: Option<PathBuf>,
    /// Replace an existing run directory.
    #[arg(long)]
    force: bool,
    /// Stop (with a checkpoint) once this many episodes are done in total; continue later
    /// with --resume. For time-limited jobs.
    #[arg(long, value_name = "EPISODES")]
    stop_after: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Skip the exact check of the final policy (written to RUN/check).
    #[arg(long)]
    no_check: bool,
}

/// `esrl train`.
pub fn run(a: TrainArgs) -> Result<()> {
    let (cfg, dir, toml_text, resuming) = match &a.resume {
        Some(dir) => {
            let path = dir.join("config.toml");
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("{} is not a run directory (no config.toml)", dir.display()))?;
            let table = text.parse::<toml::Table>().with_context(|| format!("{}", path.display()))?;
            (to_config(table, &path.display().to_string())?, dir.clone(), text, true)
        }
        None => {
            let mut table = read_table(a.config.as_deref())?;
            let mut flag = |k: &str, v: Option<String>| -> Result<()> {
                if let Some(v) = v {
                    set_dotted(&mut table, k, &v)?;
                }
                Ok(())
            };
            flag("env", a.env.clone().map(|m| format!("{m:?}")))?;
            flag("map", a.map.clone().map(|m| format!("{m:?}")))?;
            flag("algo", a.algo.clone().map(|m| format!("{m:?}")))?;
            flag("episodes", a.episodes.map(|v| v.to_string()))?;
            flag("seed", a.seed.map(|v| v.to_string()))?;
            flag("noise", a.noise.map(|v| v.to_string()))?;
            flag("stages.kind", a.stages.clone().map(|m| format!("{m:?}")))?;
            flag("stages.objective", a.objective.clone().map(|m| format!("{m:?}")))?;
            for s in &a.set {
                let (k, v) =
                    s.split_once('=').with_context(|| format!("--set {s}: expected KEY=VALUE, e.g. dqn.lr=0.001"))?;
                set_dotted(&mut table, k.trim(), v.trim())?;
            }
            let source = a.config.clone().unwrap_or_else(|| "command line".into());
            // MiniGrid: the paper's MiniGrid settings where the user gave none.
            apply_env_defaults(&mut table)?;
            // Without an explicit episode count, every variant, baselines included, trains for
            // M = P + N·L of the stage schedule (the paper's 110,000 for Racetrack, 40,000 for
            // MiniGrid with the default schedules), so variants stay comparable.
            if !table.contains_key("episodes") {
                let probe = to_config_unchecked(table.clone(), &source)?;
                table.insert("episodes".into(), toml::Value::Integer(probe.stages.total_episodes() as i64));
            }
            let cfg = to_config(table, &source)?;
            let map_stem =
                Path::new(&cfg.map).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            let dir = a
                .out
                .clone()
                .unwrap_or_else(|| PathBuf::from(format!("runs/{}-{}-seed{}", map_stem, cfg.variant_slug(), cfg.seed)));
            let text = to_toml(&cfg)?;
            (cfg, dir, text, false)
        }
    };
    if !resuming && dir.join("config.toml").exists() && !a.force {
        bail!(
            "run directory {} already exists; continue it with --resume {}, replace it with --force, or choose --out",
            dir.display(),
            dir.display()
        );
    }
    let env = load_env(&cfg.env, &cfg.map, cfg.noise, cfg.obstacles)?;
    let exact_stages = cfg.stages.method == "exact";
    if exact_stages && cfg.stages.kind != esrl_learn::StageKind::None && matches!(env, AnyEnv::MiniGrid(_)) {
        bail!("stages.method = exact needs a finite environment; MiniGrid stages need a statistical method (okamoto, clopper-pearson, ...)");
    }
    // The stage task is built now, so an unknown stages.method or a stage that could need hours
    // of simulation fails before the first episode, not at the first stage.
    crate::with_env!(&env, e => {
        let task = esrl_stages::stage_task(e, &cfg.stages, cfg.seed, cfg.horizon, cfg.gamma, 1)?;
        if !cfg.stages.stage_points().is_empty() {
            task.check_work(e, esrl_check::DEFAULT_MAX_STEPS)
                .context("stages: every evaluation stage would take hours; loosen stages.eps or stages.kappa")?;
        }
    });
    // One writer per run directory, from here until the process ends.
    let _lock = esrl_report::rundir::RunLock::acquire(&dir)?;
    let opts = RunOptions { resuming, force: a.force, quiet: a.quiet, stop_after: a.stop_after };
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let statistical = esrl_stages::Statistical { threads };
    let complete = match &env {
        AnyEnv::Racetrack(env) if exact_stages => train(env, &cfg, &esrl_stages::Exact, &dir, &toml_text, opts)?,
        AnyEnv::Racetrack(env) => train(env, &cfg, &statistical, &dir, &toml_text, opts)?,
        AnyEnv::MiniGrid(env) => train(env, &cfg, &statistical, &dir, &toml_text, opts)?,
    };
    // The final check is part of finishing a run: a resumed finished run without it gets it.
    if complete && !a.no_check && !dir.join("check").join("results.json").exists() {
        crate::commands::check::check_finished_run(&dir, cfg.env == "racetrack")?;
    }
    Ok(())
}

/// Whether the configuration stored in a checkpoint is `cfg`: compared by value, so edits
/// to comments or layout of config.toml, or to the checkpoint frequency, do not matter.
fn same_config(cfg: &TrainConfig, stored: &str) -> bool {
    let Ok(table) = stored.parse::<toml::Table>() else { return false };
    let Ok(mut old) = to_config_unchecked(table, "checkpoint") else { return false };
    old.apply_algo();
    let mut new = cfg.clone();
    for c in [&mut old, &mut new] {
        c.checkpoint_every = 0;
        c.checkpoint_minutes = 0.0;
    }
    old == new
}

/// How `train` treats the run directory and the terminal.
struct RunOptions {
    resuming: bool,
    force: bool,
    quiet: bool,
    stop_after: Option<u64>,
}

/// Trains; returns whether the run is complete.
fn train<E: Environment, V: Evaluator<E>>(
    env: &E,
    cfg: &TrainConfig,
    evaluator: &V,
    dir: &Path,
    toml_text: &str,
    o: RunOptions,
) -> Result<bool> {
    let RunOptions { resuming, force, quiet, stop_after } = o;
    let ckpt_path = dir.join("checkpoint.bin");
    // Temporary files of writes that a kill interrupted (this process holds the lock).
    esrl_report::rundir::remove_stale_temporaries(dir).with_context(|| format!("cleaning {}", dir.display()))?;
    let mut trainer = if resuming && ckpt_path.exists() {
        let bytes = std::fs::read(&ckpt_path).with_context(|| format!("cannot read {}", ckpt_path.display()))?;
        Trainer::resume(env, cfg, &|stored| same_config(cfg, stored), &bytes).with_context(|| {
            format!(
                "{} (replace the run with: esrl train --force --out {} [same settings])",
                ckpt_path.display(),
                dir.display()
            )
        })?
    } else {
        if resuming {
            // Stopped before its first checkpoint: the run starts again from episode 0, which
            // gives the same run as if it had never stopped.
            eprintln!("{}: no checkpoint yet, starting the run from its first episode", dir.display());
        }
        if force || resuming {
            esrl_report::rundir::clear_except_lock(dir).with_context(|| format!("cannot clear {}", dir.display()))?;
        }
        std::fs::create_dir_all(dir.join("checkpoints")).with_context(|| format!("cannot create {}", dir.display()))?;
        write_atomic(&dir.join("config.toml"), toml_text.as_bytes())?;
        Trainer::new(env, cfg)
    };
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(cfg.episodes) };
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} episodes  {per_sec}  eta {eta}  {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(format!("{} {}", cfg.variant_name(), env.name()));
    bar.set_position(trainer.episode);
    let mut recent = std::collections::VecDeque::with_capacity(100);
    let every = if cfg.checkpoint_every == 0 { u64::MAX } else { cfg.checkpoint_every };
    let every_time =
        (cfg.checkpoint_minutes > 0.0).then(|| std::time::Duration::from_secs_f64(cfg.checkpoint_minutes * 60.0));
    let mut last_checkpoint = std::time::Instant::now();
    let started = std::time::Instant::now();
    let first = trainer.episode;
    let mut steps = 0u64;
    let stop = stop_after.unwrap_or(u64::MAX).min(cfg.episodes);
    if trainer.episode >= cfg.episodes {
        // Finishing is idempotent: a run killed while writing its final files gets them now.
        finish(&trainer, dir, toml_text)?;
        eprintln!("run {} is complete ({} episodes); its final files are in place", dir.display(), trainer.episode);
        return Ok(true);
    }
    let mut stage_seconds = 0.0;
    let result = esrl_stages::train(
        &mut trainer,
        evaluator,
        stop,
        |t, rec| {
            steps += rec.stats.steps as u64;
            if recent.len() == 100 {
                recent.pop_front();
            }
            recent.push_back(rec.stats.end == EpisodeEnd::Goal);
            if t.episode % 50 == 0 || t.episode == cfg.episodes {
                let success = recent.iter().filter(|&&g| g).count() as f64 / recent.len() as f64;
                let eps = if rec.epsilon.is_nan() { String::new() } else { format!("ε {:.3}  ", rec.epsilon) };
                bar.set_message(format!("{eps}goal {:.0}% (last 100)", 100.0 * success));
                bar.set_position(t.episode);
            }
            if t.episode % every == 0 && t.episode < cfg.episodes {
                save(t, dir, toml_text, false).map_err(|e| format!("{e:#}"))?;
                last_checkpoint = std::time::Instant::now();
            } else if every_time.is_some_and(|d| last_checkpoint.elapsed() >= d) && t.episode < cfg.episodes {
                // Time-based: the trainer state only; the policy snapshots in checkpoints/
                // stay at fixed episode counts, so the run's files do not depend on timing.
                save_state(t, dir, toml_text).map_err(|e| format!("{e:#}"))?;
                last_checkpoint = std::time::Instant::now();
            }
            Ok(())
        },
        |t, outcome| {
            stage_seconds += outcome.seconds;
            let mean = outcome.values.iter().sum::<f64>() / outcome.values.len().max(1) as f64;
            if !quiet {
                bar.suspend(|| {
                    eprintln!(
                        "stage {}/{} after {} episodes: mean E {:.4} ({:.2} s)",
                        outcome.index, cfg.stages.count, outcome.episode, mean, outcome.seconds
                    )
                });
            }
            crate::commands::stagefiles::write_stage(t.env(), cfg, dir, outcome).map_err(|e| format!("{e:#}"))
        },
    );
    result?;
    let complete = trainer.episode >= cfg.episodes;
    if complete {
        finish(&trainer, dir, toml_text)?;
    } else {
        save(&trainer, dir, toml_text, false)?;
        crate::commands::stagefiles::write_intensity(&trainer, dir)?;
    }
    bar.finish_and_clear();
    if !complete {
        eprintln!(
            "stopped after {} of {} episodes; continue with: esrl train --resume {}",
            trainer.episode,
            cfg.episodes,
            dir.display()
        );
    }
    let secs = started.elapsed().as_secs_f64();
    let done = trainer.episode - first;
    let success = recent.iter().filter(|&&g| g).count() as f64 / recent.len().max(1) as f64;
    eprintln!(
        "{}: trained {} episodes ({} steps) in {:.1} s ({:.1} s in evaluation stages): {:.0} steps/s; goal in {:.0}% of the last {} episodes",
        cfg.variant_name(),
        done,
        steps,
        secs,
        stage_seconds,
        steps as f64 / (secs - stage_seconds).max(1e-9),
        100.0 * success,
        recent.len()
    );
    eprintln!("run directory: {}", dir.display());
    Ok(complete)
}

/// Policy file metadata: what the network is for and where it came from.
pub fn policy_metadata<E: Environment>(
    env: &E,
    cfg: &TrainConfig,
    rule: &str,
    episode: u64,
) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("env".into(), env.name());
    m.insert("obstacles".into(), cfg.obstacles.to_string());
    m.insert("map".into(), cfg.map.clone());
    if let Some(noise) = cfg.noise {
        m.insert("noise".into(), noise.to_string());
    }
    m.insert("horizon".into(), cfg.horizon.to_string());
    m.insert("gamma".into(), cfg.gamma.to_string());
    m.insert("observation".into(), env.obs_layout());
    m.insert("n_actions".into(), env.n_actions().to_string());
    m.insert("algorithm".into(), cfg.algo.as_str().into());
    m.insert("variant".into(), cfg.variant_name());
    m.insert("action_rule".into(), rule.into());
    m.insert("seed".into(), cfg.seed.to_string());
    m.insert("episodes".into(), episode.to_string());
    m.insert("esrl_version".into(), env!("CARGO_PKG_VERSION").into());
    m
}

/// A checkpoint at a fixed episode count: the policy snapshot, then the trainer state; with
/// `last`, the final policy.safetensors before the state that marks the run complete.
fn save<E: Environment>(t: &Trainer<E>, dir: &Path, toml_text: &str, last: bool) -> Result<()> {
    let policy = t.policy();
    if policy.net.params.iter().any(|v| !v.is_finite()) {
        bail!(
            "training diverged: the network has non-finite weights after {} episodes; lower the learning rate (dqn.lr, or a2c.actor_lr and a2c.critic_lr) and train again with --force",
            t.episode
        );
    }
    let meta = policy_metadata(t.env(), t.config(), policy.rule.as_str(), t.episode);
    let bytes = esrl_nn::to_safetensors(&policy.net, &meta);
    write_atomic(&dir.join("checkpoints").join(format!("policy-{:07}.safetensors", t.episode)), &bytes)?;
    if last {
        write_atomic(&dir.join("policy.safetensors"), &bytes)?;
    }
    save_state(t, dir, toml_text)
}

/// The trainer state and the metrics so far.
fn save_state<E: Environment>(t: &Trainer<E>, dir: &Path, toml_text: &str) -> Result<()> {
    write_atomic(&dir.join("metrics.csv"), t.metrics_csv().as_bytes())?;
    write_atomic(&dir.join("checkpoint.bin"), &t.checkpoint(toml_text))?;
    Ok(())
}

/// Writes every final file of a complete run (policy, metrics, checkpoint, intensity, stage
/// summary). Idempotent: the bytes depend on the trainer state only, so `--resume` of a run
/// killed half-way through finishing writes the same files again.
fn finish<E: Environment>(t: &Trainer<E>, dir: &Path, toml_text: &str) -> Result<()> {
    std::fs::create_dir_all(dir.join("checkpoints")).with_context(|| format!("cannot create {}", dir.display()))?;
    save(t, dir, toml_text, true)?;
    crate::commands::stagefiles::write_intensity(t, dir)?;
    if !t.config().stages.stage_points().is_empty() {
        crate::commands::stagefiles::write_stage_summary(dir)?;
    }
    Ok(())
}
