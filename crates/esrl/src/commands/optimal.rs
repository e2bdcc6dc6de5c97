//! `esrl optimal`: the best any policy can do on a finite environment, per start region, by
//! value iteration on the full MDP, written in the schema of a check's results (so `plot`
//! redraws it), and optionally the MDP itself for Storm.

use crate::args::EnvArgs;
use anyhow::{bail, Context, Result};
use clap::Args;
use esrl_check::{summarize, CheckTask, Property, TaskError};
use esrl_env::{AnyEnv, Environment};
use esrl_report::results::{write_results, ResultsFile};
use esrl_report::write_atomic;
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
    if a.horizon == 0 || a.horizon > esrl_learn::MAX_HORIZON {
        bail!("--horizon {}: the step limit T must lie in 1..={}", a.horizon, esrl_learn::MAX_HORIZON);
    }
    if !(0.0..=1.0).contains(&a.gamma) {
        bail!("--gamma {}: the discount must lie in [0, 1]", a.gamma);
    }
    if a.max_states == 0 || a.max_steps.is_nan() || a.max_steps <= 0.0 {
        bail!("--max-states and --max-steps must be positive");
    }
    if a.env.obstacles.is_some() {
        bail!("--obstacles applies to MiniGrid, which has no computable optimum; esrl optimal needs a Racetrack map");
    }
    let env = a.env.load()?;
    let AnyEnv::Racetrack(e) = &env else {
        bail!(
            "esrl optimal needs a finite environment (Racetrack): MiniGrid's state space is far too large to enumerate"
        );
    };
    let out = a.out.clone().unwrap_or_else(|| {
        let stem = std::path::Path::new(&e.map_name()).file_stem().map(|s| s.to_string_lossy().into_owned());
        PathBuf::from(format!("optimal-{}", stem.unwrap_or_default()))
    });
    let started = std::time::Instant::now();
    let task =
        CheckTask::exact(vec![Property::Goal, Property::Return], (0..e.n_regions()).collect(), a.horizon, a.gamma);
    let (regions, size, mdp) =
        esrl_check::optimal::optimal_within(e, &task, a.max_states, a.max_steps).map_err(|err| match err {
            TaskError::ChainTooLarge(limit) => anyhow::anyhow!(
                "the MDP has more than {limit} states reachable within T = {}; raise --max-states",
                a.horizon
            ),
            TaskError::ExactTooLong { work, limit, .. } => anyhow::anyhow!(
                "value iteration needs about {work:.2e} choice updates, more than --max-steps {limit:.1e}: raise it, or shorten --horizon"
            ),
            other => other.into(),
        })?;
    let seconds = started.elapsed().as_secs_f64();
    let file = ResultsFile {
        esrl_version: env!("CARGO_PKG_VERSION").into(),
        policy: "optimal (value iteration on the MDP)".into(),
        policy_hash: None,
        env: e.name(),
        env_kind: env.kind(),
        map: a.env.map.clone().unwrap_or_else(|| env.kind().default_map().into()),
        noise: a.env.noise,
        obstacles: 0,
        action_rule: "optimal".into(),
        guarantees: vec![
            (Property::Goal, "exact optimum over all policies (finite-horizon value iteration on the MDP)".into()),
            (Property::Return, "exact optimum over all policies (finite-horizon value iteration on the MDP)".into()),
        ],
        goal_summary: summarize(&regions, Property::Goal),
        return_summary: summarize(&regions, Property::Return),
        chain: Some(size),
        seconds,
        threads: 1,
        regions,
        optimum: None,
        task,
    };
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    write_results(e, &file, &out)?;
    if a.drn {
        let header = format!(
            "Exported by esrl {}: the MDP of {} (noise {}) over the states reachable within T = {}.\nCheck e.g. Pmax=? [F<={} \"goal\"] per start state (label start_<x>_<y>).",
            env!("CARGO_PKG_VERSION"),
            e.name(),
            e.noise(),
            a.horizon,
            a.horizon
        );
        write_atomic(&out.join("mdp.drn"), esrl_check::optimal::to_drn(e, &mdp, &header).as_bytes())?;
    }
    eprintln!(
        "optimum on {} (noise {}), {} regions: MDP of {} states ({} expanded), {} transitions, T = {}, γ = {}",
        e.name(),
        e.noise(),
        file.regions.len(),
        size.states,
        mdp.expanded,
        size.transitions,
        a.horizon,
        a.gamma
    );
    for (name, s) in [("goal probability", &file.goal_summary), ("discounted return", &file.return_summary)] {
        if let Some(s) = s {
            eprintln!("optimal {name}: mean {:.4}, selected ({}) mean {:.4}", s.mean, s.selected, s.mean_selected);
        }
    }
    eprintln!("{seconds:.2} s; results in {}{}", out.display(), if a.drn { " (with mdp.drn)" } else { "" });
    Ok(())
}
