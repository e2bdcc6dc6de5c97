//! Resolving `--map NAME|PATH` (plus noise and a selected-region overlay) into an environment.

use anyhow::{Context, Result};
use esrl_env::racetrack::Racetrack;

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
