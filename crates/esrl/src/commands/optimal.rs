//! `esrl optimal`: the best any policy can do on a finite environment, per start region
//! (`esrl_run::optimal`), and optionally the MDP itself for Storm.

use crate::args::EnvArgs;
use anyhow::{bail, Result};
use clap::Args;
use esrl_run::optimal::{optimal, OptimalSettings};
use std::path::PathBuf;

/// Arguments of `esrl optimal`.
#[derive(Args, Debug)]
pub struct OptimalArgs {
    #[command(flatten)]
    env: EnvArgs,
    /// Step limit T.
    #[arg(long, default_value_t = 100)]
    horizon: usize,
    /// Discount γ of the return.
    #[arg(long, default_value_t = 0.99)]
    gamma: f64,
    /// Output directory [default: optimal-MAP].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write the MDP as mdp.drn for Storm (check e.g. Pmax=? [F<=T "goal"]).
    #[arg(long)]
    drn: bool,
    /// Give up once the MDP reaches more states than this (memory stays bounded).
    #[arg(long, default_value_t = esrl_check::DEFAULT_MAX_STATES, value_name = "STATES")]
    max_states: usize,
    /// Give up if value iteration needs more choice updates than this.
    #[arg(long, default_value_t = esrl_check::DEFAULT_MAX_STEPS, value_name = "UPDATES")]
    max_steps: f64,
}

/// `esrl optimal`.
pub fn run(a: OptimalArgs) -> Result<()> {
    let settings = OptimalSettings {
        horizon: a.horizon,
        gamma: a.gamma,
        max_states: a.max_states,
        max_steps: a.max_steps,
        drn: a.drn,
    };
    settings.validate()?;
    if a.env.obstacles.is_some() {
        bail!("--obstacles applies to MiniGrid, which has no computable optimum; esrl optimal needs a Racetrack map");
    }
    let env = a.env.load()?;
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from(format!("optimal-{}", a.env.spec().map_stem())));
    let done = optimal(&env, a.env.spec().map, a.env.noise, &settings, &out)?;
    eprintln!(
        "optimum on {} ({}), {} regions: MDP of {} states ({} expanded), {} transitions, T = {}, γ = {}",
        done.file.env,
        env.describe().1,
        done.file.regions.len(),
        done.states,
        done.expanded,
        done.transitions,
        a.horizon,
        a.gamma
    );
    for (name, s) in [("goal probability", &done.file.goal_summary), ("discounted return", &done.file.return_summary)] {
        if let Some(s) = s {
            eprintln!("optimal {name}: mean {:.4}, selected ({}) mean {:.4}", s.mean, s.selected, s.mean_selected);
        }
    }
    eprintln!("{:.2} s; results in {}{}", done.file.seconds, out.display(), if a.drn { " (with mdp.drn)" } else { "" });
    Ok(())
}
