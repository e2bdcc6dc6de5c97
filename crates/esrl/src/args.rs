//! Argument groups shared between commands (flattened into each), and the typed flag values
//! that exist only on the command line (`auto` method, `both` properties, region selection).

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use esrl_check::{Method, Property, DEFAULT_MAX_STATES, DEFAULT_MAX_STEPS};
use esrl_env::{AnyEnv, EnvKind, Environment};
use std::path::PathBuf;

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
    /// The environment these flags name.
    pub fn load(&self) -> Result<AnyEnv> {
        let kind = self.env.unwrap_or(EnvKind::Racetrack);
        Ok(AnyEnv::load(
            kind,
            self.map.as_deref().unwrap_or(""),
            self.noise,
            self.obstacles.unwrap_or(esrl_env::minigrid::DEFAULT_OBSTACLES),
        )?)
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
    /// The method for an environment that is (or is not) finite.
    pub fn resolve(self, finite: bool) -> Result<Method> {
        Ok(match self {
            MethodFlag::Auto if finite => Method::Exact,
            MethodFlag::Auto => Method::Betting,
            MethodFlag::Exact if !finite => {
                bail!("--method exact needs a finite environment (Racetrack); use a statistical method such as clopper-pearson")
            }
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
    /// The return half-width for `kind`: as given, or 1 on Racetrack (the paper's), 0.01 on
    /// MiniGrid, whose returns lie in [−1, 1].
    pub fn eps_return(&self, kind: EnvKind) -> f64 {
        self.eps_return.unwrap_or(match kind {
            EnvKind::Racetrack => 1.0,
            EnvKind::Minigrid => 0.01,
        })
    }

    /// Checks the work bounds themselves.
    pub fn validate(&self) -> Result<()> {
        if self.max_steps.is_nan() || self.max_steps <= 0.0 || self.max_states == 0 {
            bail!("--max-steps and --max-states must be positive");
        }
        if !(self.eps > 0.0 && self.eps < 1.0) {
            bail!("--eps {}: the half-width of a probability lies strictly between 0 and 1, e.g. 0.01", self.eps);
        }
        Ok(())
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

/// `--regions all | selected | FILE`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Regions {
    /// Every region.
    All,
    /// The environment's selected regions.
    Selected,
    /// The cells marked `#` in an overlay file of the map's shape.
    File(PathBuf),
}

impl std::str::FromStr for Regions {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "all" => Regions::All,
            "selected" => Regions::Selected,
            "" => return Err("give all, selected or an overlay file".into()),
            file => Regions::File(PathBuf::from(file)),
        })
    }
}

impl Regions {
    /// The region indices of `env` this selection names (never empty).
    pub fn resolve<E: Environment>(&self, env: &E) -> Result<Vec<usize>> {
        let pick = |mask: &[bool]| (0..env.n_regions()).filter(|&r| mask[r]).collect::<Vec<usize>>();
        Ok(match self {
            Regions::All => (0..env.n_regions()).collect(),
            Regions::Selected => {
                let v = pick(env.selected());
                if v.is_empty() {
                    bail!("--regions selected: {} has no selected regions; give an overlay file", env.name());
                }
                v
            }
            Regions::File(path) => {
                let file = path.display().to_string();
                let text = esrl_env::files::read_text_limited(path, esrl_env::files::MAX_MAP_BYTES, "overlay file")
                    .map_err(|e| {
                        anyhow::anyhow!("--regions {file}: not all, selected, or a readable overlay file: {e}")
                    })?;
                let mask = esrl_env::grid::parse_overlay(&file, &text, env.layout(), env.region_cells())?;
                let v = pick(&mask);
                if v.is_empty() {
                    bail!("{file}: no region cell is marked with #");
                }
                v
            }
        })
    }
}

/// Worker threads: all cores by default; at least 1, at most 8 per core (64 at least).
pub fn resolve_threads(threads: Option<usize>) -> Result<usize> {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let max = (8 * cores).max(64);
    match threads {
        None => Ok(cores),
        Some(0) => bail!("--threads 0: give at least 1 worker thread (default: all {cores} cores)"),
        Some(n) if n > max => bail!("--threads {n}: at most {max} on this machine ({cores} cores)"),
        Some(n) => Ok(n),
    }
}
