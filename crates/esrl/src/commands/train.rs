//! `esrl train`: the flags become a run configuration (defaults ← environment defaults ←
//! CONFIG ← flags ← `--set`) and a [`TrainPlan`], which `esrl_run::train` trains with
//! progress bars on the terminal.

use crate::args::EnvArgs;
use crate::runconfig::{read_table, resolve, set_value};
use crate::terminal::Terminal;
use anyhow::{bail, Context, Result};
use clap::Args;
use esrl_check::Property;
use esrl_learn::Algo;
use esrl_run::observe::Observer;
use esrl_run::train::TrainOptions;
pub use esrl_run::train::{execute_locked, TrainEnd, TrainPlan};
use esrl_stages::{RunConfig, StageKind};
use std::path::PathBuf;

/// Arguments of `esrl train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// TOML configuration (see a run directory's config.toml for every field).
    config: Option<String>,
    /// Environment, map, noise and obstacles [config: env, map, noise, obstacles]. MiniGrid
    /// takes the paper's MiniGrid settings unless set: layout zigzag, 6 obstacles, hidden
    /// [128,128], lr 1e-4, 40,000 episodes, 3 stages.
    #[command(flatten)]
    env: EnvArgs,
    /// Algorithm [config: algo; default dqn].
    #[arg(long, value_enum)]
    algo: Option<Algo>,
    /// Training episodes M [config: episodes; default M = P + N·L of the stage schedule:
    /// 110,000 for Racetrack, 40,000 for MiniGrid, as in the paper; baselines included].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=i64::MAX as u64))]
    episodes: Option<u64>,
    /// Master seed [config: seed; default 1; at most 2^63 − 1, TOML's largest integer].
    #[arg(long, value_parser = clap::value_parser!(u64).range(..=i64::MAX as u64))]
    seed: Option<u64>,
    /// Evaluation stages: none, eid (reweight start regions) or epr (reweight replay)
    /// [config: stages.kind].
    #[arg(long, value_enum)]
    stages: Option<StageKind>,
    /// Objective of the stages: goal (probability) or return [config: stages.objective].
    #[arg(long, value_enum)]
    objective: Option<Property>,
    /// Override any field, e.g. --set dqn.lr=0.001 --set hidden=[128,128] (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Run directory [default runs/MAP-VARIANT-seedS, e.g. runs/maze-dqn-seed1 or
    /// runs/maze-eid-g-dqn-seed1].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its last checkpoint (from the start if it was
    /// stopped before its first one; a finished run gets its final files and check completed).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["config", "env", "map", "noise", "obstacles", "algo", "episodes", "seed", "set", "out", "stages", "objective"])]
    resume: Option<PathBuf>,
    /// Replace an existing run directory.
    #[arg(long)]
    force: bool,
    /// Stop (with a checkpoint) once this many episodes are done in total; continue later
    /// with --resume. For time-limited jobs.
    #[arg(long, value_name = "EPISODES")]
    stop_after: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Skip the check of the final policy (written to RUN/check).
    #[arg(long)]
    no_check: bool,
    /// Worker threads of the evaluation stages and the final check [default: all cores];
    /// results do not depend on it.
    #[arg(long)]
    threads: Option<usize>,
}

/// The TOML value of a typed flag (its serde name).
fn value_of<T: serde::Serialize>(v: T) -> Result<toml::Value> {
    toml::Value::try_from(v).context("a flag value")
}

impl TrainArgs {
    /// The configuration: defaults ← environment defaults ← CONFIG ← flags ← --set.
    fn config(&self) -> Result<(RunConfig, String)> {
        let mut table = read_table(self.config.as_deref())?;
        let flags: [(&str, Option<toml::Value>); 9] = [
            ("env", self.env.env.map(value_of).transpose()?),
            ("map", self.env.map.clone().map(toml::Value::String)),
            ("noise", self.env.noise.map(toml::Value::Float)),
            ("obstacles", self.env.obstacles.map(|n| toml::Value::Integer(n as i64))),
            ("algo", self.algo.map(value_of).transpose()?),
            ("episodes", self.episodes.map(|n| toml::Value::Integer(n as i64))),
            ("seed", self.seed.map(|n| toml::Value::Integer(n as i64))),
            ("stages.kind", self.stages.map(value_of).transpose()?),
            ("stages.objective", self.objective.map(value_of).transpose()?),
        ];
        for (k, v) in flags {
            if let Some(v) = v {
                set_value(&mut table, k, v)?;
            }
        }
        let source = self.config.clone().unwrap_or_else(|| "command line".into());
        let (cfg, text) = resolve(table, &self.set, &source)?;
        if self.objective.is_some() && cfg.stages.kind == StageKind::None {
            bail!("--objective applies to evaluation stages; give --stages eid or --stages epr with it");
        }
        Ok((cfg, text))
    }

    /// Resolves every setting before any work: a bad value fails here.
    pub fn plan(self, observer: &dyn Observer) -> Result<TrainPlan> {
        let options = TrainOptions { stop_after: self.stop_after, no_check: self.no_check, threads: self.threads };
        match self.resume {
            Some(dir) => TrainPlan::resume(dir, options, observer),
            None => {
                let (cfg, text) = self.config()?;
                TrainPlan::fresh(cfg, text, self.out, self.force, options)
            }
        }
    }
}

/// `esrl train`.
pub fn run(a: TrainArgs) -> Result<()> {
    crate::interrupt::install();
    let terminal = Terminal::new(a.quiet, "episodes");
    let plan = a.plan(&terminal)?;
    let dir = plan.dir().to_path_buf();
    match esrl_run::train::execute(plan, &terminal)? {
        TrainEnd::Interrupted => Err(crate::interrupt::Exit::interrupted(format!(
            "interrupted: the run is saved; continue with: esrl train --resume {}",
            dir.display()
        ))),
        _ => Ok(()),
    }
}
