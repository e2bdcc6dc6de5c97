//! Exact analysis of the policy-induced Markov chain of a finite environment.
//!
//! The chain is explored breadth-first from every region's initial states, up to depth T−1
//! (a state first reached after T steps can never act within the step limit). The network is
//! evaluated once per reachable state, a whole BFS layer per batch. Goal probability and
//! expected discounted return within T steps are then exact by backward induction over the
//! remaining step budget k = 1..T:
//!
//! `goal_k(s) = Σ p·[goal] + Σ p·goal_{k−1}(s')` over running successors, and
//! `ret_k(s) = Σ p·(r + γ·ret_{k−1}(s'))` (terminal successors contribute r only).

use crate::Controller;
use esrl_env::{FiniteEnvironment, Outcome, Status};
use esrl_nn::Workspace;
use std::collections::HashMap;

/// Target of a chain edge: a chain state, or one of the two absorbing outcomes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Target {
    /// Index of a chain state.
    State(u32),
    /// The goal (absorbing, won).
    Goal,
    /// A crash (absorbing, lost).
    Crash,
}

/// One transition of the chain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Edge {
    /// Probability.
    pub prob: f64,
    /// Successor.
    pub target: Target,
    /// Reward of the step.
    pub reward: f32,
}

/// The policy-induced chain over the states reachable within the step limit.
#[derive(Clone, Debug)]
pub struct Chain<S> {
    /// The states, in discovery order (start states first).
    pub states: Vec<S>,
    /// Edges of state `i` are `edges[row[i]..row[i + 1]]` (empty for states never expanded).
    pub row: Vec<usize>,
    /// All edges.
    pub edges: Vec<Edge>,
    /// Per region: its initial distribution over chain states.
    pub starts: Vec<Vec<(f64, u32)>>,
    /// Number of states that were expanded (first reached before step T).
    pub expanded: usize,
}

impl<S> Chain<S> {
    /// Edges out of state `i`.
    pub fn out(&self, i: usize) -> &[Edge] {
        if i + 1 < self.row.len() {
            &self.edges[self.row[i]..self.row[i + 1]]
        } else {
            &[]
        }
    }
}

/// Builds the chain of `policy` on `env` from every region's initial states, with no limit on
/// its size (see [`build_chain_within`]).
pub fn build_chain<E: FiniteEnvironment, P: Controller + ?Sized>(
    env: &E,
    policy: &P,
    horizon: usize,
) -> Chain<E::State> {
    build_chain_within(env, policy, horizon, usize::MAX).expect("no state limit")
}

/// The chain was about to hold more than the allowed number of states.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TooManyStates {
    /// The limit that was reached.
    pub limit: usize,
}

/// Per region, its initial distribution over state indices (empty for regions not in
/// `regions`), adding the initial states to `states` and `index` in discovery order.
pub(crate) fn start_distributions<E: FiniteEnvironment>(
    env: &E,
    regions: &[usize],
    index: &mut HashMap<E::State, u32>,
    states: &mut Vec<E::State>,
) -> Vec<Vec<(f64, u32)>> {
    let mut starts = vec![Vec::new(); env.n_regions()];
    for &region in regions {
        for (p, s) in env.initial_states(region) {
            let id = *index.entry(s).or_insert_with(|| {
                states.push(s);
                (states.len() - 1) as u32
            });
            starts[region].push((p, id));
        }
    }
    starts
}

/// Builds the chain of `policy` on `env` from every region's initial states, giving up (with
/// memory still bounded) as soon as it would hold more than `max_states` states.
pub fn build_chain_within<E: FiniteEnvironment, P: Controller + ?Sized>(
    env: &E,
    policy: &P,
    horizon: usize,
    max_states: usize,
) -> Result<Chain<E::State>, TooManyStates> {
    let mut index: HashMap<E::State, u32> = HashMap::new();
    let mut states: Vec<E::State> = Vec::new();
    let all: Vec<usize> = (0..env.n_regions()).collect();
    let starts = start_distributions(env, &all, &mut index, &mut states);
    // Edges are produced per state in index order; states are expanded layer by layer.
    let mut edges_of: Vec<Vec<Edge>> = Vec::new();
    let mut layer: Vec<u32> = (0..states.len() as u32).collect();
    let (n_in, n_act) = (env.obs_len(), env.n_actions());
    let mut ws = Workspace::default();
    let mut obs = Vec::new();
    let mut outcomes: Vec<Outcome<E::State>> = Vec::new();
    let mut probs = vec![0f32; n_act];
    let mut layer_probs = Vec::new();
    for _depth in 0..horizon {
        if layer.is_empty() {
            break;
        }
        obs.resize(layer.len() * n_in, 0.0);
        for (k, &id) in layer.iter().enumerate() {
            env.observe(&states[id as usize], &mut obs[k * n_in..(k + 1) * n_in]);
        }
        policy.probs_batch(&obs, layer.len(), &mut ws, &mut layer_probs);
        let mut next_layer = Vec::new();
        for (k, &id) in layer.iter().enumerate() {
            probs.copy_from_slice(&layer_probs[k * n_act..(k + 1) * n_act]);
            let s = states[id as usize];
            let mut merged: Vec<Edge> = Vec::new();
            for (a, &pa) in probs.iter().enumerate() {
                if pa <= 0.0 {
                    continue;
                }
                env.transitions(&s, a, &mut outcomes);
                for o in &outcomes {
                    let target = match o.status {
                        Status::Goal => Target::Goal,
                        Status::Crash => Target::Crash,
                        Status::Running => Target::State(*index.entry(o.state).or_insert_with(|| {
                            states.push(o.state);
                            next_layer.push((states.len() - 1) as u32);
                            (states.len() - 1) as u32
                        })),
                    };
                    let p = pa as f64 * o.prob;
                    match merged.iter_mut().find(|e| e.target == target && e.reward == o.reward) {
                        Some(e) => e.prob += p,
                        None => merged.push(Edge { prob: p, target, reward: o.reward }),
                    }
                }
            }
            if edges_of.len() <= id as usize {
                edges_of.resize(id as usize + 1, Vec::new());
            }
            edges_of[id as usize] = merged;
        }
        if states.len() > max_states {
            return Err(TooManyStates { limit: max_states });
        }
        layer = next_layer;
    }
    let expanded = edges_of.len();
    let mut row = Vec::with_capacity(states.len() + 1);
    let mut edges = Vec::new();
    for i in 0..states.len() {
        row.push(edges.len());
        if let Some(e) = edges_of.get(i) {
            edges.extend_from_slice(e);
        }
    }
    row.push(edges.len());
    Ok(Chain { states, row, edges, starts, expanded })
}

/// Exact values of one region.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExactValues {
    /// Goal probability within T steps.
    pub goal: f64,
    /// Expected discounted return within T steps.
    pub ret: f64,
}

/// One step of backward induction over `edges`: the goal probability and the expected
/// discounted return with one more step to go, given both per state with one step fewer.
pub(crate) fn backup(edges: &[Edge], goal: &[f64], ret: &[f64], gamma: f64) -> (f64, f64) {
    let (mut g, mut r) = (0.0, 0.0);
    for e in edges {
        match e.target {
            Target::Goal => {
                g += e.prob;
                r += e.prob * e.reward as f64;
            }
            Target::Crash => r += e.prob * e.reward as f64,
            Target::State(j) => {
                g += e.prob * goal[j as usize];
                r += e.prob * (e.reward as f64 + gamma * ret[j as usize]);
            }
        }
    }
    (g, r)
}

/// The results of an exact analysis per region of `task`: each value a point (lo = value =
/// hi, 0 runs).
pub(crate) fn point_results<E: FiniteEnvironment>(
    env: &E,
    task: &crate::CheckTask,
    values: &[ExactValues],
) -> Vec<crate::RegionResult> {
    use crate::{Estimate, Property};
    let point = |v: f64| Estimate { value: v, lo: v, hi: v, runs: 0 };
    task.regions
        .iter()
        .map(|&region| crate::RegionResult {
            region,
            cell: env.region_cells()[region],
            selected: env.selected()[region],
            goal: task.properties.contains(&Property::Goal).then(|| point(values[region].goal)),
            ret: task.properties.contains(&Property::Return).then(|| point(values[region].ret)),
        })
        .collect()
}

/// Goal probability and expected discounted return within `horizon` steps, per chain state.
pub fn solve_states<S>(chain: &Chain<S>, horizon: usize, gamma: f64) -> (Vec<f64>, Vec<f64>) {
    let n = chain.states.len();
    let (mut goal, mut ret) = (vec![0.0; n], vec![0.0; n]);
    let (mut goal_next, mut ret_next) = (vec![0.0; n], vec![0.0; n]);
    for _k in 1..=horizon {
        for i in 0..n {
            (goal_next[i], ret_next[i]) = backup(chain.out(i), &goal, &ret, gamma);
        }
        std::mem::swap(&mut goal, &mut goal_next);
        std::mem::swap(&mut ret, &mut ret_next);
    }
    (goal, ret)
}

/// Exact values per region (averaged over each region's initial distribution).
pub fn solve_regions<S>(chain: &Chain<S>, horizon: usize, gamma: f64) -> Vec<ExactValues> {
    let (goal, ret) = solve_states(chain, horizon, gamma);
    chain
        .starts
        .iter()
        .map(|dist| ExactValues {
            goal: dist.iter().map(|&(p, i)| p * goal[i as usize]).sum(),
            ret: dist.iter().map(|&(p, i)| p * ret[i as usize]).sum(),
        })
        .collect()
}
