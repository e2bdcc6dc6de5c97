//! Choosing an environment at run time: [`EnvKind`] names one, [`AnyEnv`] holds one, and
//! [`with_env!`] / [`with_finite_env!`] run generic code on whichever it is. This file is
//! the one place that lists the environments: a new one is a module beside `racetrack/`
//! and `minigrid/` plus one arm in each enum, [`AnyEnv::load`] and the two macros below.

use crate::minigrid::{MiniGrid, MiniGridError};
use crate::racetrack::{MapError, Racetrack};
use serde::{Deserialize, Serialize};

/// The environments esrl knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum EnvKind {
    /// Racetrack (finite: exact analysis available).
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

    /// Its task's step limit T and discount γ (the paper's: 100 and 0.99 on both).
    pub fn task_defaults(self) -> crate::TaskDefaults {
        match self {
            EnvKind::Racetrack | EnvKind::Minigrid => crate::TaskDefaults { horizon: 100, gamma: 0.99 },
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
        assert!(AnyEnv::load(EnvKind::Minigrid, "", Some(0.1), 6).is_err());
    }
}
