//! Evaluation stages (the paper's section 3): at fixed episode counts the current policy is
//! checked from every region by DSMC, the verdict E: regions → [0, 1] is computed for the
//! chosen objective, and training is shifted toward the weak regions:
//!
//! * EID (eq. 15): start regions are drawn ∝ (1 − E + ε_p)·β (β uniform);
//! * EPR (eq. 16): every stored transition of region i gets priority (1 − E_i + ε_p)^α.
//!
//! The loop itself is [`train`]: it drives a [`Trainer`] episode by episode and calls back
//! after every episode (progress, checkpoints) and every stage (stage files), so the binary
//! owns all I/O. A stage happens right after the episode that brings the count to a stage
//! point, before any checkpoint of that episode, so resumed runs never repeat or skip one.

pub mod config;
pub mod variant;

pub use config::{env_defaults, ReturnRange, RunConfig, StageKind, StagesConfig};
use esrl_check::{check_exact, check_statistical, CheckTask, Property, RegionResult, TaskError};
use esrl_env::{Environment, FiniteEnvironment, Purpose, Rng};
use esrl_learn::{EpisodeRecord, Trainer};
use esrl_nn::Policy;
use std::ops::ControlFlow;
pub use variant::{Family, Variant};

/// Why a stage cannot run.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// The stage's check failed.
    #[error("evaluation stage: {0}")]
    Check(TaskError),
    /// EPR on a learner without replay.
    #[error("{0}")]
    Learner(String),
    /// A callback failed.
    #[error("{0}")]
    Callback(String),
}

// By hand rather than `#[from]`, which would make the task error the source too and print
// its message twice in a cause chain.
impl From<TaskError> for StageError {
    fn from(e: TaskError) -> Self {
        StageError::Check(e)
    }
}

/// How a stage checks the policy.
pub trait Evaluator<E: Environment>: Sync {
    /// Per-region results of `task` for `policy`.
    fn evaluate(&self, env: &E, policy: &Policy, task: &CheckTask) -> Result<Vec<RegionResult>, TaskError>;
}

/// Statistical checking (any environment) on a pool of `threads` workers.
pub struct Statistical {
    /// Worker threads (regions in parallel).
    pub threads: usize,
}

impl<E: Environment> Evaluator<E> for Statistical {
    fn evaluate(&self, env: &E, policy: &Policy, task: &CheckTask) -> Result<Vec<RegionResult>, TaskError> {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(self.threads.max(1)).build().expect("a thread pool");
        pool.install(|| check_statistical(env, policy, task, &|| {}))
    }
}

/// Exact analysis of the induced chain (finite environments).
pub struct Exact;

impl<E: FiniteEnvironment> Evaluator<E> for Exact {
    fn evaluate(&self, env: &E, policy: &Policy, task: &CheckTask) -> Result<Vec<RegionResult>, TaskError> {
        check_exact(env, policy, task).map(|(r, _)| r)
    }
}

/// What one stage found and did.
#[derive(Clone, Debug)]
pub struct StageOutcome {
    /// Stage number, 1-based.
    pub index: usize,
    /// Episodes trained before the stage.
    pub episode: u64,
    /// The check's per-region results.
    pub results: Vec<RegionResult>,
    /// E per region, in [0, 1].
    pub values: Vec<f64>,
    /// The new distribution (EID: start regions; EPR: replay mass per region), normalised.
    pub distribution: Vec<f64>,
    /// Wall-clock seconds of the check.
    pub seconds: f64,
}

/// The check task of stage `index` (its own evaluation seed).
pub fn stage_task<E: Environment>(
    env: &E,
    cfg: &StagesConfig,
    seed: u64,
    horizon: usize,
    gamma: f64,
    index: usize,
) -> CheckTask {
    let (lo, hi) = cfg.return_range.interval(env.rewards(), gamma, horizon);
    CheckTask {
        properties: vec![cfg.objective],
        regions: (0..env.n_regions()).collect(),
        method: cfg.method,
        eps_goal: cfg.eps,
        // ε is given in normalised units; the checker works in return units.
        eps_return: cfg.eps * (hi - lo),
        kappa: cfg.kappa,
        simultaneous: false,
        seed: Rng::stream(seed, Purpose::Evaluation, u64::MAX, index as u64).next_u64(),
        horizon,
        gamma,
        clamp_return: (cfg.clamp_each_run && cfg.objective == Property::Return).then_some((lo, hi)),
    }
}

/// E per region from a check: the goal probability, or the return normalised linearly over
/// `range` (r_min ↦ 0, r_max ↦ 1) and clamped to [0, 1].
pub fn evaluation_values(results: &[RegionResult], objective: Property, range: (f64, f64)) -> Vec<f64> {
    let bounds = range;
    results
        .iter()
        .map(|r| match objective {
            Property::Goal => r.goal.as_ref().map_or(0.0, |e| e.value),
            Property::Return => {
                r.ret.as_ref().map_or(0.0, |e| ((e.value - bounds.0) / (bounds.1 - bounds.0)).clamp(0.0, 1.0))
            }
        })
        .collect()
}

/// EID weights (eq. 15 with uniform β): (1 − E + ε_p).
pub fn eid_weights(values: &[f64], eps_p: f64) -> Vec<f64> {
    values.iter().map(|e| 1.0 - e + eps_p).collect()
}

/// EPR priorities (eq. 16): (1 − E + ε_p)^α.
pub fn epr_priorities(values: &[f64], eps_p: f64, alpha: f64) -> Vec<f64> {
    values.iter().map(|e| (1.0 - e + eps_p).powf(alpha)).collect()
}

/// Runs one stage: checks the current policy and installs the new start weights or replay
/// priorities.
pub fn run_stage<E: Environment, V: Evaluator<E>>(
    trainer: &mut Trainer<E>,
    st: &StagesConfig,
    evaluator: &V,
    index: usize,
) -> Result<StageOutcome, StageError> {
    let cfg = trainer.config().clone();
    let env = trainer.env();
    let task = stage_task(env, st, cfg.seed, cfg.horizon, cfg.gamma, index);
    let started = std::time::Instant::now();
    let results = evaluator.evaluate(env, &trainer.policy(), &task)?;
    let seconds = started.elapsed().as_secs_f64();
    let range = st.return_range.interval(env.rewards(), cfg.gamma, cfg.horizon);
    let values = evaluation_values(&results, st.objective, range);
    let distribution = match st.kind {
        StageKind::Eid => {
            let w = eid_weights(&values, st.eps_p);
            trainer.set_start_weights(Some(w.clone()));
            normalise(w)
        }
        StageKind::Epr => {
            let w = epr_priorities(&values, st.eps_p, st.alpha);
            let counts = trainer.replay_region_counts().unwrap_or_default();
            trainer.set_region_priorities(w.clone()).map_err(StageError::Learner)?;
            normalise(w.iter().zip(&counts).map(|(p, &c)| p * c as f64).collect())
        }
        StageKind::None => Vec::new(),
    };
    Ok(StageOutcome { index, episode: trainer.episode, results, values, distribution, seconds })
}

fn normalise(v: Vec<f64>) -> Vec<f64> {
    let total: f64 = v.iter().sum();
    if total > 0.0 {
        v.into_iter().map(|x| x / total).collect()
    } else {
        v
    }
}

/// Trains until `stop` episodes (at most the configured M), running every stage due on the
/// way. `on_episode` sees every episode's record (after that episode's stage, if one was
/// due) and may end training early with `ControlFlow::Break` (an interrupt, a deadline): the
/// trainer is then at an episode boundary, ready for a checkpoint. `on_stage` sees every
/// stage's outcome.
pub fn train<E, V, FE, FS>(
    trainer: &mut Trainer<E>,
    stages: &StagesConfig,
    evaluator: &V,
    stop: u64,
    mut on_episode: FE,
    mut on_stage: FS,
) -> Result<(), StageError>
where
    E: Environment,
    V: Evaluator<E>,
    FE: FnMut(&Trainer<E>, &EpisodeRecord) -> Result<ControlFlow<()>, String>,
    FS: FnMut(&Trainer<E>, &StageOutcome) -> Result<(), String>,
{
    let points = stages.stage_points();
    let stop = stop.min(trainer.config().episodes);
    // A stage at episode 0 (P = 0) comes before any training.
    if trainer.episode == 0 && points.first() == Some(&0) {
        let outcome = run_stage(trainer, stages, evaluator, 1)?;
        on_stage(trainer, &outcome).map_err(StageError::Callback)?;
    }
    while trainer.episode < stop {
        let rec = trainer.run_episode();
        if let Some(k) = points.iter().position(|&p| p == trainer.episode && p > 0) {
            let outcome = run_stage(trainer, stages, evaluator, k + 1)?;
            on_stage(trainer, &outcome).map_err(StageError::Callback)?;
        }
        if on_episode(trainer, &rec).map_err(StageError::Callback)?.is_break() {
            break;
        }
    }
    Ok(())
}
