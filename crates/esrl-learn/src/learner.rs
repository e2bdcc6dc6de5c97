//! The one interface every learning algorithm implements. The trainer drives a
//! `Box<dyn Learner<E>>` and never asks which algorithm it is; an algorithm owns its state
//! and its schedules (ε decay, β annealing) and reads top to bottom in its own file.
//!
//! Adding a learner: a module with a type implementing [`Learner`], one [`crate::Algo`] arm,
//! and one arm in [`build`].

use crate::a2c::A2c;
use crate::codec::{CheckpointError, Reader, Writer};
use crate::config::{Algo, TrainConfig};
use crate::dqn::Dqn;
use crate::episode::EpisodeStats;
use esrl_env::{Environment, Rng};
use esrl_nn::Policy;

/// What one episode is given: its start, its limits and how far the run is.
#[derive(Clone, Copy, Debug)]
pub struct EpisodeInput<S> {
    /// The start state.
    pub start: S,
    /// Its region.
    pub region: u32,
    /// Step limit T.
    pub horizon: usize,
    /// Episodes completed before this one.
    pub episode: u64,
    /// Episodes of the whole run (for schedules over the run).
    pub episodes: u64,
}

/// The random streams an episode draws from (each used for its purpose only).
pub struct Streams<'a> {
    /// Environment noise.
    pub env: &'a mut Rng,
    /// Exploration: ε-greedy coin flips and random actions, or sampled actions.
    pub explore: &'a mut Rng,
    /// Replay sampling (unused by learners without replay).
    pub replay: &'a mut Rng,
}

/// A learning algorithm as the trainer sees it.
pub trait Learner<E: Environment>: Send {
    /// Runs one episode from `input.start`, learning as the algorithm does.
    fn run_episode(&mut self, env: &E, input: EpisodeInput<E::State>, rngs: Streams) -> EpisodeStats;
    /// The policy as it would be checked now.
    fn policy(&self) -> Policy;
    /// The exploration rate the next episode uses (NaN where the algorithm has none).
    fn exploration(&self) -> f64;
    /// EPR (eq. 16): replay priorities per region, for learners with a replay buffer.
    fn set_region_priorities(&mut self, _w: Vec<f64>) -> Result<(), String> {
        Err("EPR needs a replay buffer; A2C has none (use EID)".into())
    }
    /// Transitions held per region in the replay buffer (None without one).
    fn replay_region_counts(&self) -> Option<Vec<u64>> {
        None
    }
    /// Per start region: replay draws so far and the draws EPR's priorities made expected
    /// (None without a replay buffer).
    fn replay_draws(&self) -> Option<(Vec<u64>, Vec<f64>)> {
        None
    }
    /// Per grid cell: how many states on it were used for learning.
    fn used_per_cell(&self) -> &[u64];
    /// The byte that names this learner in checkpoints.
    fn checkpoint_tag(&self) -> u8;
    /// Appends the learner's full state to a checkpoint.
    fn write(&self, w: &mut Writer);
    /// Restores the state written by [`Learner::write`].
    fn read(&mut self, r: &mut Reader) -> Result<(), CheckpointError>;
    /// Checks a restored state against the environment (every index and state in range).
    fn validate(&self, env: &E) -> Result<(), CheckpointError>;
}

/// The learner of `cfg.algo` for `env`, its networks initialised from `init`.
pub fn build<E: Environment>(env: &E, cfg: &TrainConfig, init: &mut Rng) -> Box<dyn Learner<E>> {
    match cfg.algo {
        Algo::A2c => Box::new(A2c::new(env, &cfg.a2c, &cfg.hidden, cfg.gamma, init)),
        Algo::Dqn | Algo::Dqnpr | Algo::Ddqn => Box::new(Dqn::new(env, &cfg.dqn, &cfg.hidden, cfg.gamma, init)),
    }
}
