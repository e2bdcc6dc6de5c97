//! What a check is about: a policy, the environment it acts in, and the step limit and
//! discount that go with it, resolved once from a policy file, a run directory, or a run that
//! has just finished training (handed over in memory).

use crate::runconfig::read_run_config;
use anyhow::{anyhow, bail, Context, Result};
use esrl_env::{with_env, AnyEnv, EnvSpec};
use esrl_learn::MAX_HORIZON;
use esrl_nn::{ActionRule, Policy};
use esrl_stages::RunConfig;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// Largest policy file read.
pub const MAX_POLICY_BYTES: u64 = 1 << 30;

/// A policy with the environment and task settings it is checked on.
pub struct Subject {
    /// The policy.
    pub policy: Policy,
    /// The file it is (or was written to).
    pub policy_file: PathBuf,
    /// The hash of the file's bytes as read ([`esrl_report::results::policy_hash`]); None for
    /// a policy in memory, whose file is hashed when its results are written.
    pub policy_hash: Option<String>,
    /// The run directory, if it came from one.
    pub run_dir: Option<PathBuf>,
    /// The environment.
    pub env: AnyEnv,
    /// Map name or path as given.
    pub map: String,
    /// Racetrack: the noise in effect; None elsewhere.
    pub noise: Option<f64>,
    /// MiniGrid obstacles.
    pub obstacles: usize,
    /// Step limit T.
    pub horizon: usize,
    /// Discount γ.
    pub gamma: f64,
}

impl Subject {
    /// A run's final policy, in memory, with the run's own environment and settings.
    pub fn of_run(cfg: &RunConfig, env: AnyEnv, policy: Policy, dir: &Path) -> Subject {
        let noise = env.noise();
        Subject {
            policy,
            policy_file: dir.join("policy.safetensors"),
            policy_hash: None,
            run_dir: Some(dir.to_path_buf()),
            env,
            map: cfg.train.map.clone(),
            noise,
            obstacles: cfg.train.obstacles,
            horizon: cfg.train.horizon,
            gamma: cfg.train.gamma,
        }
    }

    /// Loads a policy file or a run directory's final policy. `map` and `noise` override
    /// the run's; `greedy` evaluates a stochastic (actor) policy by its most likely action.
    pub fn load(arg: &str, map: Option<&str>, noise: Option<f64>, greedy: bool) -> Result<Subject> {
        let map_flag = map;
        if let Some(n) = noise.filter(|n| !(0.0..=1.0).contains(n)) {
            bail!("--noise {n}: noise is the probability that an action fails, in [0, 1]");
        }
        let p = Path::new(arg);
        let (path, run_dir) = if p.is_dir() {
            let f = p.join("policy.safetensors");
            if !f.exists() {
                if let Some(pid) = esrl_report::rundir::writer(p) {
                    bail!(
                        "{} is being trained by esrl process {pid} and has no final policy yet; wait for it to finish",
                        p.display()
                    );
                }
                bail!(
                    "{} has no policy.safetensors (is the run finished? continue it with `esrl train --resume {}`)",
                    p.display(),
                    p.display()
                );
            }
            (f, Some(p.to_path_buf()))
        } else {
            (p.to_path_buf(), None)
        };
        let file = path.display().to_string();
        let bytes = esrl_env::files::read_limited(&path, MAX_POLICY_BYTES, "policy file")
            .with_context(|| format!("cannot read policy file {file}"))?;
        let (net, meta) = esrl_nn::from_safetensors(&bytes).with_context(|| format!("policy file {file}"))?;
        let rule = match esrl_learn::stated_action_rule(&meta).map_err(|e| anyhow!("policy file {file}: {e}"))? {
            ActionRule::Sample if !greedy => ActionRule::Sample,
            _ => ActionRule::Greedy,
        };
        // What the policy says of itself: `env = racetrack:maze` or `minigrid:zigzag:6`.
        let named = meta
            .get("env")
            .map(|e| {
                e.parse::<EnvSpec>().map_err(|err| anyhow!("policy file {file}: metadata field `env` = `{e}`: {err}"))
            })
            .transpose()?;
        // Whether that name gives the map (`racetrack` alone leaves it to the field `map`).
        let named_map = meta.get("env").is_some_and(|e| e.split(':').nth(1).is_some_and(|m| !m.is_empty()));
        let meta_noise =
            meta_value(&meta, &file, "noise", None, |n: &f64| (0.0..=1.0).contains(n), "a probability in [0, 1]")?;
        let (kind, run_map, run_noise, obstacles, horizon, gamma) = match &run_dir {
            // The run's own configuration, validated with the same rules as `esrl train`.
            Some(d) => {
                let (cfg, _) = read_run_config(d)?;
                let t = cfg.train;
                (t.env, Some(t.map), t.noise, t.obstacles, t.horizon, t.gamma)
            }
            None => {
                let spec = named.clone().unwrap_or_default();
                let (kind, map, obstacles) = (spec.kind, named_map.then_some(spec.map), spec.obstacles);
                let task = kind.task_defaults();
                let obstacles = meta_value(&meta, &file, "obstacles", Some(obstacles), |_| true, "a whole number")?;
                let horizon = meta_value(
                    &meta,
                    &file,
                    "horizon",
                    Some(task.horizon),
                    |h: &usize| (1..=MAX_HORIZON).contains(h),
                    &format!("a step limit in 1..={MAX_HORIZON}"),
                )?;
                let gamma = meta_value(
                    &meta,
                    &file,
                    "gamma",
                    Some(task.gamma),
                    |g: &f64| (0.0..=1.0).contains(g),
                    "a discount in [0, 1]",
                )?;
                (
                    kind,
                    map,
                    meta_noise,
                    obstacles.unwrap_or(spec.obstacles),
                    horizon.unwrap_or(task.horizon),
                    gamma.unwrap_or(task.gamma),
                )
            }
        };
        let meta_map = meta.get("map").cloned().or_else(|| named.filter(|_| named_map).map(|n| n.map));
        let map = map
            .map(str::to_string)
            .or(run_map)
            .or(meta_map)
            .with_context(|| format!("{file}: the policy does not say which map it was trained on; give --map"))?;
        let noise = noise.or(run_noise);
        let from = if map_flag.is_some() {
            "--map"
        } else if run_dir.is_some() {
            "the run's config.toml"
        } else {
            "the policy file's metadata"
        };
        let env = EnvSpec { kind, map: map.clone(), noise, obstacles }
            .load()
            .with_context(|| format!("the map `{map}` named by {from}"))?;
        if let (Some(d), None) = (&run_dir, map_flag) {
            check_trained_environment(d, &env, &map, meta.get("map"))?;
        }
        if let Some(n) = meta.get("n_actions") {
            if n.trim().parse::<usize>().ok() != Some(net.n_out()) {
                bail!("policy file {file}: metadata field `n_actions` = `{n}` but the network has {} outputs; fix or remove it", net.n_out());
            }
        }
        let noise = env.noise();
        Ok(Subject {
            policy: Policy { net, rule },
            policy_file: path,
            policy_hash: Some(esrl_report::results::policy_hash(&bytes)),
            run_dir,
            env,
            map,
            noise,
            obstacles,
            horizon,
            gamma,
        })
    }
}

/// Refuses to check a run on another environment than it was trained on: its checkpoint
/// records the environment's fingerprint (a map file edited since, or a relative map path
/// found from another folder, gives another), and the policy's metadata names the map.
fn check_trained_environment(dir: &Path, env: &AnyEnv, map: &str, meta_map: Option<&String>) -> Result<()> {
    if let Some(m) = meta_map.filter(|m| m.as_str() != map) {
        bail!(
            "{}: config.toml names the map `{map}` but policy.safetensors was trained on `{m}`; fix config.toml or give --map",
            dir.display()
        );
    }
    let trained = esrl_learn::checkpoint_environment_of(&dir.join("checkpoint.bin"));
    let now = with_env!(env, e => esrl_env::fingerprint(e));
    if trained.is_some_and(|t| t != now) {
        bail!(
            "{}: the map `{map}` (from config.toml) is not the one this run was trained on: the file was edited since, or a relative path now finds another file from this folder; give --map with the original map (run from the folder the run was trained in)",
            dir.display()
        );
    }
    Ok(())
}

/// A metadata field of a policy file parsed and checked (`default` when absent): a value that
/// does not parse or fails `ok` is an error naming the file, the field and what it must be.
fn meta_value<T: FromStr>(
    meta: &BTreeMap<String, String>,
    file: &str,
    key: &str,
    default: Option<T>,
    ok: impl Fn(&T) -> bool,
    want: &str,
) -> Result<Option<T>> {
    let Some(text) = meta.get(key) else { return Ok(default) };
    match text.trim().parse::<T>() {
        Ok(v) if ok(&v) => Ok(Some(v)),
        _ => bail!("policy file {file}: metadata field `{key}` = `{text}` is not {want}; fix or remove it"),
    }
}
