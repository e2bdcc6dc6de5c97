//! Environments of esrl behind one trait.
//!
//! Design: environments are *stateless* values. `step(&state, action, rng)` samples a
//! successor; where the dynamics are finite, `transitions(&state, action)` lists the exact
//! distribution, so the same model serves learners (sampling), statistical checking
//! (sampling) and exact analysis (enumeration). Initial states are grouped into regions, the
//! unit that evaluation stages reweight and heat maps colour. No global RNG: every random
//! draw comes from an explicit [`rng::Rng`] stream.

pub mod any;
pub mod env;
pub use esrl_io::files;
pub mod grid;
pub mod minigrid;
pub mod racetrack;

pub use any::{AnyEnv, EnvError, EnvKind, EnvSpec};
pub use env::{
    fingerprint, Environment, FiniteEnvironment, Outcome, RewardStructure, StateCodec, Status, TaskDefaults, Transition,
};
/// The seeded random streams (the `esrl-rng` crate), re-exported.
pub use esrl_rng as rng;
pub use esrl_rng::{Fnv, Purpose, Rng};
pub use grid::{Cell, GridLayout};
pub use minigrid::{MgState, MiniGrid};
pub use racetrack::{Racetrack, RtState};
