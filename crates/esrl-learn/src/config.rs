//! Training configuration: every hyperparameter of the learners and the training loop with the
//! paper's default (Appendix A), serialisable as TOML, validated with messages that name the
//! field. Evaluation stages have their own settings in `esrl-stages`, which composes both.

use esrl_env::{EnvKind, EnvSpec};
use esrl_nn::ActionRule;
use serde::{Deserialize, Serialize};

/// The learning algorithm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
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

    /// The algorithm of a lower-case name ([`Algo::as_str`]).
    pub fn from_name(name: &str) -> Option<Algo> {
        [Algo::Dqn, Algo::Dqnpr, Algo::Ddqn, Algo::A2c].into_iter().find(|a| a.as_str() == name)
    }

    /// How the policies it trains act: greedily on Q-values (the DQN family) or by sampling
    /// from the actor's softmax (A2C).
    pub fn action_rule(self) -> ActionRule {
        match self {
            Algo::A2c => ActionRule::Sample,
            _ => ActionRule::Greedy,
        }
    }
}

/// The action rule a policy file's metadata states (`action_rule`), checked against the
/// algorithm that wrote it (`algorithm`): a rule other than `greedy` and `sample`, or one that
/// disagrees with a known algorithm (a DQN file edited to `sample`), is an error naming both.
/// Without `action_rule`, the algorithm's rule, else greedy (a network made elsewhere).
pub fn stated_action_rule(meta: &std::collections::BTreeMap<String, String>) -> Result<ActionRule, String> {
    let algo = meta.get("algorithm").and_then(|a| Algo::from_name(a));
    let stated = match meta.get("action_rule").map(String::as_str) {
        None => return Ok(algo.map_or(ActionRule::Greedy, Algo::action_rule)),
        Some("greedy") => ActionRule::Greedy,
        Some("sample") => ActionRule::Sample,
        Some(other) => return Err(format!("metadata action_rule {other:?}: give greedy or sample")),
    };
    match algo {
        Some(a) if a.action_rule() != stated => Err(format!(
            "metadata action_rule {:?} disagrees with algorithm {:?}, whose policies act {}; the file was edited after training",
            stated.as_str(),
            a.as_str(),
            a.action_rule().as_str()
        )),
        _ => Ok(stated),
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

/// The TD loss the DQN family descends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Loss {
    /// Squared TD error, mean over the batch (the paper's eq. 5).
    Mse,
    /// Huber loss with threshold 1 (PyTorch's `smooth_l1_loss`, Stable-Baselines3's DQN
    /// default): quadratic for |δ| ≤ 1, linear beyond, so a large TD error's gradient is
    /// clipped to ±1.
    Huber,
}

/// How a dueling network computes V and A.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DuelingStreams {
    /// Two separate networks V_β and A_α (the paper's eq. 13).
    Separate,
    /// One hidden trunk shared by V and A (Wang et al.'s usual architecture).
    Shared,
}

/// Hyperparameters of the DQN family.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    /// Adam learning rate (Racetrack 0.0008, MiniGrid 0.0001).
    pub lr: f64,
    /// Mini-batch size of a learning step (512; the paper gives none: chosen by the baseline
    /// calibration, docs/decisions.md#baseline-calibration).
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
    /// One learning step every this many environment steps (4, chosen by the calibration;
    /// 1: after every step).
    pub train_every: usize,
    /// The TD loss: `mse` (the paper's eq. 5) or `huber`.
    pub loss: Loss,
    /// Replay sampling: `uniform`, or `prioritized` (set by `--algo dqnpr`).
    pub replay: ReplayKind,
    /// Prioritisation exponent α (0.6, Schaul et al.'s, chosen by the baseline calibration:
    /// docs/decisions.md#baseline-calibration).
    pub per_alpha: f64,
    /// Minimal priority ε_p (1e-6).
    pub per_eps: f64,
    /// Importance-sampling exponent β of DQNPR's batch weights at the start (0.4, Schaul et
    /// al.'s; 0 = no weights). See docs/decisions.md#dqnpr-priority.
    pub per_beta0: f64,
    /// Anneal β linearly from `per_beta0` to 1 over the run (Schaul et al.; the default);
    /// false: β stays `per_beta0`.
    pub per_beta_anneal: bool,
    /// Dueling head (set by `--algo ddqn`).
    pub dueling: bool,
    /// Dueling: subtract the mean advantage (true; false = the paper's printed Q = V + A).
    pub dueling_mean: bool,
    /// Dueling: `separate` streams V and A, each with all hidden layers (the paper's eq. 13,
    /// the default), or one `shared` trunk with a two-part head.
    pub dueling_streams: DuelingStreams,
}

impl Default for DqnConfig {
    fn default() -> Self {
        DqnConfig {
            lr: 0.0008,
            batch: 512,
            tau: 0.001,
            eps_start: 0.99,
            eps_end: 0.05,
            eps_decay: 0.999,
            buffer_capacity: 100_000_000,
            learn_start: 512,
            train_every: 4,
            loss: Loss::Mse,
            replay: ReplayKind::Uniform,
            per_alpha: 0.6,
            per_eps: 1e-6,
            per_beta0: 0.4,
            per_beta_anneal: true,
            dueling: false,
            dueling_mean: true,
            dueling_streams: DuelingStreams::Separate,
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

/// The widest hidden layer accepted.
pub const MAX_LAYER: usize = 8192;

/// The most weights between consecutive hidden layers accepted (64 MiB of f32 per copy).
pub const MAX_HIDDEN_WEIGHTS: usize = 1 << 24;

/// The largest step limit T accepted (an episode of more steps is a mistake, not a task).
pub const MAX_HORIZON: usize = 100_000;

/// Largest DQN batch (a batch of 385-number MiniGrid observations is then 100 MB).
pub const MAX_BATCH: usize = 1 << 16;

/// Everything a training run needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Environment kind: `racetrack` or `minigrid`.
    pub env: EnvKind,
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
}

impl Default for TrainConfig {
    fn default() -> Self {
        let spec = EnvSpec::default();
        TrainConfig {
            env: spec.kind,
            map: spec.map,
            noise: spec.noise,
            obstacles: spec.obstacles,
            algo: Algo::Dqn,
            episodes: 110_000,
            seed: 1,
            horizon: spec.kind.task_defaults().horizon,
            gamma: spec.kind.task_defaults().gamma,
            hidden: vec![64, 64],
            checkpoint_every: 10_000,
            checkpoint_minutes: 5.0,
            dqn: DqnConfig::default(),
            a2c: A2cConfig::default(),
        }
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
    /// The environment these settings name.
    pub fn env_spec(&self) -> EnvSpec {
        EnvSpec { kind: self.env, map: self.map.clone(), noise: self.noise, obstacles: self.obstacles }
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

    /// The configuration with the settings this algorithm never reads at their defaults
    /// (prioritised replay's α, ε, β and its annealing, without prioritised replay), so two
    /// runs compare equal when they train the same way.
    pub fn without_unused(&self) -> TrainConfig {
        let mut c = self.clone();
        if c.dqn.replay != ReplayKind::Prioritized {
            let d = DqnConfig::default();
            (c.dqn.per_alpha, c.dqn.per_eps, c.dqn.per_beta0, c.dqn.per_beta_anneal) =
                (d.per_alpha, d.per_eps, d.per_beta0, d.per_beta_anneal);
        }
        c
    }

    /// Checks every field; the first impossible value is reported.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let err =
            |field: &str, value: String, fix: &str| Err(ConfigError { field: field.into(), value, fix: fix.into() });
        let prob = |v: f64| (0.0..=1.0).contains(&v);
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
        // Two dueling streams store their layers side by side: four times the weights.
        let streams = if self.dqn.dueling && self.dqn.dueling_streams == DuelingStreams::Separate { 4 } else { 1 };
        let between: usize = self
            .hidden
            .windows(2)
            .map(|w| w[0].saturating_mul(w[1]).saturating_mul(streams))
            .fold(0, usize::saturating_add);
        if self.hidden.iter().any(|&h| h > MAX_LAYER) || between > MAX_HIDDEN_WEIGHTS {
            return err(
                "hidden",
                format!("{:?}", self.hidden),
                &format!("layers of at most {MAX_LAYER} units and at most {MAX_HIDDEN_WEIGHTS} weights between hidden layers (the paper: [64, 64] and [128, 128])"),
            );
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
        if d.batch > MAX_BATCH {
            return err(
                "dqn.batch",
                d.batch.to_string(),
                &format!("give at most {MAX_BATCH} transitions per learning step (the default is 512)"),
            );
        }
        if d.buffer_capacity < d.batch {
            return err(
                "dqn.buffer_capacity",
                d.buffer_capacity.to_string(),
                &format!(
                    "the buffer must hold at least one batch (dqn.batch = {}): raise it or lower dqn.batch",
                    d.batch
                ),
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
