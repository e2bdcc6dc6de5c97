//! Resolving `<policy.safetensors | run dir>` into a policy and the environment it runs on.

use anyhow::{bail, Context, Result};
use esrl_nn::{ActionRule, Policy};
use std::path::{Path, PathBuf};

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
    let (mut horizon, mut gamma) = (100usize, 0.99f64);
    if let Some(d) = &run_dir {
        let text = std::fs::read_to_string(d.join("config.toml")).context("run directory without config.toml")?;
        let t: toml::Table = text.parse().context("config.toml")?;
        cfg_map = t.get("map").and_then(|v| v.as_str()).map(str::to_string);
        cfg_noise = t.get("noise").and_then(|v| v.as_float());
        horizon = t.get("horizon").and_then(|v| v.as_integer()).unwrap_or(100) as usize;
        gamma = t.get("gamma").and_then(|v| v.as_float()).unwrap_or(0.99);
        if let Some(k) = t.get("env").and_then(|v| v.as_str()) {
            env_kind = k.to_string();
        }
        if let Some(o) = t.get("obstacles").and_then(|v| v.as_integer()) {
            obstacles = o as usize;
        }
    } else {
        horizon = meta.get("horizon").and_then(|v| v.parse().ok()).unwrap_or(horizon);
        gamma = meta.get("gamma").and_then(|v| v.parse().ok()).unwrap_or(gamma);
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
