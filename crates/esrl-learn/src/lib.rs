//! Learners of esrl: the DQN family (DQN, DQNPR, dueling DQN) and A2C, with their replay
//! buffers, the shared training loop, and checkpoints.
//!
//! Each algorithm reads top to bottom in its own file (`dqn.rs`, `a2c.rs`) with the paper's
//! equation numbers; what they share (buffers, the sum tree, episode bookkeeping, the loop
//! and its random streams) lives beside them. Library code never prints: the binary draws
//! progress from [`trainer::Trainer::run_episode`]'s records.

pub mod a2c;
pub mod codec;
pub mod config;
pub mod dqn;
pub mod episode;
pub mod learner;
pub mod replay;
pub mod sumtree;
pub mod trainer;

pub use config::{
    stated_action_rule, A2cConfig, Algo, ConfigError, DqnConfig, DuelingStreams, Loss, ReplayKind, TrainConfig,
    MAX_HORIZON,
};
pub use episode::{EpisodeEnd, EpisodeStats};
pub use learner::Learner;
pub use trainer::{checkpoint_environment_of, BestPolicy, EpisodeRecord, Trainer, BEST_WINDOW};
