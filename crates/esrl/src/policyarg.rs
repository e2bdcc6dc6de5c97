//! Resolving `<policy.safetensors | run dir>` into a policy and the environment it runs on.

use anyhow::{anyhow, bail, Context, Result};
use esrl_learn::config::MAX_HORIZON;
use esrl_nn::{ActionRule, Policy};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// A policy with where it came from and what it is for.
pub struct LoadedPolicy {
    /// The policy.
    pub policy: Policy,
    /// The file it was read from.
    pub path: PathBuf,
    /// The run directory, if one was given.
    pub run_dir: Option<PathBuf>,
    /// Environment kind (`racetrack` or `minigrid`).
    pub env_kind: String,
    /// MiniGrid obstacle count.
    pub obstacles: usize,
    /// Map to use (flag, else run config, else metadata).
    pub map: Option<String>,
    /// Noise to use (flag, else run config, else metadata; None = map default).
    pub noise: Option<f64>,
    /// Step limit T.
    pub horizon: usize,
    /// Discount γ.
    pub gamma: f64,
}

/// Loads a policy file or a run directory's final policy. `greedy` forces argmax actions
/// for stochastic (actor) policies.
pub fn load_policy(arg: &str, map: Option<&str>, noise: Option<f64>, greedy: bool) -> Result<LoadedPolicy> {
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
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read policy file {}", path.display()))?;
    let (net, meta) = esrl_nn::from_safetensors(&bytes).with_context(|| format!("policy file {}", path.display()))?;
    let rule = match meta.get("action_rule").map(String::as_str) {
        Some("sample") if !greedy => ActionRule::Sample,
        _ => ActionRule::Greedy,
    };
    let mut cfg_map = None;
    let mut cfg_noise = None;
    let parsed = meta.get("env").and_then(|e| crate::maparg::parse_env_name(e));
    let mut env_kind = parsed.as_ref().map(|p| p.0.clone()).unwrap_or_else(|| "racetrack".into());
    let mut obstacles = parsed.as_ref().map(|p| p.2).unwrap_or(6);
    let (horizon, gamma);
    if let Some(d) = &run_dir {
        // The run's own configuration, validated with the same rules as `esrl train`.
        let cfg_path = d.join("config.toml");
        let text = std::fs::read_to_string(&cfg_path)
            .with_context(|| format!("{} is not a run directory (no readable config.toml)", d.display()))?;
        let table = text.parse::<toml::Table>().map_err(|e| anyhow!("{}: {e}", cfg_path.display()))?;
        let cfg = crate::runconfig::to_config(table, &cfg_path.display().to_string())?;
        cfg_map = Some(cfg.map);
        cfg_noise = cfg.noise;
        horizon = cfg.horizon;
        gamma = cfg.gamma;
        env_kind = cfg.env;
        obstacles = cfg.obstacles;
    } else {
        let file = path.display().to_string();
        horizon = meta_value(
            &meta,
            &file,
            "horizon",
            100usize,
            |&h| (1..=MAX_HORIZON).contains(&h),
            &format!("a step limit in 1..={MAX_HORIZON}"),
        )?;
        gamma = meta_value(&meta, &file, "gamma", 0.99f64, |g| (0.0..=1.0).contains(g), "a discount in [0, 1]")?;
        obstacles = meta_value(&meta, &file, "obstacles", obstacles, |_| true, "a whole number of obstacles")?;
    }
    if meta.contains_key("noise") {
        meta_value(
            &meta,
            &path.display().to_string(),
            "noise",
            0.0f64,
            |n| (0.0..=1.0).contains(n),
            "a probability in [0, 1]",
        )?;
    }
    let meta_map = meta.get("map").cloned().or_else(|| parsed.as_ref().map(|p| p.1.clone()));
    let meta_noise = meta.get("noise").and_then(|v| v.parse().ok());
    Ok(LoadedPolicy {
        policy: Policy { net, rule },
        path,
        run_dir,
        env_kind,
        obstacles,
        map: map.map(str::to_string).or(cfg_map).or(meta_map),
        noise: noise.or(cfg_noise).or(meta_noise),
        horizon,
        gamma,
    })
}

/// A metadata field of a policy file parsed and checked (`default` when absent): a value that
/// does not parse or fails `ok` is an error naming the file, the field and what it must be.
fn meta_value<T: FromStr>(
    meta: &BTreeMap<String, String>,
    file: &str,
    key: &str,
    default: T,
    ok: impl Fn(&T) -> bool,
    want: &str,
) -> Result<T> {
    let Some(text) = meta.get(key) else { return Ok(default) };
    match text.trim().parse::<T>() {
        Ok(v) if ok(&v) => Ok(v),
        _ => bail!("policy file {file}: metadata field `{key}` = `{text}` is not {want}; fix or remove it"),
    }
}
