//! `esrl sweep`: experiment grids from a sweep file (see `esrl_sweep` for the format).
//!
//! Every subcommand first resolves the whole sweep into a [`SweepPlan`]: each run's
//! configuration validated exactly as `esrl train` validates it, each run named, so a bad
//! value fails in the first second, naming the sweep file's line. `run` then executes runs
//! as child processes (`esrl sweep run-one`), `submit` writes and submits a Slurm job array
//! whose tasks run the same command, `status` reads the run directories (and `squeue`),
//! `collect` compares the finished runs.

use crate::args::MethodArgs;
use crate::commands::compare::CompareArgs;
use crate::interrupt::Exit;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use esrl_run::sweep::{human, SweepPlan, Target};
pub use esrl_run::sweep::{planned_runs, policy_reads_back, resolve_jobs, run_status, validate};
use esrl_stages::{RunConfig, StageKind};
use esrl_sweep::state::RunStatus;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

mod plan;
mod run;
mod status;
mod submit;

use plan::plan_cmd;
use run::{run_cmd, run_one_cmd};
use status::{collect_cmd, status_cmd};
use submit::submit_cmd;

/// `esrl sweep` subcommands.
#[derive(Subcommand, Debug)]
pub enum SweepCommand {
    /// List the runs a sweep file expands to, with their directory names and estimated cost.
    Plan(PlanArgs),
    /// Run the sweep on this machine, N runs at a time (resumable: run it again to continue).
    Run(RunArgs),
    /// Submit the sweep to Slurm as a job array (one task per run, requeued at its time limit).
    Submit(SubmitArgs),
    /// Show which runs are done, running, failed, stopped or waiting (and queued on Slurm).
    Status(StatusArgs),
    /// Compare the finished runs: one table per map (and per value of the other axes), into
    /// SWEEP/collect/GROUP/ (table.md, table.csv, best.csv, bar charts) with collect/index.md.
    Collect(CollectArgs),
    /// Train one run of the sweep (what `run` and each Slurm task execute).
    RunOne(RunOneArgs),
}

/// The sweep file and where its runs go.
#[derive(Args, Debug, Clone)]
pub struct SweepTarget {
    /// The sweep file (TOML: [fixed] settings, [axes], [[exclude]]; see README "Sweeps").
    file: PathBuf,
    /// The sweep directory [default: the file's `out`, else sweeps/NAME].
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Arguments of `esrl sweep plan`.
#[derive(Args, Debug)]
pub struct PlanArgs {
    #[command(flatten)]
    target: SweepTarget,
}

/// Arguments of `esrl sweep run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    target: SweepTarget,
    /// Runs at a time [default: one per core]; each gets cores / jobs threads for its stages
    /// and final check (results do not depend on it).
    #[arg(long, short)]
    jobs: Option<usize>,
    /// Run the runs that failed before again (by default they are reported and skipped).
    #[arg(long)]
    retry_failed: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// Arguments of `esrl sweep submit`.
#[derive(Args, Debug)]
pub struct SubmitArgs {
    #[command(flatten)]
    target: SweepTarget,
    /// Submit to Slurm (the scheduler esrl supports; the default).
    #[arg(long)]
    slurm: bool,
    /// Slurm partition [default: the cluster's default partition].
    #[arg(long)]
    partition: Option<String>,
    /// Time limit per task (HH:MM:SS, D-HH:MM:SS, ...). A run longer than this checkpoints
    /// before the limit and is requeued, so it need not cover a whole run.
    #[arg(long, default_value = "04:00:00")]
    time: String,
    /// Cores per task (its stages and final check use them all).
    #[arg(long, default_value_t = 1)]
    cpus_per_task: usize,
    /// At most this many tasks at once (`--array=...%K`) [default: no limit].
    #[arg(long)]
    max_parallel: Option<usize>,
    /// Seconds before the time limit at which a task checkpoints and requeues [default: a
    /// tenth of --time, at least 60, at most 900].
    #[arg(long)]
    stop_before: Option<u64>,
    /// Write the job script and print it, without submitting.
    #[arg(long)]
    dry_run: bool,
    /// Submit the runs that failed before too.
    #[arg(long)]
    retry_failed: bool,
}

/// Arguments of `esrl sweep status`.
#[derive(Args, Debug)]
pub struct StatusArgs {
    #[command(flatten)]
    target: SweepTarget,
    /// List every run, not only those that are not done.
    #[arg(long)]
    all: bool,
    /// Wait until no run is running or queued (and no `sweep run` is at work), then show the
    /// status (exit status 0 when every run is done, 1 otherwise).
    #[arg(long)]
    wait: bool,
    /// With --wait: give up after this many seconds (exit status 2).
    #[arg(long, value_name = "SECONDS", requires = "wait")]
    timeout: Option<u64>,
}

/// Arguments of `esrl sweep collect`.
#[derive(Args, Debug)]
pub struct CollectArgs {
    #[command(flatten)]
    target: SweepTarget,
    #[command(flatten)]
    method: MethodArgs,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

/// Arguments of `esrl sweep run-one`.
#[derive(Args, Debug)]
pub struct RunOneArgs {
    #[command(flatten)]
    target: SweepTarget,
    /// The run's index in the plan (`esrl sweep plan` lists them).
    #[arg(long)]
    index: usize,
    /// Refuse to run unless the plan's fingerprint is this (job scripts pass the one they
    /// were written for, so an edited sweep file cannot shift a task onto another run).
    #[arg(long)]
    expect: Option<String>,
    /// Worker threads of the stages and the final check [default: $SLURM_CPUS_PER_TASK, else
    /// all cores].
    #[arg(long)]
    threads: Option<usize>,
    /// Stop with a checkpoint once this many seconds have passed (exit status 75, resumable).
    #[arg(long, value_name = "SECONDS", value_parser = clap::value_parser!(u64).range(..=10 * 365 * 86400))]
    deadline_seconds: Option<u64>,
    /// Print `progress EPISODE TOTAL` lines on stdout.
    #[arg(long)]
    progress: bool,
}

/// `esrl sweep`.
pub fn run(c: SweepCommand) -> Result<()> {
    match c {
        SweepCommand::Plan(a) => plan_cmd(a),
        SweepCommand::Run(a) => run_cmd(a),
        SweepCommand::Submit(a) => submit_cmd(a),
        SweepCommand::Status(a) => status_cmd(a),
        SweepCommand::Collect(a) => collect_cmd(a),
        SweepCommand::RunOne(a) => run_one_cmd(a),
    }
}

impl SweepTarget {
    /// The library's view of these flags.
    fn target(&self) -> Target {
        Target { file: self.file.clone(), out: self.out.clone() }
    }

    /// The sweep resolved (see [`Target::plan`]).
    fn plan(&self) -> Result<SweepPlan> {
        self.target().plan()
    }
}
