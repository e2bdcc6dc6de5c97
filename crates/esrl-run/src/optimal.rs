//! The best any policy can do on a finite environment, per start region (`esrl optimal`):
//! value iteration on the full MDP for the maximal goal probability within T and the maximal
//! expected discounted return, written in the schema of a check's results (so `plot` and
//! `compare` read it), and optionally the MDP with its nondeterministic choices for Storm.

use anyhow::{bail, Context, Result};
use esrl_check::{summarize, CheckTask, Property, TaskError};
use esrl_env::{with_finite_env, AnyEnv, FiniteEnvironment};
use esrl_report::results::{write_results, ResultsFile};
use esrl_report::write_atomic;
use std::path::Path;

/// The optimum's task and limits.
#[derive(Clone, Debug)]
pub struct OptimalSettings {
    /// Step limit T.
    pub horizon: usize,
    /// Discount γ of the return.
    pub gamma: f64,
    /// Most MDP states.
    pub max_states: usize,
    /// Most choice updates of value iteration.
    pub max_steps: f64,
    /// Also write the MDP as mdp.drn.
    pub drn: bool,
}

impl OptimalSettings {
    /// Refuses an impossible step limit, discount or limit.
    pub fn validate(&self) -> Result<()> {
        if self.horizon == 0 || self.horizon > esrl_learn::MAX_HORIZON {
            bail!("--horizon {}: the step limit T must lie in 1..={}", self.horizon, esrl_learn::MAX_HORIZON);
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            bail!("--gamma {}: the discount must lie in [0, 1]", self.gamma);
        }
        if self.max_states == 0 || self.max_steps.is_nan() || self.max_steps <= 0.0 {
            bail!("--max-states and --max-steps must be positive");
        }
        Ok(())
    }
}

/// What [`optimal`] wrote and how large its MDP was.
pub struct Optimum {
    /// The results as written (results.json).
    pub file: ResultsFile,
    /// MDP states.
    pub states: usize,
    /// States expanded.
    pub expanded: usize,
    /// MDP transitions.
    pub transitions: usize,
}

/// Computes the optimum of every region of `env` (`map` and `noise` as the user named them)
/// and writes results.json, results.csv and heat maps, and with `drn` the MDP, into `out`;
/// refused where the environment is not finite.
pub fn optimal(env: &AnyEnv, map: String, noise: Option<f64>, s: &OptimalSettings, out: &Path) -> Result<Optimum> {
    s.validate()?;
    with_finite_env!(env, e => optimal_of(e, env, map, noise, s, out), _ => bail!(
        "esrl optimal needs a finite environment: the state space of {} is far too large to enumerate",
        env.describe().0
    ))
}

/// [`optimal`] on the finite environment `env` (`any` is the same, by kind).
fn optimal_of<E: FiniteEnvironment>(
    env: &E,
    any: &AnyEnv,
    map: String,
    noise: Option<f64>,
    s: &OptimalSettings,
    out: &Path,
) -> Result<Optimum> {
    let started = std::time::Instant::now();
    let task =
        CheckTask::exact(vec![Property::Goal, Property::Return], (0..env.n_regions()).collect(), s.horizon, s.gamma);
    let (regions, size, mdp) =
        esrl_check::optimal::optimal_within(env, &task, s.max_states, s.max_steps).map_err(|err| match err {
            TaskError::ChainTooLarge(limit) => anyhow::anyhow!(
                "the MDP has more than {limit} states reachable within T = {}; raise --max-states",
                s.horizon
            ),
            TaskError::ExactTooLong { work, limit, .. } => anyhow::anyhow!(
                "value iteration needs about {work:.2e} choice updates, more than --max-steps {limit:.1e}: raise it, or shorten --horizon"
            ),
            other => other.into(),
        })?;
    let exact = "exact optimum over all policies (finite-horizon value iteration on the MDP)";
    let file = ResultsFile {
        esrl_version: env!("CARGO_PKG_VERSION").into(),
        policy: "optimal (value iteration on the MDP)".into(),
        policy_hash: None,
        env: env.name(),
        env_kind: any.kind(),
        map,
        noise,
        obstacles: 0,
        action_rule: "optimal".into(),
        guarantees: vec![(Property::Goal, exact.into()), (Property::Return, exact.into())],
        goal_summary: summarize(&regions, Property::Goal),
        return_summary: summarize(&regions, Property::Return),
        chain: Some(size),
        seconds: started.elapsed().as_secs_f64(),
        threads: 1,
        regions,
        optimum: None,
        task,
    };
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    write_results(env, &file, out)?;
    if s.drn {
        let header = format!(
            "Exported by esrl {}: the MDP of {} ({}) over the states reachable within T = {}.\nCheck e.g. Pmax=? [F<={} \"goal\"] per start state (label start_<x>_<y>).",
            env!("CARGO_PKG_VERSION"),
            env.name(),
            any.describe().1,
            s.horizon,
            s.horizon
        );
        write_atomic(&out.join("mdp.drn"), esrl_check::optimal::to_drn(env, &mdp, &header).as_bytes())?;
    }
    Ok(Optimum { file, states: size.states, expanded: mdp.expanded, transitions: size.transitions })
}
