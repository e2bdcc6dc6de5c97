//! The settings of evaluation stages, and [`RunConfig`]: a training run's whole configuration,
//! the learners' [`TrainConfig`] composed with the stages' [`StagesConfig`]. Composition
//! happens here, above `esrl-learn` and `esrl-check`, so the learners know nothing of the
//! checker and the checker nothing of the learners.

use esrl_check::{Method, Property};
use esrl_env::EnvKind;
use esrl_learn::{Algo, ConfigError, ReplayKind, TrainConfig};
use serde::{Deserialize, Serialize};

/// Which evaluation stages shape training.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum StageKind {
    /// No stages (the baselines).
    None,
    /// Evaluation-based initial distribution (eq. 15).
    Eid,
    /// Evaluation-based prioritised replay (eq. 16).
    Epr,
}

impl StageKind {
    /// The name in files and on the command line: `none`, `eid` or `epr`.
    pub fn as_str(self) -> &'static str {
        match self {
            StageKind::None => "none",
            StageKind::Eid => "eid",
            StageKind::Epr => "epr",
        }
    }
}

/// Which interval the return objective R is normalised over: E(r_min) = 0, E(r_max) = 1,
/// linear between, clamped to [0, 1] (the paper's §3.1; see docs/decisions.md#return-normalisation).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReturnRange {
    /// The environment's negative and positive terminal rewards (Racetrack −50 and +100,
    /// MiniGrid −1 and +1), as in the paper's authors' own evaluation-stage code.
    Rewards,
    /// The bounds of the T-step discounted return (Racetrack about −333.6 and 100).
    Bounds,
}

impl ReturnRange {
    /// The interval `[r_min, r_max]` for an environment's rewards, T and γ.
    pub fn interval(self, rewards: esrl_env::RewardStructure, gamma: f64, horizon: usize) -> (f64, f64) {
        match self {
            ReturnRange::Rewards => (rewards.terminal_min, rewards.terminal_max),
            ReturnRange::Bounds => rewards.return_bounds(gamma, horizon),
        }
    }

    /// The name in files.
    pub fn as_str(self) -> &'static str {
        match self {
            ReturnRange::Rewards => "rewards",
            ReturnRange::Bounds => "bounds",
        }
    }
}

/// Evaluation stages: schedule, objective, and the checker settings of each stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StagesConfig {
    /// `none`, `eid` or `epr`.
    pub kind: StageKind,
    /// What E measures: `goal` (probability, the paper's G) or `return` (normalised, R).
    pub objective: Property,
    /// Pre-training episodes P before the first stage (10,000).
    pub pretrain: u64,
    /// Episodes L between stages (10,000).
    pub interval: u64,
    /// Number of stages N (Racetrack 10, MiniGrid 3); M = P + N·L.
    pub count: u64,
    /// Checking method of a stage (okamoto, the paper's; clopper-pearson, bernstein,
    /// betting (not the paper's), wilson, chow-robbins, exact).
    pub method: Method,
    /// Half-width ε of a stage's estimates (0.05; for returns in normalised units).
    pub eps: f64,
    /// The interval the return objective is normalised over: `rewards` (the terminal
    /// rewards, default) or `bounds` (the T-step discounted return's bounds).
    pub return_range: ReturnRange,
    /// Clamp each simulated run's return into the return range before averaging (`true`,
    /// default): E is the mean of per-run values in [0, 1], as the paper's DSMC estimates it,
    /// and a sound Okamoto stage takes its 738 runs per region at ε = κ = 0.05. `false`: the
    /// mean return is estimated over the T-step bounds and only the mean is clamped (6,166 runs
    /// per region on Racetrack with `rewards`). An `exact` stage always uses the expected
    /// return. See docs/decisions.md#return-normalisation.
    pub clamp_each_run: bool,
    /// Error probability κ of a stage (0.05).
    pub kappa: f64,
    /// Minimal priority ε_p of eq. 15 and 16 (0.2).
    pub eps_p: f64,
    /// Exponent α of eq. 16 (1).
    pub alpha: f64,
}

impl Default for StagesConfig {
    fn default() -> Self {
        StagesConfig {
            kind: StageKind::None,
            objective: Property::Goal,
            pretrain: 10_000,
            interval: 10_000,
            count: 10,
            method: Method::Okamoto,
            eps: 0.05,
            return_range: ReturnRange::Rewards,
            clamp_each_run: true,
            kappa: 0.05,
            eps_p: 0.2,
            alpha: 1.0,
        }
    }
}

/// Most evaluation stages a run may have (the paper: 10 on Racetrack, 3 on MiniGrid). Each
/// stage checks every start region and writes its own files.
pub const MAX_STAGES: u64 = 100_000;

/// Most episodes a schedule may give (P + N·L): config files store counts as signed 64-bit
/// integers.
pub const MAX_SCHEDULE_EPISODES: u64 = i64::MAX as u64;

impl StagesConfig {
    /// Checks the schedule's counts (N, and that P + N·L fits): what must hold before the
    /// schedule's episode count M is computed.
    pub fn validate_schedule(&self) -> Result<(), ConfigError> {
        if self.kind == StageKind::None {
            return Ok(());
        }
        if self.count > MAX_STAGES {
            return Err(ConfigError {
                field: "stages.count".into(),
                value: self.count.to_string(),
                fix: format!("give at most {MAX_STAGES} stages (the paper: 10 on Racetrack, 3 on MiniGrid)"),
            });
        }
        let total = self.count.checked_mul(self.interval).and_then(|n| n.checked_add(self.pretrain));
        if total.is_none_or(|m| m > MAX_SCHEDULE_EPISODES) {
            return Err(ConfigError {
                field: "stages.count".into(),
                value: self.count.to_string(),
                fix: format!(
                    "P + N·L = {} + {}·{} is larger than any episode count (at most {MAX_SCHEDULE_EPISODES}); lower stages.count, stages.interval or stages.pretrain",
                    self.pretrain, self.count, self.interval
                ),
            });
        }
        Ok(())
    }

    /// Total episodes M = P + N·L.
    pub fn total_episodes(&self) -> u64 {
        self.pretrain.saturating_add(self.count.saturating_mul(self.interval))
    }

    /// Episode counts after which the stages run: P, P + L, ..., P + (N−1)·L.
    pub fn stage_points(&self) -> Vec<u64> {
        if self.kind == StageKind::None {
            return Vec::new();
        }
        (0..self.count).map(|k| self.pretrain + k * self.interval).collect()
    }
}

/// A training run's configuration: the learners' settings and the stages' (the `[stages]`
/// table of `config.toml`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RunConfig {
    /// Everything the learners and the training loop read.
    #[serde(flatten)]
    pub train: TrainConfig,
    /// Evaluation stages.
    pub stages: StagesConfig,
}

/// The settings in which an environment's defaults differ from [`RunConfig::default`]
/// (Racetrack's), as dotted config keys with TOML values: for MiniGrid the paper's section 4.2
/// (zig-zag layout, hidden layers of 128, learning rate 1e-4, N = 3 stages), and the learning
/// regime MiniGrid keeps until its own calibration (batch 64, a learning step every
/// environment step). A caller fills in those the user did not set.
pub fn env_defaults(env: EnvKind) -> &'static [(&'static str, &'static str)] {
    match env {
        EnvKind::Minigrid => {
            &[
                ("map", "\"zigzag\""),
                ("hidden", "[128, 128]"),
                ("dqn.lr", "0.0001"),
                ("stages.count", "3"),
                // Today's learning regime until MiniGrid's own calibration has run
                // (docs/decisions.md#baseline-calibration).
                ("dqn.batch", "64"),
                ("dqn.train_every", "1"),
                ("dqn.learn_start", "64"),
            ]
        }
        EnvKind::Racetrack => &[],
    }
}

impl RunConfig {
    /// The variant it trains.
    pub fn variant(&self) -> crate::Variant {
        crate::Variant {
            algo: self.train.algo,
            stages: self.stages.kind,
            objective: (self.stages.kind != StageKind::None).then_some(self.stages.objective),
        }
    }

    /// The paper's name of this variant: DQN, EID^G_DQN, EPR^R_DDQN, ...
    pub fn variant_name(&self) -> String {
        self.variant().to_string()
    }

    /// A file-name-safe form of [`RunConfig::variant_name`]: dqn, eid-g-dqn, ...
    pub fn variant_slug(&self) -> String {
        self.variant().slug()
    }

    /// Applies the algorithm's implied settings (see [`TrainConfig::apply_algo`]).
    pub fn apply_algo(&mut self) {
        self.train.apply_algo();
    }

    /// Checks every field of both parts and how they combine; the first impossible value is
    /// reported with its dotted field name.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.train.validate()?;
        let err =
            |field: &str, value: String, fix: &str| Err(ConfigError { field: field.into(), value, fix: fix.into() });
        let st = &self.stages;
        if st.kind == StageKind::None {
            return Ok(());
        }
        if st.count == 0 {
            return err("stages.count", "0".into(), "stages need at least 1 stage (or stages.kind = none)");
        }
        if st.interval == 0 {
            return err("stages.interval", "0".into(), "stages need at least 1 episode between them");
        }
        st.validate_schedule()?;
        if self.train.episodes != st.total_episodes() {
            return err(
                "episodes",
                self.train.episodes.to_string(),
                &format!(
                    "with stages, M = P + N·L = {} + {}·{} = {}; set episodes to that (baselines train for the same M)",
                    st.pretrain,
                    st.count,
                    st.interval,
                    st.total_episodes()
                ),
            );
        }
        if !(st.kappa > 0.0 && st.kappa < 1.0) {
            return err("stages.kappa", st.kappa.to_string(), "the error probability must lie in (0, 1), e.g. 0.05");
        }
        if !(st.eps > 0.0 && st.eps < 1.0) {
            return err("stages.eps", st.eps.to_string(), "the half-width must lie in (0, 1), e.g. 0.05");
        }
        if !(st.eps_p > 0.0 && st.eps_p.is_finite()) {
            return err(
                "stages.eps_p",
                st.eps_p.to_string(),
                "the minimal priority must be > 0, so no region's weight is zero (paper: 0.2)",
            );
        }
        if !(st.alpha >= 0.0 && st.alpha.is_finite()) {
            return err("stages.alpha", st.alpha.to_string(), "α must be >= 0 (paper: 1)");
        }
        if st.kind == StageKind::Epr && self.train.algo == Algo::A2c {
            return err("stages.kind", "epr".into(), "EPR reweights a replay buffer and A2C has none; use eid");
        }
        if st.kind == StageKind::Epr && self.train.dqn.replay == ReplayKind::Prioritized {
            return err("stages.kind", "epr".into(), "EPR replaces the TD priorities of DQNPR; use algo dqn or ddqn");
        }
        if st.method == Method::Exact && !self.train.env.is_finite() {
            return err(
                "stages.method",
                "exact".into(),
                "exact analysis needs a finite environment; MiniGrid stages need a statistical method (okamoto, clopper-pearson, ...)",
            );
        }
        Ok(())
    }
}
