//! A check as a task (properties, regions, method, ε, κ, seed) handed to a checker that
//! returns one typed result per region.

use crate::exact::{build_chain_within, solve_regions};
use crate::method::{Acc, Estimate, Method, Property, Rule};
use crate::sim::{simulate, RunOutcome, SimBuffers};
use crate::Controller;
use esrl_env::{Environment, FiniteEnvironment};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// What to check and how.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckTask {
    /// Properties to estimate.
    pub properties: Vec<Property>,
    /// Regions to check (indices).
    pub regions: Vec<usize>,
    /// Method (for the return property, `clopper-pearson` means `bernstein`).
    pub method: Method,
    /// Half-width ε for the goal probability.
    pub eps_goal: f64,
    /// Half-width ε for the discounted return.
    pub eps_return: f64,
    /// Error probability κ, per region unless `simultaneous`.
    pub kappa: f64,
    /// Divide κ over the regions (Bonferroni) for one guarantee over all of them.
    pub simultaneous: bool,
    /// Seed of the evaluation streams.
    pub seed: u64,
    /// Step limit T.
    pub horizon: usize,
    /// Discount γ.
    pub gamma: f64,
    /// Clamp each simulated run's return into `[lo, hi]` before estimating: the estimate is
    /// then of the mean clamped return, and the return rule needs only that range (an
    /// evaluation stage's E in [0, 1]). `None`: the plain return over the T-step bounds. An
    /// exact analysis computes the expected return and ignores this.
    #[serde(default)]
    pub clamp_return: Option<(f64, f64)>,
}

impl CheckTask {
    /// Exact analysis of `properties` from `regions` with step limit `horizon` and discount
    /// `gamma` (ε, κ and the seed do not apply; they get harmless valid values).
    pub fn exact(properties: Vec<Property>, regions: Vec<usize>, horizon: usize, gamma: f64) -> Self {
        CheckTask {
            properties,
            regions,
            method: Method::Exact,
            eps_goal: 0.01,
            eps_return: 1.0,
            kappa: 0.05,
            simultaneous: false,
            seed: 0,
            horizon,
            gamma,
            clamp_return: None,
        }
    }

    /// The interval each run's return lies in: the clamp, else the T-step bounds of `env`.
    pub fn return_interval<E: Environment>(&self, env: &E) -> (f64, f64) {
        self.clamp_return.unwrap_or_else(|| env.rewards().return_bounds(self.gamma, self.horizon))
    }
}

/// Most states an exact analysis explores unless told otherwise (a few GB of memory; Maze's
/// induced chains have tens of thousands).
pub const DEFAULT_MAX_STATES: usize = 5_000_000;

/// Most simulated steps a statistical check may need in the worst case unless told otherwise
/// (about 3.5 hours on two cores at 4 M steps/s each).
pub const DEFAULT_MAX_STEPS: f64 = 1e11;

/// Runs simulated per call of the sampler: bounds the memory of one look (256 MiB of
/// outcomes a thread) however many runs a rule asks for. A look of more runs is simulated in
/// chunks, whose lockstep batches differ from one long call; on MiniGrid, where the first
/// layer rounds relative to each batch's first row, such a look (ε below about 4e-4) may
/// then differ in the last bits from what an unchunked simulation would give. Every look of
/// at most 2^24 runs is simulated in one call, as always.
const RUNS_PER_CHUNK: u64 = 1 << 24;

/// Why a task cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TaskError {
    /// κ outside (0, 1).
    #[error("kappa = {0}: the error probability must lie strictly between 0 and 1, e.g. 0.05")]
    Kappa(f64),
    /// ε not positive.
    #[error("{0} = {1}: the half-width must be positive, e.g. 0.05 for probabilities")]
    Eps(&'static str, f64),
    /// A return clamp that is not an interval.
    #[error("return clamp [{0}, {1}]: it must be a finite interval with lower < upper")]
    Clamp(f64, f64),
    /// Unknown region.
    #[error("region {0} does not exist (the environment has {1} regions)")]
    Region(usize, usize),
    /// Stopped on request (Ctrl-C in the Python package) before every region was done.
    #[error("interrupted before every region was checked")]
    Interrupted,
    /// Exact analysis requested where it is unavailable.
    #[error(
        "exact analysis needs a finite environment; use a statistical method (okamoto, clopper-pearson, bernstein)"
    )]
    NotFinite,
    /// The induced chain is too large to enumerate.
    #[error("the induced Markov chain has more than {0} reachable states: exact analysis would need too much memory and time; use a statistical method (e.g. --method clopper-pearson) or raise the limit (--max-states)")]
    ChainTooLarge(usize),
    /// The statistical check could need more simulation than allowed.
    #[error("this check may need up to {steps:.2e} simulated steps ({regions} regions × up to {runs} runs × T = {horizon} steps), more than the limit of {limit:.1e} (hours of work): loosen --eps / --eps-return or --kappa, check fewer regions, or raise the limit (--max-steps)")]
    TooMuchWork {
        /// Worst-case steps.
        steps: f64,
        /// Regions to check.
        regions: usize,
        /// Most runs per region (over all properties).
        runs: u64,
        /// Step limit.
        horizon: usize,
        /// The limit.
        limit: f64,
    },
    /// Backward induction over the chain would take too long.
    #[error("exact analysis of {states} states over T = {horizon} steps needs about {work:.2e} state updates, more than the limit of {limit:.1e}: use a statistical method (e.g. --method clopper-pearson) or raise the limit (--max-steps)")]
    ExactTooLong {
        /// States of the chain.
        states: usize,
        /// Step limit.
        horizon: usize,
        /// States × T.
        work: f64,
        /// The limit.
        limit: f64,
    },
    /// Policy and environment do not fit.
    #[error("the policy expects {got_in} inputs and {got_out} actions, the environment has {want_in} and {want_out}; was it trained for another environment?")]
    Shape {
        /// Policy inputs.
        got_in: usize,
        /// Policy outputs.
        got_out: usize,
        /// Environment observation length.
        want_in: usize,
        /// Environment actions.
        want_out: usize,
    },
}

/// One region's verdict.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegionResult {
    /// Region index.
    pub region: usize,
    /// Its cell (row, column).
    pub cell: (u16, u16),
    /// Whether it is a selected region.
    pub selected: bool,
    /// Goal probability, if requested.
    pub goal: Option<Estimate>,
    /// Discounted return, if requested.
    pub ret: Option<Estimate>,
}

impl CheckTask {
    /// Checks the parameters against the environment and the policy.
    pub fn validate<E: Environment, P: Controller + ?Sized>(&self, env: &E, policy: &P) -> Result<(), TaskError> {
        if !(self.kappa > 0.0 && self.kappa < 1.0) {
            return Err(TaskError::Kappa(self.kappa));
        }
        for (name, e) in [("eps", self.eps_goal), ("eps_return", self.eps_return)] {
            if !(e > 0.0 && e.is_finite()) {
                return Err(TaskError::Eps(name, e));
            }
        }
        if let Some((lo, hi)) = self.clamp_return {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(TaskError::Clamp(lo, hi));
            }
        }
        if let Some(&r) = self.regions.iter().find(|&&r| r >= env.n_regions()) {
            return Err(TaskError::Region(r, env.n_regions()));
        }
        if policy.n_inputs() != env.obs_len() || policy.n_actions() != env.n_actions() {
            return Err(TaskError::Shape {
                got_in: policy.n_inputs(),
                got_out: policy.n_actions(),
                want_in: env.obs_len(),
                want_out: env.n_actions(),
            });
        }
        Ok(())
    }

    /// How far a result read back may lie outside its bounds (or a goal probability outside
    /// [0, 1]) and still count as rounding: see [`Self::accepts`].
    pub const READ_BACK_TOLERANCE: f64 = 1e-6;

    /// Whether `results`, read back from a file, can be this task's answer: one result per
    /// task region, in order, with an estimate for exactly the task's properties, each finite
    /// with `lo ≤ value ≤ hi`, goal probabilities in [0, 1]. The error says what is wrong.
    ///
    /// Both tests allow [`Self::READ_BACK_TOLERANCE`]: backward induction over long chains sums
    /// many products in f64, and a certain goal can come out as 1 + 1.2e-9 (seen on Racetrack
    /// A2C policies), which is a rounded 1, not an impossible result.
    pub fn accepts(&self, results: &[RegionResult]) -> Result<(), String> {
        if results.len() != self.regions.len() {
            return Err(format!("{} region results for a task of {} regions", results.len(), self.regions.len()));
        }
        let tol = Self::READ_BACK_TOLERANCE;
        for (r, &want) in results.iter().zip(&self.regions) {
            if r.region != want {
                return Err(format!("region {} where the task has region {want}", r.region));
            }
            for (p, e) in [(Property::Goal, &r.goal), (Property::Return, &r.ret)] {
                match (self.properties.contains(&p), e) {
                    (true, None) => return Err(format!("region {want} has no {} estimate", p.as_str())),
                    (false, Some(_)) => {
                        return Err(format!("region {want} has a {} estimate the task did not ask for", p.as_str()))
                    }
                    (true, Some(e)) => {
                        let ordered = e.lo <= e.value + tol && e.value <= e.hi + tol;
                        let in_range = p != Property::Goal || (-tol..=1.0 + tol).contains(&e.value);
                        if !(e.value.is_finite() && e.lo.is_finite() && e.hi.is_finite() && ordered && in_range) {
                            return Err(format!(
                                "region {want}: {} estimate {} in [{}, {}] is not a possible result",
                                p.as_str(),
                                e.value,
                                e.lo,
                                e.hi
                            ));
                        }
                    }
                    (false, None) => {}
                }
            }
        }
        Ok(())
    }

    /// Refuses a statistical task whose worst case (every region needs the most runs its
    /// rules allow, every run lasts T steps) exceeds `max_steps` simulated steps.
    pub fn check_work<E: Environment>(&self, env: &E, max_steps: f64) -> Result<(), TaskError> {
        if self.method == Method::Exact {
            return Ok(());
        }
        let bounds = self.return_interval(env);
        let runs = self.properties.iter().map(|&p| self.rule(p, bounds).max_runs()).max().unwrap_or(0);
        let steps = self.regions.len() as f64 * runs as f64 * self.horizon as f64;
        if steps > max_steps {
            return Err(TaskError::TooMuchWork {
                steps,
                regions: self.regions.len(),
                runs,
                horizon: self.horizon,
                limit: max_steps,
            });
        }
        Ok(())
    }

    /// κ as used per region.
    pub fn kappa_per_region(&self) -> f64 {
        if self.simultaneous {
            self.kappa / self.regions.len().max(1) as f64
        } else {
            self.kappa
        }
    }

    /// The stopping rule of `property` for an environment with return bounds `bounds`.
    pub fn rule(&self, property: Property, bounds: (f64, f64)) -> Rule {
        let k = self.kappa_per_region();
        match property {
            Property::Goal => Rule::new(self.method, property, self.eps_goal, k, 0.0, 1.0),
            Property::Return => {
                let m = if self.method == Method::ClopperPearson { Method::Bernstein } else { self.method };
                Rule::new(m, property, self.eps_return, k, bounds.0, bounds.1)
            }
        }
    }

    /// The guarantee of each requested property, in words.
    pub fn guarantees<E: Environment>(&self, env: &E) -> Vec<(Property, String)> {
        let bounds = self.return_interval(env);
        let over = self.simultaneous.then_some(self.regions.len());
        self.properties
            .iter()
            .map(|&p| {
                let text = if self.method == Method::Exact {
                    "exact (backward induction on the induced Markov chain, T-step bounded)".to_string()
                } else {
                    self.rule(p, bounds).guarantee(over)
                };
                (p, text)
            })
            .collect()
    }
}

/// Statistical check: simulates every requested region until each property's rule stops.
/// Regions run in parallel on the current rayon pool; results are in task order and do not
/// depend on the number of threads. `on_region` is called as regions finish.
pub fn check_statistical<E: Environment, P: Controller + ?Sized>(
    env: &E,
    policy: &P,
    task: &CheckTask,
    on_region: &(dyn Fn() + Sync),
) -> Result<Vec<RegionResult>, TaskError> {
    check_statistical_until(env, policy, task, on_region, &Arc::new(AtomicBool::new(false)))
}

/// [`check_statistical`] that ends with [`TaskError::Interrupted`] soon after `stop` is set
/// (from another thread); unstopped, its results are those of [`check_statistical`].
pub fn check_statistical_until<E: Environment, P: Controller + ?Sized>(
    env: &E,
    policy: &P,
    task: &CheckTask,
    on_region: &(dyn Fn() + Sync),
    stop: &Arc<AtomicBool>,
) -> Result<Vec<RegionResult>, TaskError> {
    task.validate(env, policy)?;
    let bounds = task.return_interval(env);
    let results: Option<Vec<RegionResult>> = task
        .regions
        .par_iter()
        .map_init(
            || SimBuffers::stopped_by(Arc::clone(stop)),
            |buf, &region| {
                let r = check_region(env, policy, task, region, bounds, buf);
                on_region();
                r
            },
        )
        .collect();
    match results {
        Some(r) if !stop.load(Ordering::Relaxed) => Ok(r),
        _ => Err(TaskError::Interrupted),
    }
}

fn check_region<E: Environment, P: Controller + ?Sized>(
    env: &E,
    policy: &P,
    task: &CheckTask,
    region: usize,
    bounds: (f64, f64),
    buf: &mut SimBuffers,
) -> Option<RegionResult> {
    let rules: Vec<(Property, Rule)> = task.properties.iter().map(|&p| (p, task.rule(p, bounds))).collect();
    let mut accs: Vec<Acc> = rules.iter().map(|(_, r)| Acc::for_rule(r)).collect();
    let mut done: Vec<Option<Estimate>> = vec![None; rules.len()];
    let mut n = 0u64;
    let mut outcomes: Vec<RunOutcome> = Vec::new();
    while done.iter().any(Option::is_none) {
        let target = rules
            .iter()
            .zip(&done)
            .filter(|(_, d)| d.is_none())
            .map(|((_, r), _)| r.next_look(n))
            .min()
            .expect("an open rule");
        let mut from = n;
        while from < target {
            let to = target.min(from + RUNS_PER_CHUNK);
            simulate(env, policy, region, task.seed, task.horizon, task.gamma, from, to, buf, &mut outcomes);
            if buf.stopped() {
                return None;
            }
            for (k, (p, _)) in rules.iter().enumerate() {
                if done[k].is_some() {
                    continue;
                }
                for o in &outcomes {
                    accs[k].push(match p {
                        Property::Goal => o.goal as u8 as f64,
                        Property::Return => match task.clamp_return {
                            Some((lo, hi)) => o.ret.clamp(lo, hi),
                            None => o.ret,
                        },
                    });
                }
            }
            from = to;
        }
        for (k, (_, rule)) in rules.iter().enumerate() {
            if done[k].is_some() {
                continue;
            }
            if rule.next_look(n) == target {
                done[k] = rule.check(&mut accs[k]);
            }
        }
        n = target;
    }
    let mut goal = None;
    let mut ret = None;
    for ((p, _), d) in rules.iter().zip(done) {
        match p {
            Property::Goal => goal = d,
            Property::Return => ret = d,
        }
    }
    let cell = env.region_cells()[region];
    Some(RegionResult { region, cell, selected: env.selected()[region], goal, ret })
}

/// Size of an explored chain.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChainSize {
    /// Reachable states (within T−1 steps).
    pub states: usize,
    /// Transitions.
    pub transitions: usize,
}

/// Exact check: builds the induced chain once and solves it (at most
/// [`DEFAULT_MAX_STATES`] states; see [`check_exact_within`]).
pub fn check_exact<E: FiniteEnvironment, P: Controller + ?Sized>(
    env: &E,
    policy: &P,
    task: &CheckTask,
) -> Result<(Vec<RegionResult>, ChainSize), TaskError> {
    check_exact_within(env, policy, task, DEFAULT_MAX_STATES, DEFAULT_MAX_STEPS)
}

/// Exact check over a chain of at most `max_states` states (else [`TaskError::ChainTooLarge`],
/// found while exploring, so memory stays bounded) whose backward induction takes at most
/// `max_steps` state updates (states × T; else [`TaskError::ExactTooLong`]).
pub fn check_exact_within<E: FiniteEnvironment, P: Controller + ?Sized>(
    env: &E,
    policy: &P,
    task: &CheckTask,
    max_states: usize,
    max_steps: f64,
) -> Result<(Vec<RegionResult>, ChainSize), TaskError> {
    task.validate(env, policy)?;
    let chain =
        build_chain_within(env, policy, task.horizon, max_states).map_err(|e| TaskError::ChainTooLarge(e.limit))?;
    let work = chain.states.len() as f64 * task.horizon as f64;
    if work > max_steps {
        return Err(TaskError::ExactTooLong {
            states: chain.states.len(),
            horizon: task.horizon,
            work,
            limit: max_steps,
        });
    }
    let results = crate::exact::point_results(env, task, &solve_regions(&chain, task.horizon, task.gamma));
    Ok((results, ChainSize { states: chain.states.len(), transitions: chain.edges.len() }))
}

/// Mean and (population) variance of one property over results, and the mean over the
/// selected ones.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Mean over all checked regions.
    #[serde(deserialize_with = "crate::f64_or_null")]
    pub mean: f64,
    /// Variance over all checked regions.
    #[serde(deserialize_with = "crate::f64_or_null")]
    pub variance: f64,
    /// Mean over the selected regions (NaN if none; `null` in JSON).
    #[serde(deserialize_with = "crate::f64_or_null")]
    pub mean_selected: f64,
    /// Number of regions.
    pub regions: usize,
    /// Number of selected regions.
    pub selected: usize,
    /// Total runs simulated for this property.
    pub runs: u64,
}

/// Summarises one property.
pub fn summarize(results: &[RegionResult], property: Property) -> Option<Summary> {
    let vals: Vec<(f64, bool, u64)> = results
        .iter()
        .filter_map(|r| {
            let e = match property {
                Property::Goal => r.goal.as_ref(),
                Property::Return => r.ret.as_ref(),
            }?;
            Some((e.value, r.selected, e.runs))
        })
        .collect();
    if vals.is_empty() {
        return None;
    }
    let n = vals.len() as f64;
    let mean = vals.iter().map(|v| v.0).sum::<f64>() / n;
    let variance = vals.iter().map(|v| (v.0 - mean).powi(2)).sum::<f64>() / n;
    let sel: Vec<f64> = vals.iter().filter(|v| v.1).map(|v| v.0).collect();
    let mean_selected = if sel.is_empty() { f64::NAN } else { sel.iter().sum::<f64>() / sel.len() as f64 };
    Some(Summary {
        mean,
        variance,
        mean_selected,
        regions: vals.len(),
        selected: sel.len(),
        runs: vals.iter().map(|v| v.2).sum(),
    })
}
