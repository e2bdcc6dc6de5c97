//! `esrl env transitions` and `esrl env observe`: the model as a JSON-lines service
//! (`esrl_run::model_service`).

use crate::args::EnvArgs;
use anyhow::Result;
use clap::{Args, Subcommand};

/// `esrl env ...`
#[derive(Subcommand, Debug)]
pub enum EnvCommand {
    /// Exact transition distribution. Reads lines {"state":[x,y,vx,vy],"action":a}
    /// (x = row, y = column, a in 0..9 with a = (ay+1)*3 + (ax+1)); writes
    /// {"outcomes":[{"p":0.9,"state":[x,y,vx,vy],"reward":0,"status":"running"},...]}.
    /// For goal/crash outcomes the state is the cell where the car stopped, with its velocity.
    Transitions(TransitionsArgs),
    /// Observation vector. Reads {"state":[x,y,vx,vy]}; writes {"obs":[15 numbers]}:
    /// x, y, vx, vy, eight wall distances, goal offset (dx, dy) and its Manhattan distance.
    /// MiniGrid (--env minigrid): the 385 numbers of the fully observable encoding.
    Observe(ObserveArgs),
}

/// Arguments of `esrl env transitions`.
#[derive(Args, Debug)]
pub struct TransitionsArgs {
    /// The environment. MiniGrid states are {"agent":[x,y],"dir":d,"obstacles":[[x,y],...],"steps":n}
    /// (x = column), actions 0 left, 1 right, 2 forward; its transitions are *sampled* (the
    /// obstacles move at random): --samples successors per query.
    #[command(flatten)]
    env: EnvArgs,
    /// MiniGrid: sampled successors per query.
    #[arg(long, default_value_t = 1)]
    samples: u32,
    /// MiniGrid: seed of the sampling streams (one stream per query line and sample).
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// Arguments of `esrl env observe`.
#[derive(Args, Debug)]
pub struct ObserveArgs {
    /// The environment (MiniGrid states as for `transitions`).
    #[command(flatten)]
    env: EnvArgs,
}

/// `esrl env ...`.
pub fn run(c: EnvCommand) -> Result<()> {
    match c {
        EnvCommand::Transitions(a) => esrl_run::model_service::transitions(a.env.load()?, a.samples, a.seed),
        EnvCommand::Observe(a) => esrl_run::model_service::observe(a.env.load()?),
    }
}
