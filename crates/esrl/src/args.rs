//! Argument groups shared between commands (flattened into each), and the typed flag values
//! that exist only on the command line (`auto` method, `both` properties, region selection).

use anyhow::Result;
use clap::{Args, ValueEnum};
use esrl_check::{Method, Property, DEFAULT_MAX_STATES, DEFAULT_MAX_STEPS};
use esrl_env::{AnyEnv, EnvKind, EnvSpec};
pub use esrl_run::check::{resolve_threads, Regions};
use esrl_run::check::{MethodChoice, MethodSettings};

/// Which environment a command runs on.
#[derive(Args, Debug, Clone, Default)]
pub struct EnvArgs {
    /// Environment [default: racetrack; for `train`, the config's].
    #[arg(long, value_enum)]
    pub env: Option<EnvKind>,
    /// Map: a shipped name or a .track file (MiniGrid: zigzag or a layout file) [default:
    /// maze for Racetrack, zigzag for MiniGrid].
    #[arg(long)]
    pub map: Option<String>,
    /// Racetrack noise: probability that an action fails [default: the map's].
    #[arg(long)]
    pub noise: Option<f64>,
    /// MiniGrid: number of moving obstacles [default 6].
    #[arg(long)]
    pub obstacles: Option<usize>,
}

impl EnvArgs {
    /// The environment these flags name, the kind's defaults where a flag is not given.
    pub fn spec(&self) -> EnvSpec {
        let default = EnvSpec::of(self.env.unwrap_or_default());
        EnvSpec {
            map: self.map.clone().unwrap_or(default.map),
            noise: self.noise.or(default.noise),
            obstacles: self.obstacles.unwrap_or(default.obstacles),
            ..default
        }
    }

    /// The environment these flags name, built.
    pub fn load(&self) -> Result<AnyEnv> {
        Ok(self.spec().load()?)
    }
}

/// `--method`: a checking method, or `auto`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MethodFlag {
    /// Exact where the state space is finite, else betting (the fewest runs of the sound
    /// statistical methods; docs/decisions.md#betting).
    Auto,
    /// The paper's fixed run count n = ⌈ln(2/κ)/(2ε²)·range²⌉.
    Okamoto,
    /// Sequential and sound for probabilities (Bernstein for returns).
    ClopperPearson,
    /// Sequential empirical Bernstein, sound.
    Bernstein,
    /// A confidence sequence by betting (hedged capital): sound at every look, never more
    /// runs than okamoto, fewest where outcomes are nearly certain.
    Betting,
    /// Approximate (labelled so).
    Wilson,
    /// Approximate (labelled so).
    ChowRobbins,
    /// Backward induction on the induced Markov chain (finite environments).
    Exact,
}

impl MethodFlag {
    /// The method this flag asks for.
    pub fn choice(self) -> MethodChoice {
        MethodChoice::Given(match self {
            MethodFlag::Auto => return MethodChoice::Auto,
            MethodFlag::Exact => Method::Exact,
            MethodFlag::Okamoto => Method::Okamoto,
            MethodFlag::ClopperPearson => Method::ClopperPearson,
            MethodFlag::Bernstein => Method::Bernstein,
            MethodFlag::Betting => Method::Betting,
            MethodFlag::Wilson => Method::Wilson,
            MethodFlag::ChowRobbins => Method::ChowRobbins,
        })
    }
}

/// How a check is made: method, precision, and the bounds on its work.
#[derive(Args, Debug, Clone)]
pub struct MethodArgs {
    /// Checking method.
    #[arg(long, value_enum, default_value_t = MethodFlag::Auto)]
    pub method: MethodFlag,
    /// Half-width ε for the goal probability (the paper's final evaluation: 0.01).
    #[arg(long, default_value_t = 0.01)]
    pub eps: f64,
    /// Half-width ε for the discounted return [default: 1 for Racetrack, as in the paper;
    /// 0.01 for MiniGrid].
    #[arg(long)]
    pub eps_return: Option<f64>,
    /// Error probability κ: P(error > ε) < κ.
    #[arg(long, default_value_t = 0.05)]
    pub kappa: f64,
    /// Refuse, before starting, a statistical check that could need more simulated steps than
    /// this in the worst case (regions × most runs × T).
    #[arg(long, default_value_t = DEFAULT_MAX_STEPS, value_name = "STEPS")]
    pub max_steps: f64,
    /// Give up an exact analysis whose induced chain reaches more states than this (memory
    /// stays bounded; a few GB at the default).
    #[arg(long, default_value_t = DEFAULT_MAX_STATES, value_name = "STATES")]
    pub max_states: usize,
}

impl MethodArgs {
    /// The settings these flags give.
    pub fn settings(&self) -> MethodSettings {
        MethodSettings {
            method: self.method.choice(),
            eps: self.eps,
            eps_return: self.eps_return,
            kappa: self.kappa,
            max_steps: self.max_steps,
            max_states: self.max_states,
        }
    }
}

/// `--property`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PropertyFlag {
    /// Probability of reaching the goal within T steps without crashing.
    Goal,
    /// Expected discounted return.
    Return,
    /// Both.
    Both,
}

impl PropertyFlag {
    /// The properties it stands for.
    pub fn properties(self) -> Vec<Property> {
        match self {
            PropertyFlag::Goal => vec![Property::Goal],
            PropertyFlag::Return => vec![Property::Return],
            PropertyFlag::Both => vec![Property::Goal, Property::Return],
        }
    }
}
