//! Choosing an environment at run time: [`EnvKind`] names one, [`EnvSpec`] gives it with
//! its settings, [`AnyEnv`] holds one, and [`with_env!`] / [`with_finite_env!`] run generic
//! code on whichever it is. This file is the one place that lists the environments: a new
//! one is a module beside `racetrack/` and `minigrid/` plus one arm in each enum and in each
//! `match` below.

use crate::minigrid::{MiniGrid, MiniGridError};
use crate::racetrack::{MapError, Racetrack};
use serde::{Deserialize, Serialize};

/// The environments esrl knows (Racetrack when none is named).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum EnvKind {
    /// Racetrack (finite: exact analysis available).
    #[default]
    Racetrack,
    /// MiniGrid with moving obstacles (statistical checking only).
    Minigrid,
}

impl EnvKind {
    /// Every kind, in the order of `--help`.
    pub const ALL: [EnvKind; 2] = [EnvKind::Racetrack, EnvKind::Minigrid];

    /// The name in files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            EnvKind::Racetrack => "racetrack",
            EnvKind::Minigrid => "minigrid",
        }
    }

    /// The map or layout used when none is given.
    pub fn default_map(self) -> &'static str {
        match self {
            EnvKind::Racetrack => "maze",
            EnvKind::Minigrid => "zigzag",
        }
    }

    /// Its task's step limit T and discount γ (the paper's: 100 and 0.99 on both), and the
    /// return half-width of a statistical check: 1 on Racetrack (the paper's, for returns of
    /// about ±100), 0.01 on MiniGrid, whose returns lie in [−1, 1].
    pub fn task_defaults(self) -> crate::TaskDefaults {
        match self {
            EnvKind::Racetrack => crate::TaskDefaults { horizon: 100, gamma: 0.99, eps_return: 1.0 },
            EnvKind::Minigrid => crate::TaskDefaults { horizon: 100, gamma: 0.99, eps_return: 0.01 },
        }
    }

    /// Whether its state space can be enumerated (exact analysis).
    pub fn is_finite(self) -> bool {
        matches!(self, EnvKind::Racetrack)
    }
}

impl std::fmt::Display for EnvKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for EnvKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        EnvKind::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| format!("unknown environment `{s}`; use racetrack or minigrid"))
    }
}

/// An environment as settings name it: its kind, its map and the settings of its kind, with
/// each kind's defaults stated once ([`EnvSpec::of`]). Its text form is the one esrl writes
/// into policy files and results (`racetrack:maze`, `minigrid:zigzag:6`).
#[derive(Clone, Debug, PartialEq)]
pub struct EnvSpec {
    /// The kind.
    pub kind: EnvKind,
    /// Racetrack map or MiniGrid layout: a shipped name or a file; empty: the kind's default.
    pub map: String,
    /// Racetrack noise; `None`: the map's own.
    pub noise: Option<f64>,
    /// MiniGrid: number of moving obstacles.
    pub obstacles: usize,
}

impl Default for EnvSpec {
    fn default() -> Self {
        EnvSpec::of(EnvKind::default())
    }
}

impl EnvSpec {
    /// `kind` with every setting at its default.
    pub fn of(kind: EnvKind) -> EnvSpec {
        EnvSpec { kind, map: kind.default_map().into(), noise: None, obstacles: crate::minigrid::DEFAULT_OBSTACLES }
    }

    /// Builds the environment (see [`AnyEnv::load`]).
    pub fn load(&self) -> Result<AnyEnv, EnvError> {
        AnyEnv::load(self.kind, &self.map, self.noise, self.obstacles)
    }

    /// The map's name as results and run names give it: a file's stem, a shipped name as it
    /// is, the kind's default when none is given.
    pub fn map_stem(&self) -> String {
        let map = if self.map.is_empty() { self.kind.default_map() } else { &self.map };
        std::path::Path::new(map).file_stem().map(|x| x.to_string_lossy().into_owned()).unwrap_or_default()
    }
}

impl std::fmt::Display for EnvSpec {
    /// `kind:map`, and `:obstacles` for MiniGrid (the form of [`crate::Environment::name`]).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.kind {
            EnvKind::Racetrack => write!(f, "racetrack:{}", self.map_stem()),
            EnvKind::Minigrid => write!(f, "minigrid:{}:{}", self.map_stem(), self.obstacles),
        }
    }
}

impl std::str::FromStr for EnvSpec {
    type Err = String;
    /// `kind[:map[:obstacles]]`; what is left out takes the kind's default.
    fn from_str(s: &str) -> Result<Self, String> {
        let mut parts = s.split(':');
        let mut spec = EnvSpec::of(parts.next().unwrap_or("").parse::<EnvKind>()?);
        if let Some(map) = parts.next().filter(|m| !m.is_empty()) {
            spec.map = map.into();
        }
        if let Some(n) = parts.next() {
            spec.obstacles = n.parse().map_err(|_| format!("`{s}`: the obstacle count `{n}` is not a whole number"))?;
        }
        if let Some(rest) = parts.next() {
            return Err(format!("`{s}`: unexpected `:{rest}`; write kind:map or minigrid:layout:obstacles"));
        }
        Ok(spec)
    }
}

/// Why an environment cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// A Racetrack map problem.
    #[error(transparent)]
    Map(#[from] MapError),
    /// A MiniGrid layout problem.
    #[error(transparent)]
    MiniGrid(#[from] MiniGridError),
    /// A setting that does not apply to this environment.
    #[error("{0}")]
    Setting(String),
}

/// One environment of any kind.
#[derive(Debug)]
pub enum AnyEnv {
    /// Racetrack.
    Racetrack(Racetrack),
    /// MiniGrid with moving obstacles.
    MiniGrid(MiniGrid),
}

impl AnyEnv {
    /// Loads `kind` on `map` (a shipped name or a file; empty: the kind's default), with the
    /// Racetrack noise (None: the map's) and the MiniGrid obstacle count.
    pub fn load(kind: EnvKind, map: &str, noise: Option<f64>, obstacles: usize) -> Result<AnyEnv, EnvError> {
        let map = if map.is_empty() { kind.default_map() } else { map };
        Ok(match kind {
            EnvKind::Racetrack => AnyEnv::Racetrack(Racetrack::load(map, noise)?),
            EnvKind::Minigrid => {
                if noise.is_some() {
                    return Err(EnvError::Setting(
                        "noise applies to Racetrack; MiniGrid's randomness is its moving obstacles".into(),
                    ));
                }
                let layout = (map != EnvKind::Minigrid.default_map()).then_some(map);
                AnyEnv::MiniGrid(MiniGrid::load(layout, obstacles)?)
            }
        })
    }

    /// Its kind.
    pub fn kind(&self) -> EnvKind {
        match self {
            AnyEnv::Racetrack(_) => EnvKind::Racetrack,
            AnyEnv::MiniGrid(_) => EnvKind::Minigrid,
        }
    }

    /// The noise in effect where the kind has one (Racetrack); `None` elsewhere.
    pub fn noise(&self) -> Option<f64> {
        match self {
            AnyEnv::Racetrack(e) => Some(e.noise()),
            AnyEnv::MiniGrid(_) => None,
        }
    }

    /// The map's or layout's name (shipped name or file stem).
    pub fn map_name(&self) -> &str {
        match self {
            AnyEnv::Racetrack(e) => e.map_name(),
            AnyEnv::MiniGrid(e) => e.layout_name(),
        }
    }

    /// A title (`Racetrack maze`) and a line of its settings (`noise 0.1`), for people.
    pub fn describe(&self) -> (String, String) {
        match self {
            AnyEnv::Racetrack(e) => (format!("Racetrack {}", e.map_name()), format!("noise {}", e.noise())),
            AnyEnv::MiniGrid(e) => {
                (format!("MiniGrid {}", e.layout_name()), format!("{} moving obstacles", e.n_obstacles()))
            }
        }
    }

    /// Replaces the selected regions by an overlay file's (`#` = selected).
    pub fn set_selected_overlay(&mut self, file: &str, text: &str) -> Result<(), crate::grid::OverlayError> {
        match self {
            AnyEnv::Racetrack(e) => e.set_selected_overlay(file, text),
            AnyEnv::MiniGrid(e) => e.set_selected_overlay(file, text),
        }
    }
}

/// Runs `$body` with `$e` bound to the concrete environment inside an [`AnyEnv`].
#[macro_export]
macro_rules! with_env {
    ($env:expr, $e:ident => $body:expr) => {
        match $env {
            $crate::AnyEnv::Racetrack($e) => $body,
            $crate::AnyEnv::MiniGrid($e) => $body,
        }
    };
}

/// Runs `$finite` with `$e` bound where the environment is a `FiniteEnvironment`, else
/// `$other`.
#[macro_export]
macro_rules! with_finite_env {
    ($env:expr, $e:ident => $finite:expr, _ => $other:expr) => {
        match $env {
            $crate::AnyEnv::Racetrack($e) => $finite,
            $crate::AnyEnv::MiniGrid(_) => $other,
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Environment;

    #[test]
    fn kinds_parse_print_and_load() {
        for k in EnvKind::ALL {
            assert_eq!(k.as_str().parse::<EnvKind>().unwrap(), k);
            let env = AnyEnv::load(k, "", None, 6).unwrap();
            assert_eq!(env.kind(), k);
            let regions = with_env!(&env, e => e.n_regions());
            assert!(regions > 0);
            assert_eq!(with_finite_env!(&env, _e => true, _ => false), k.is_finite());
        }
        assert!("foo".parse::<EnvKind>().unwrap_err().contains("racetrack or minigrid"));
        assert_eq!(EnvKind::default(), EnvKind::Racetrack);
        assert_eq!(AnyEnv::load(EnvKind::Racetrack, "", Some(0.25), 6).unwrap().noise(), Some(0.25));
        assert_eq!(AnyEnv::load(EnvKind::Minigrid, "", None, 6).unwrap().noise(), None);
    }

    #[test]
    fn an_env_spec_prints_as_the_environment_names_itself_and_parses_back() {
        for kind in EnvKind::ALL {
            let spec = EnvSpec::of(kind);
            let env = spec.load().unwrap();
            assert_eq!(spec.to_string(), with_env!(&env, e => e.name()));
            assert_eq!(spec.to_string().parse::<EnvSpec>().unwrap(), spec);
            assert_eq!(env.map_name(), spec.map_stem());
        }
        let s: EnvSpec = "minigrid:zigzag:3".parse().unwrap();
        assert_eq!((s.kind, s.map.as_str(), s.obstacles), (EnvKind::Minigrid, "zigzag", 3));
        assert_eq!("racetrack".parse::<EnvSpec>().unwrap(), EnvSpec::default());
        let file = EnvSpec { map: "tracks/my-map.track".into(), ..EnvSpec::default() };
        assert_eq!((file.map_stem().as_str(), file.to_string().as_str()), ("my-map", "racetrack:my-map"));
        assert!("minigrid:zigzag:six".parse::<EnvSpec>().unwrap_err().contains("not a whole number"));
        assert!("racetrack:maze:6:7".parse::<EnvSpec>().unwrap_err().contains("unexpected"));
        assert!(AnyEnv::load(EnvKind::Minigrid, "", Some(0.1), 6).is_err());
    }
}
