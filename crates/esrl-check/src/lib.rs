//! Deep statistical model checking (DSMC) of neural-network policies.
//!
//! A check is a [`task::CheckTask`] (properties, regions, method, ε, κ, seed) handed to a
//! checker that returns a typed result per region. Following PRISM's split, the per-run
//! *sampler* ([`sim`]: lockstep simulation with the network evaluating whole batches) is
//! separate from the *method* ([`method`]: how many runs, and what they guarantee). For
//! finite environments [`exact`] builds the policy-induced chain and solves it by backward
//! induction, and [`export`] writes it for Storm and PRISM. [`optimal`] solves the full MDP
//! for the best any policy can do, the yardstick beside every result. The checker knows nothing about
//! learners: it checks any [`Controller`], such as an [`esrl_nn::Policy`].

pub mod betting;
pub mod controller;
pub mod exact;
pub mod export;
pub mod method;
pub mod optimal;
pub mod sim;
pub mod stats;
pub mod task;

pub use controller::Controller;
pub use method::{Estimate, Method, Property};
pub use task::{
    check_exact, check_exact_within, check_statistical, check_statistical_until, summarize, ChainSize, CheckTask,
    RegionResult, Summary, TaskError, DEFAULT_MAX_STATES, DEFAULT_MAX_STEPS,
};

/// Reads a number that JSON may hold as `null`: serde_json writes NaN (e.g. the mean over
/// no selected regions) as `null`, so every file esrl writes reads back.
pub fn f64_or_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    use serde::Deserialize;
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}
