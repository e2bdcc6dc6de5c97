//! `esrl bench`: throughput of the hot paths, measured on this machine, one core.

use crate::args::EnvArgs;
use anyhow::Result;
use clap::{Args, Subcommand};
use esrl_learn::Algo;
use esrl_run::bench;

/// `esrl bench ...`
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Environment step and observation rates, and `esrl env transitions` through a pipe.
    Env(EnvBenchArgs),
    /// Network: DQN learning step, the matrix product's best rate on this CPU and the step's
    /// floor at that rate, Adam alone, greedy action for one state, batched inference.
    Nn(NnBenchArgs),
    /// The whole DQN training loop on a map: environment steps per second.
    Train(TrainBenchArgs),
    /// Checking: simulation throughput on 1 and 2 threads, one evaluation stage, exact
    /// analysis, and runs needed by the sequential methods versus Okamoto.
    Check(CheckBenchArgs),
    /// The local sweep executor: a sweep of short runs one after the other, then on every
    /// core, in one measurement.
    Sweep(SweepBenchArgs),
}

/// Arguments of `esrl bench sweep`.
#[derive(Args, Debug)]
pub struct SweepBenchArgs {
    /// Runs in the sweep (seeds 1..=N of DQN).
    #[arg(long, default_value_t = 8)]
    runs: u64,
    /// Map of the runs.
    #[arg(long, default_value = "barto-small")]
    map: String,
    /// Episodes per run.
    #[arg(long, default_value_t = 2000)]
    episodes: u64,
}

/// Arguments of `esrl bench check`.
#[derive(Args, Debug)]
pub struct CheckBenchArgs {
    /// The environment (MiniGrid: zig-zag, six obstacles).
    #[command(flatten)]
    env: EnvArgs,
    /// A trained policy (file or run directory) on the map; default: a random network
    /// (15-64-64-9 for Racetrack, 385-128-128-3 for MiniGrid).
    #[arg(long)]
    policy: Option<String>,
}

/// Arguments of `esrl bench nn`.
#[derive(Args, Debug)]
pub struct NnBenchArgs {
    /// The environment whose observations feed the network (Racetrack: 15 inputs, 9 actions).
    #[command(flatten)]
    env: EnvArgs,
    /// Hidden layer sizes, within `esrl train`'s limits (at most 8,192 units a layer).
    #[arg(long, value_delimiter = ',', default_value = "64,64", value_parser = clap::value_parser!(u64).range(1..=8192))]
    hidden: Vec<u64>,
    /// Learning steps to time (at least 1).
    #[arg(long, default_value_t = 20_000, value_parser = clap::value_parser!(u64).range(1..=1_000_000_000))]
    steps: u64,
    /// Batch of a learning step [default 64, the kernels' reference figure; training's default
    /// is 512 every 4 steps].
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..=65_536))]
    batch: u64,
}

/// Arguments of `esrl bench train`.
#[derive(Args, Debug)]
pub struct TrainBenchArgs {
    /// The environment (MiniGrid: zig-zag, six obstacles, 385-128-128-3 with lr 1e-4 as in
    /// the paper).
    #[command(flatten)]
    env: EnvArgs,
    /// Algorithm.
    #[arg(long, value_enum, default_value_t = Algo::Dqn)]
    algo: Algo,
    /// Episodes to time: the default is early training (short episodes, a small buffer);
    /// 110000 is the paper's whole schedule (at most 10,000,000).
    #[arg(long, default_value_t = 3000, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    episodes: u64,
    /// A training setting as in `esrl train --set`, e.g. `dqn.batch=64` or
    /// `dqn.train_every=1` (repeatable; default: `esrl train`'s configuration).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
}

/// Arguments of `esrl bench env`.
#[derive(Args, Debug)]
pub struct EnvBenchArgs {
    /// The environment (MiniGrid: the zig-zag layout with six obstacles).
    #[command(flatten)]
    env: EnvArgs,
    /// Steps (and observations) to time (1 to 100,000,000,000).
    #[arg(long, default_value_t = 50_000_000, value_parser = clap::value_parser!(u64).range(1..=100_000_000_000))]
    steps: u64,
    /// Queries sent through the `esrl env transitions` pipe (1 to 1,000,000,000).
    #[arg(long, default_value_t = 2_000_000, value_parser = clap::value_parser!(u64).range(1..=1_000_000_000))]
    queries: u64,
}

/// `esrl bench ...`: the measurements of `esrl_run::bench`, reported on standard output.
pub fn run(c: BenchCommand) -> Result<()> {
    let out = &mut std::io::stdout().lock();
    match c {
        BenchCommand::Env(a) => bench::env(a.env.load()?, a.steps, a.queries, out),
        BenchCommand::Nn(a) => {
            let hidden: Vec<usize> = a.hidden.iter().map(|&h| h as usize).collect();
            bench::nn(a.env.load()?, &hidden, a.steps as usize, a.batch as usize, out)
        }
        BenchCommand::Train(a) => bench::train(a.env.load()?, a.env.map.as_deref(), a.algo, a.episodes, &a.sets, out),
        BenchCommand::Check(a) => bench::check(a.env.load()?, a.env.map.as_deref(), a.policy.as_deref(), out),
        BenchCommand::Sweep(a) => bench::sweep(a.runs, &a.map, a.episodes, out),
    }
}
