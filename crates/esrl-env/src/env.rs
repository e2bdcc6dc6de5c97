//! The [`Environment`] trait every benchmark implements, and the types it speaks in.
//!
//! Environments are stateless: the caller owns the state and passes it to [`Environment::step`]
//! with a random stream. The step limit T is *not* part of the environment: truncation belongs
//! to the task (training loop or checker), which counts steps itself.

use crate::grid::GridLayout;
use crate::rng::Rng;
use std::fmt::Debug;
use std::hash::Hash;

/// How a step ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Status {
    /// The episode goes on.
    Running,
    /// A goal was reached: terminal, won.
    Goal,
    /// A crash (wall, obstacle): terminal, lost.
    Crash,
}

impl Status {
    /// `true` for [`Status::Goal`] and [`Status::Crash`].
    pub fn is_terminal(self) -> bool {
        self != Status::Running
    }

    /// Lower-case name as used in files: `running`, `goal`, `crash`.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Running => "running",
            Status::Goal => "goal",
            Status::Crash => "crash",
        }
    }

    /// Compact code for storage (0 running, 1 goal, 2 crash).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// Inverse of [`Status::code`].
    pub fn from_code(c: u8) -> Option<Status> {
        match c {
            0 => Some(Status::Running),
            1 => Some(Status::Goal),
            2 => Some(Status::Crash),
            _ => None,
        }
    }
}

/// The result of one sampled step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition<S> {
    /// The successor. For a terminal status, the state where the episode ended (for
    /// Racetrack: the goal or wall cell that was hit, with the new velocity).
    pub state: S,
    /// The step reward.
    pub reward: f32,
    /// Running, goal or crash.
    pub status: Status,
}

/// One outcome of the explicit transition distribution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome<S> {
    /// Its probability (the outcomes of one state-action pair sum to 1).
    pub prob: f64,
    /// The successor, as in [`Transition::state`].
    pub state: S,
    /// The step reward.
    pub reward: f32,
    /// Running, goal or crash.
    pub status: Status,
}

/// The per-step reward structure, from which sound return bounds are computed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RewardStructure {
    /// Smallest reward of a non-terminal step.
    pub step_min: f64,
    /// Largest reward of a non-terminal step.
    pub step_max: f64,
    /// Smallest reward of a terminal step.
    pub terminal_min: f64,
    /// Largest reward of a terminal step.
    pub terminal_max: f64,
}

impl RewardStructure {
    /// Bounds `[min, max]` of the discounted return of an episode of at most `horizon` steps:
    /// every step reward lies in its range, and a terminal reward can only end the episode.
    pub fn return_bounds(&self, gamma: f64, horizon: usize) -> (f64, f64) {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        // prefix_lo/hi: discounted sum of k non-terminal steps, all at the extreme reward.
        let (mut prefix_lo, mut prefix_hi, mut disc) = (0.0f64, 0.0f64, 1.0f64);
        for _k in 0..horizon {
            // Episode ending in a terminal step now (after _k non-terminal ones).
            lo = lo.min(prefix_lo + disc * self.terminal_min.min(self.step_min));
            hi = hi.max(prefix_hi + disc * self.terminal_max.max(self.step_max));
            // Or another non-terminal step.
            prefix_lo += disc * self.step_min;
            prefix_hi += disc * self.step_max;
            disc *= gamma;
        }
        (lo.min(prefix_lo), hi.max(prefix_hi))
    }
}

/// Fixed-size binary encoding of a state (replay buffers, checkpoints).
pub trait StateCodec: Sized {
    /// Encoded size in bytes.
    const BYTES: usize;
    /// Appends the encoding to `out`.
    fn encode(&self, out: &mut Vec<u8>);
    /// Decodes from exactly [`StateCodec::BYTES`] bytes.
    fn decode(bytes: &[u8]) -> Self;
}

/// Defaults of the task that goes with an environment (the paper's settings).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskDefaults {
    /// Step limit T (truncation).
    pub horizon: usize,
    /// Discount factor γ.
    pub gamma: f64,
    /// The half-width a statistical check of the return aims at unless told otherwise, on
    /// the scale of this environment's returns.
    pub eps_return: f64,
}

/// A benchmark: stateless dynamics, observations, and initial states grouped into regions.
///
/// Regions are numbered `0..n_regions()`; each has a grid cell (for heat maps) and its own
/// initial distribution ([`Environment::sample_initial`]). The initial distribution of the
/// MDP is uniform over regions.
pub trait Environment: Send + Sync {
    /// A state: small, copyable, hashable (the exact checker keys its chain by it).
    type State: Copy + Eq + Hash + Debug + Send + Sync + StateCodec + 'static;

    /// A short name for outputs, e.g. `racetrack:maze`.
    fn name(&self) -> String;
    /// Number of actions (indices `0..n_actions()`).
    fn n_actions(&self) -> usize;
    /// Length of the observation vector.
    fn obs_len(&self) -> usize;
    /// Writes the observation of `state` into `obs` (length [`Environment::obs_len`]).
    fn observe(&self, state: &Self::State, obs: &mut [f32]);
    /// The observation every state's observation differs from in a few entries, when there is
    /// one (MiniGrid: the static grid without agent or obstacles, step 0); then
    /// [`Environment::observe_changes`] gives observations as those entries, so a network can
    /// skip the rest.
    fn obs_base(&self) -> Option<&[f32]> {
        None
    }
    /// Appends to `idx`/`val` the entries where the observation of `state` differs from
    /// [`Environment::obs_base`], as (index, observation − base) with each index once, so
    /// that base + the entries = [`Environment::observe`]. Called only when `obs_base` is
    /// `Some`.
    fn observe_changes(&self, _state: &Self::State, _idx: &mut Vec<u32>, _val: &mut Vec<f32>) {}
    /// Samples one step from `state` under `action`.
    fn step(&self, state: &Self::State, action: usize, rng: &mut Rng) -> Transition<Self::State>;
    /// The grid the environment lives on (for pictures and heat maps).
    fn layout(&self) -> &GridLayout;
    /// The grid cell `(row, col)` of each region, in region order.
    fn region_cells(&self) -> &[(u16, u16)];
    /// Which regions are "selected" (the paper's critical regions), in region order.
    fn selected(&self) -> &[bool];
    /// Samples a start state from the region's own initial distribution.
    fn sample_initial(&self, region: usize, rng: &mut Rng) -> Self::State;
    /// The reward structure (for return bounds and normalisation).
    fn rewards(&self) -> RewardStructure;
    /// The paper's T and γ for this benchmark.
    fn task_defaults(&self) -> TaskDefaults;

    /// Names of the observation entries, comma-separated (recorded in policy files).
    fn obs_layout(&self) -> String;
    /// Row-major index of the grid cell a state occupies (training-intensity maps).
    fn cell_index(&self, state: &Self::State) -> usize;

    /// Whether `state` is a non-terminal state of this environment (on the grid, on a cell
    /// where an episode can be, with values the dynamics can produce). Used to refuse
    /// states read from files (checkpoints) before they index anything.
    fn is_state(&self, state: &Self::State) -> bool;
    /// Number of regions.
    fn n_regions(&self) -> usize {
        self.region_cells().len()
    }
}

/// A 64-bit fingerprint of what an environment is: its name, grid, regions, selection,
/// observation and action sizes, and reward structure. A run records it, so a map file edited
/// between `--stop-after` and `--resume` is noticed instead of indexing a changed grid.
pub fn fingerprint<E: Environment>(env: &E) -> u64 {
    let mut h = esrl_rng::Fnv::default();
    h.write(env.name().as_bytes());
    let layout = env.layout();
    h.write(&(layout.height as u64).to_le_bytes());
    h.write(&(layout.width as u64).to_le_bytes());
    h.write(&layout.cells.iter().map(|c| *c as u8).collect::<Vec<u8>>());
    for (&(r, c), &s) in env.region_cells().iter().zip(env.selected()) {
        h.write(&r.to_le_bytes());
        h.write(&c.to_le_bytes());
        h.write(&[s as u8]);
    }
    h.write(&(env.obs_len() as u64).to_le_bytes());
    h.write(&(env.n_actions() as u64).to_le_bytes());
    let r = env.rewards();
    for v in [r.step_min, r.step_max, r.terminal_min, r.terminal_max] {
        h.write(&v.to_le_bytes());
    }
    h.0
}

/// An environment with finitely many successors per step, given explicitly.
pub trait FiniteEnvironment: Environment {
    /// Appends the outcome distribution of `(state, action)` to `out` (cleared first);
    /// identical outcomes are merged.
    fn transitions(&self, state: &Self::State, action: usize, out: &mut Vec<Outcome<Self::State>>);
    /// The initial distribution of one region, as (probability, state) pairs.
    fn initial_states(&self, region: usize) -> Vec<(f64, Self::State)>;
    /// Names of the state variables (for exported models).
    fn state_var_names(&self) -> Vec<&'static str>;
    /// Values of the state variables of `state`, in the order of [`FiniteEnvironment::state_var_names`].
    fn state_values(&self, state: &Self::State) -> Vec<i64>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn racetrack_return_bounds_match_closed_form() {
        let r = RewardStructure { step_min: -5.0, step_max: 0.0, terminal_min: -50.0, terminal_max: 100.0 };
        let g: f64 = 0.99;
        let (lo, hi) = r.return_bounds(g, 100);
        let expected_lo = -5.0 * (1.0 - g.powi(99)) / (1.0 - g) - 50.0 * g.powi(99);
        assert!((lo - expected_lo).abs() < 1e-9, "{lo} vs {expected_lo}");
        assert!((lo - (-333.6)).abs() < 0.05);
        assert_eq!(hi, 100.0);
    }

    #[test]
    fn minigrid_return_bounds() {
        let r = RewardStructure { step_min: 0.0, step_max: 0.0, terminal_min: -1.0, terminal_max: 1.0 };
        assert_eq!(r.return_bounds(0.99, 100), (-1.0, 1.0));
    }
}
