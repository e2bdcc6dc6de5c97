//! Small, fast multilayer perceptrons for reinforcement learning.
//!
//! The networks of esrl are tiny (15-64-64-9 for Racetrack, 385-128-128-3 for MiniGrid) and
//! trained one batch of 64 per environment step for millions of steps, so per-operation
//! framework overhead would dominate. This crate is a few hundred lines around its
//! own register-tiled matrix product (`kernels.rs`): dense layers with ReLU, a linear or dueling head, exact batched
//! backward, Adam, soft target updates, and safetensors files that PyTorch reads and writes.
//! Everything is single-threaded and allocation-free after warm-up (buffers live in a
//! [`Workspace`]); parallelism belongs to the callers (regions, runs, seeds).

pub mod adam;
mod gemm;
pub mod io;
mod kernels;
pub mod mlp;
pub mod policy;

/// The arithmetic generation of the networks: raised whenever a change makes training or
/// inference round differently (2: esrl's own fused multiply-add matrix product), so that
/// results computed by another generation are not taken as this one's (the check cache).
pub const NUMERICS: u32 = 2;

pub use adam::Adam;
pub use io::{from_safetensors, to_safetensors, NnFileError};
pub use kernels::{check_isa_request, fma_peak, isa, sqrt_div, ISA_VARIABLE};
pub use mlp::{argmax, Head, Mlp, MlpSpec, Scratch, SparseBatch, Workspace};
pub use policy::{softmax, ActionRule, Policy};
