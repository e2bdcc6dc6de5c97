//! Training configuration: every hyperparameter with the paper's default (Appendix A and
//! `paper-notes.md`), serialisable as TOML, validated with messages that name the field.

use serde::{Deserialize, Serialize};

/// The learning algorithm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// Deep Q-learning with soft target updates (Algorithm 1).
    Dqn,
    /// DQN with prioritised replay.
    Dqnpr,
    /// Dueling DQN (the paper's "DDQN"; not double DQN).
    Ddqn,
    /// Advantage actor-critic (Algorithm 2).
    A2c,
}

impl Algo {
    /// Name as in the paper: DQN, DQNPR, DDQN, A2C.
    pub fn paper_name(self) -> &'static str {
        match self {
            Algo::Dqn => "DQN",
            Algo::Dqnpr => "DQNPR",
            Algo::Ddqn => "DDQN",
            Algo::A2c => "A2C",
        }
    }

    /// Lower-case name used on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Algo::Dqn => "dqn",
            Algo::Dqnpr => "dqnpr",
            Algo::Ddqn => "ddqn",
            Algo::A2c => "a2c",
        }
    }
}

/// Replay sampling of the DQN family.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReplayKind {
    /// Uniform (DQN, DDQN, EID).
    Uniform,
    /// Proportional to TD error (DQNPR).
    Prioritized,
}

/// Hyperparameters of the DQN family.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    /// Adam learning rate (Racetrack 0.0008, MiniGrid 0.0001).
    pub lr: f64,
    /// Mini-batch size of a learning step (64; the paper gives none).
    pub batch: usize,
    /// Soft update θ' ← τ·θ + (1−τ)·θ' after every learning step (0.001).
    pub tau: f64,
    /// ε at the start (0.99).
    pub eps_start: f64,
    /// ε floor (0.05).
    pub eps_end: f64,
    /// ε multiplied by this after every episode (0.999).
    pub eps_decay: f64,
    /// Replay capacity in transitions (10^8; allocated as it fills).
    pub buffer_capacity: usize,
    /// Learning starts once the buffer holds this many transitions (default: one batch).
    pub learn_start: usize,
    /// Learning steps per environment step (1).
    pub train_every: usize,
    /// Replay sampling: `uniform`, or `prioritized` (set by `--algo dqnpr`).
    pub replay: ReplayKind,
    /// Prioritisation exponent α (1).
    pub per_alpha: f64,
    /// Minimal priority ε_p (1e-6).
    pub per_eps: f64,
    /// Importance-sampling exponent at the start, annealed linearly to 1 (0 = off, the paper).
    pub per_beta0: f64,
    /// Dueling head (set by `--algo ddqn`).
    pub dueling: bool,
    /// Dueling: subtract the mean advantage (true; false = the paper's printed Q = V + A).
    pub dueling_mean: bool,
}

impl Default for DqnConfig {
    fn default() -> Self {
        DqnConfig {
            lr: 0.0008,
            batch: 64,
            tau: 0.001,
            eps_start: 0.99,
            eps_end: 0.05,
            eps_decay: 0.999,
            buffer_capacity: 100_000_000,
            learn_start: 64,
            train_every: 1,
            replay: ReplayKind::Uniform,
            per_alpha: 1.0,
            per_eps: 1e-6,
            per_beta0: 0.0,
            dueling: false,
            dueling_mean: true,
        }
    }
}

/// Hyperparameters of A2C.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct A2cConfig {
    /// Actor learning rate (0.0005).
    pub actor_lr: f64,
    /// Critic learning rate (0.001).
    pub critic_lr: f64,
    /// GAE λ (0.9).
    pub gae_lambda: f64,
    /// Entropy regularisation weight (0.001).
    pub entropy: f64,
}

impl Default for A2cConfig {
    fn default() -> Self {
        A2cConfig { actor_lr: 0.0005, critic_lr: 0.001, gae_lambda: 0.9, entropy: 0.001 }
    }
}

/// Which evaluation stages shape training.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StageKind {
    /// No stages (the baselines).
    None,
    /// Evaluation-based initial distribution (eq. 15).
    Eid,
    /// Evaluation-based prioritised replay (eq. 16).
    Epr,
}

/// What a stage measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Objective {
    /// Goal probability (the paper's G).
    Goal,
    /// Expected discounted return, normalised to [0, 1] by the return bounds (R).
    Return,
}

/// Evaluation stages: schedule, objective, and the checker settings of each stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StagesConfig {
    /// `none`, `eid` or `epr`.
    pub kind: StageKind,
    /// `goal` or `return`.
    pub objective: Objective,
    /// Pre-training episodes P before the first stage (10,000).
    pub pretrain: u64,
    /// Episodes L between stages (10,000).
    pub interval: u64,
    /// Number of stages N (Racetrack 10, MiniGrid 3); M = P + N·L.
    pub count: u64,
    /// Checking method of a stage (okamoto, clopper-pearson, bernstein, exact, ...).
    pub method: String,
    /// Half-width ε of a stage's estimates (0.05; for returns in normalised units).
    pub eps: f64,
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
            objective: Objective::Goal,
            pretrain: 10_000,
            interval: 10_000,
            count: 10,
            method: "okamoto".into(),
            eps: 0.05,
            kappa: 0.05,
            eps_p: 0.2,
            alpha: 1.0,
        }
    }
}

impl StagesConfig {
    /// Total episodes M = P + N·L.
    pub fn total_episodes(&self) -> u64 {
        self.pretrain + self.count * self.interval
    }

    /// Episode counts after which the stages run: P, P + L, ..., P + (N−1)·L.
    pub fn stage_points(&self) -> Vec<u64> {
        if self.kind == StageKind::None {
            return Vec::new();
        }
        (0..self.count).map(|k| self.pretrain + k * self.interval).collect()
    }
}

/// The largest step limit T accepted (an episode of more steps is a mistake, not a task).
pub const MAX_HORIZON: usize = 100_000;

/// Everything a training run needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Environment kind: `racetrack` or `minigrid`.
    pub env: String,
    /// Racetrack map (shipped name or .track path) or MiniGrid layout (`zigzag` or a file).
    pub map: String,
    /// Racetrack noise; `None`: the map's default.
    pub noise: Option<f64>,
    /// MiniGrid: number of moving obstacles (6).
    pub obstacles: usize,
    /// Algorithm.
    pub algo: Algo,
    /// Training episodes M (110,000).
    pub episodes: u64,
    /// Master seed; every random stream derives from it.
    pub seed: u64,
    /// Step limit T per episode (100).
    pub horizon: usize,
    /// Discount γ (0.99).
    pub gamma: f64,
    /// Hidden layer sizes (Racetrack [64, 64]).
    pub hidden: Vec<usize>,
    /// Checkpoint every this many episodes (10,000; 0 = only at the end).
    pub checkpoint_every: u64,
    /// Also checkpoint (checkpoint.bin and metrics.csv only) when this many minutes of wall
    /// time have passed since the last checkpoint (5; 0 = off), so a killed run loses little.
    pub checkpoint_minutes: f64,
    /// DQN-family hyperparameters.
    pub dqn: DqnConfig,
    /// A2C hyperparameters.
    pub a2c: A2cConfig,
    /// Evaluation stages.
    pub stages: StagesConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            env: "racetrack".into(),
            map: "maze".into(),
            noise: None,
            obstacles: 6,
            algo: Algo::Dqn,
            episodes: 110_000,
            seed: 1,
            horizon: 100,
            gamma: 0.99,
            hidden: vec![64, 64],
            checkpoint_every: 10_000,
            checkpoint_minutes: 5.0,
            dqn: DqnConfig::default(),
            a2c: A2cConfig::default(),
            stages: StagesConfig::default(),
        }
    }
}

/// The settings in which an environment's defaults differ from [`TrainConfig::default`]
/// (Racetrack's), as dotted config keys with TOML values: for MiniGrid the paper's section 4.2
/// (zig-zag layout, hidden layers of 128, learning rate 1e-4, N = 3 stages). A caller fills
/// in those the user did not set.
pub fn env_defaults(env: &str) -> &'static [(&'static str, &'static str)] {
    match env {
        "minigrid" => &[("map", "\"zigzag\""), ("hidden", "[128, 128]"), ("dqn.lr", "0.0001"), ("stages.count", "3")],
        _ => &[],
    }
}

/// A configuration value that cannot work.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("config field `{field}` = {value}: {fix}")]
pub struct ConfigError {
    /// Dotted field name.
    pub field: String,
    /// The offending value.
    pub value: String,
    /// What would work.
    pub fix: String,
}

impl TrainConfig {
    /// The paper's name of this variant: DQN, EID^G_DQN, EPR^R_DDQN, ...
    pub fn variant_name(&self) -> String {
        let base = self.algo.paper_name();
        let obj = match self.stages.objective {
            Objective::Goal => "G",
            Objective::Return => "R",
        };
        match self.stages.kind {
            StageKind::None => base.to_string(),
            StageKind::Eid => format!("EID^{obj}_{base}"),
            StageKind::Epr => format!("EPR^{obj}_{base}"),
        }
    }

    /// A file-name-safe form of [`TrainConfig::variant_name`]: dqn, eid-g-dqn, ...
    pub fn variant_slug(&self) -> String {
        self.variant_name().to_lowercase().replace(['^', '_'], "-")
    }

    /// Applies the algorithm's implied settings (prioritised replay for DQNPR, dueling head
    /// for DDQN).
    pub fn apply_algo(&mut self) {
        match self.algo {
            Algo::Dqnpr => self.dqn.replay = ReplayKind::Prioritized,
            Algo::Ddqn => self.dqn.dueling = true,
            Algo::Dqn | Algo::A2c => {}
        }
    }

    /// Checks every field; the first impossible value is reported.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let err =
            |field: &str, value: String, fix: &str| Err(ConfigError { field: field.into(), value, fix: fix.into() });
        let prob = |v: f64| (0.0..=1.0).contains(&v);
        if self.env != "racetrack" && self.env != "minigrid" {
            return err("env", self.env.clone(), "use racetrack or minigrid");
        }
        if self.episodes == 0 {
            return err("episodes", "0".into(), "train for at least 1 episode");
        }
        if self.horizon == 0 || self.horizon > MAX_HORIZON {
            return err(
                "horizon",
                self.horizon.to_string(),
                &format!("the step limit T must lie in 1..={MAX_HORIZON}"),
            );
        }
        if self.seed > i64::MAX as u64 {
            return err(
                "seed",
                self.seed.to_string(),
                "seeds are written to config.toml, whose integers are signed 64-bit: use at most 9223372036854775807",
            );
        }
        if !(self.checkpoint_minutes.is_finite() && self.checkpoint_minutes >= 0.0) {
            return err(
                "checkpoint_minutes",
                self.checkpoint_minutes.to_string(),
                "give minutes >= 0 between time-based checkpoints (0 = off)",
            );
        }
        if !prob(self.gamma) {
            return err("gamma", self.gamma.to_string(), "the discount must lie in [0, 1]");
        }
        if let Some(n) = self.noise {
            if !prob(n) {
                return err("noise", n.to_string(), "noise is a probability in [0, 1]");
            }
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return err("hidden", format!("{:?}", self.hidden), "give one or more positive layer sizes, e.g. [64, 64]");
        }
        let d = &self.dqn;
        if !(d.lr > 0.0 && d.lr.is_finite()) {
            return err("dqn.lr", d.lr.to_string(), "the learning rate must be positive");
        }
        if d.batch == 0 {
            return err("dqn.batch", "0".into(), "the batch needs at least 1 transition");
        }
        if !(d.tau > 0.0 && d.tau <= 1.0) {
            return err("dqn.tau", d.tau.to_string(), "the soft-update coefficient must lie in (0, 1]");
        }
        for (f, v) in [("dqn.eps_start", d.eps_start), ("dqn.eps_end", d.eps_end)] {
            if !prob(v) {
                return err(f, v.to_string(), "ε is a probability in [0, 1]");
            }
        }
        if !(d.eps_decay > 0.0 && d.eps_decay <= 1.0) {
            return err("dqn.eps_decay", d.eps_decay.to_string(), "the decay factor must lie in (0, 1]");
        }
        if d.buffer_capacity < d.batch {
            return err(
                "dqn.buffer_capacity",
                d.buffer_capacity.to_string(),
                "the buffer must hold at least one batch",
            );
        }
        if d.train_every == 0 {
            return err("dqn.train_every", "0".into(), "use 1 for a learning step every environment step");
        }
        if !(d.per_alpha >= 0.0 && d.per_alpha.is_finite()) {
            return err(
                "dqn.per_alpha",
                d.per_alpha.to_string(),
                "α must be >= 0 (0 = uniform, 1 = full prioritisation)",
            );
        }
        if !(d.per_eps > 0.0 && d.per_eps.is_finite()) {
            return err("dqn.per_eps", d.per_eps.to_string(), "the minimal priority must be positive");
        }
        if !prob(d.per_beta0) {
            return err("dqn.per_beta0", d.per_beta0.to_string(), "β lies in [0, 1] (0 = no importance weights)");
        }
        let st = &self.stages;
        if st.kind != StageKind::None {
            if st.count == 0 || st.interval == 0 {
                return err("stages.count", st.count.to_string(), "stages need count >= 1 and interval >= 1");
            }
            if self.episodes != st.total_episodes() {
                return err(
                    "episodes",
                    self.episodes.to_string(),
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
                return err(
                    "stages.kappa",
                    st.kappa.to_string(),
                    "the error probability must lie in (0, 1), e.g. 0.05",
                );
            }
            if !(st.eps > 0.0 && st.eps < 1.0) {
                return err("stages.eps", st.eps.to_string(), "the half-width must lie in (0, 1), e.g. 0.05");
            }
            if !(st.eps_p >= 0.0 && st.eps_p.is_finite()) {
                return err("stages.eps_p", st.eps_p.to_string(), "the minimal priority must be >= 0 (paper: 0.2)");
            }
            if !(st.alpha >= 0.0 && st.alpha.is_finite()) {
                return err("stages.alpha", st.alpha.to_string(), "α must be >= 0 (paper: 1)");
            }
            if st.kind == StageKind::Epr && self.algo == Algo::A2c {
                return err("stages.kind", "epr".into(), "EPR reweights a replay buffer and A2C has none; use eid");
            }
            if st.kind == StageKind::Epr && self.dqn.replay == ReplayKind::Prioritized {
                return err(
                    "stages.kind",
                    "epr".into(),
                    "EPR replaces the TD priorities of DQNPR; use algo dqn or ddqn",
                );
            }
        }
        let a = &self.a2c;
        for (f, v) in [("a2c.actor_lr", a.actor_lr), ("a2c.critic_lr", a.critic_lr)] {
            if !(v > 0.0 && v.is_finite()) {
                return err(f, v.to_string(), "the learning rate must be positive");
            }
        }
        if !prob(a.gae_lambda) {
            return err("a2c.gae_lambda", a.gae_lambda.to_string(), "λ lies in [0, 1]");
        }
        if !(a.entropy >= 0.0 && a.entropy.is_finite()) {
            return err("a2c.entropy", a.entropy.to_string(), "the entropy weight must be >= 0");
        }
        Ok(())
    }
}
