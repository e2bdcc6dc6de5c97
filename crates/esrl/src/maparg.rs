//! Resolving an environment from `--env`, `--map NAME|PATH`, noise, obstacle count and a
//! selected-region overlay; [`with_env!`] runs generic code on whichever it is.

use anyhow::{bail, Context, Result};
use esrl_env::racetrack::Racetrack;
use esrl_env::MiniGrid;

/// Loads a shipped map or a `.track` file, with optional noise override and overlay file.
pub fn load_racetrack(map: &str, noise: Option<f64>, overlay: Option<&str>) -> Result<Racetrack> {
    let mut t = Racetrack::load(map, noise)?;
    if let Some(path) = overlay {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("cannot read selected-region overlay {path}"))?;
        t.set_selected_overlay(path, &text)?;
    }
    Ok(t)
}

/// Either benchmark.
pub enum AnyEnv {
    /// Racetrack (finite: exact analysis available).
    Racetrack(Racetrack),
    /// MiniGrid with moving obstacles (statistical checking only).
    MiniGrid(MiniGrid),
}

/// Runs `$body` with `$e` bound to the concrete environment.
#[macro_export]
macro_rules! with_env {
    ($env:expr, $e:ident => $body:expr) => {
        match $env {
            $crate::maparg::AnyEnv::Racetrack($e) => $body,
            $crate::maparg::AnyEnv::MiniGrid($e) => $body,
        }
    };
}

/// Loads the environment `kind` (`racetrack` or `minigrid`) on `map`.
pub fn load_env(kind: &str, map: &str, noise: Option<f64>, obstacles: usize) -> Result<AnyEnv> {
    Ok(match kind {
        "racetrack" => AnyEnv::Racetrack(load_racetrack(map, noise, None)?),
        "minigrid" => {
            if noise.is_some() {
                bail!("--noise applies to Racetrack; MiniGrid's randomness is its moving obstacles");
            }
            let layout = if map == "zigzag" || map.is_empty() { None } else { Some(map) };
            AnyEnv::MiniGrid(MiniGrid::load(layout, obstacles)?)
        }
        other => bail!("unknown environment `{other}`; use racetrack or minigrid"),
    })
}

/// Splits an environment name written by esrl (`racetrack:maze`, `minigrid:zigzag:6`) into
/// kind, map and obstacle count.
pub fn parse_env_name(name: &str) -> Option<(String, String, usize)> {
    let mut parts = name.split(':');
    let kind = parts.next()?.to_string();
    let map = parts.next()?.to_string();
    let obstacles = parts.next().and_then(|v| v.parse().ok()).unwrap_or(6);
    Some((kind, map, obstacles))
}
