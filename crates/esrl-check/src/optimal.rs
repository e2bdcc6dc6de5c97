//! The optimum of a finite environment over all policies: the MDP of every state reachable
//! within the step limit under any actions, solved by finite-horizon value iteration.
//!
//! The MDP is explored breadth-first from every region's initial states up to depth T−1, as
//! the policy-induced chain is (see [`crate::exact`]), but with every action's outcomes. Two
//! optima are computed per state by backward induction over the remaining step budget
//! k = 1..T, each with its own maximising (time-dependent) policy:
//!
//! `goal_k(s) = max_a Σ p·([goal] + [running]·goal_{k−1}(s'))`, the maximal probability of
//! reaching the goal within k steps, and
//! `ret_k(s) = max_a Σ p·(r + [running]·γ·ret_{k−1}(s'))`, the maximal expected discounted
//! return of k steps.
//!
//! Both are what the exact check computes for one policy, maximised over the action at every
//! state and step, so a policy's exact values never exceed them. [`to_drn`] writes the MDP
//! for Storm with its nondeterministic choices (`Pmax=? [F<=T "goal"]`).

use crate::exact::{backup, point_results, Edge, ExactValues, Target, TooManyStates};
use esrl_env::{FiniteEnvironment, Outcome, Status};
use std::collections::HashMap;
use std::fmt::Write;

/// The MDP over the states reachable within the step limit under any actions.
#[derive(Clone, Debug)]
pub struct Mdp<S> {
    /// The states, in discovery order (start states first).
    pub states: Vec<S>,
    /// Number of actions; an expanded state has one choice per action, in action order.
    pub n_actions: usize,
    /// Edges of state `i`'s action `a`: `edges[row[c]..row[c + 1]]` with
    /// `c = i·n_actions + a`, for the first `expanded` states (the others have no choices).
    pub row: Vec<usize>,
    /// All edges.
    pub edges: Vec<Edge>,
    /// Per region: its initial distribution over MDP states.
    pub starts: Vec<Vec<(f64, u32)>>,
    /// Number of states that were expanded (first reached before step T).
    pub expanded: usize,
}

impl<S> Mdp<S> {
    /// Edges of action `a` in state `i` (empty for states never expanded).
    pub fn out(&self, i: usize, a: usize) -> &[Edge] {
        if i < self.expanded {
            let c = i * self.n_actions + a;
            &self.edges[self.row[c]..self.row[c + 1]]
        } else {
            &[]
        }
    }
}

/// Builds the MDP of `env` from the initial states of `regions` (the others get empty
/// start distributions), giving up as soon as it would hold more than `max_states` states.
pub fn build_mdp_within<E: FiniteEnvironment>(
    env: &E,
    regions: &[usize],
    horizon: usize,
    max_states: usize,
) -> Result<Mdp<E::State>, TooManyStates> {
    let mut index: HashMap<E::State, u32> = HashMap::new();
    let mut states: Vec<E::State> = Vec::new();
    let starts = crate::exact::start_distributions(env, regions, &mut index, &mut states);
    let n_actions = env.n_actions();
    // States are discovered layer by layer and expanded in index order, so a state's choices
    // start at row[i·n_actions].
    let mut row = vec![0usize];
    let mut edges: Vec<Edge> = Vec::new();
    let mut outcomes: Vec<Outcome<E::State>> = Vec::new();
    let mut expanded = 0usize;
    let mut layer_end = states.len();
    for _depth in 0..horizon {
        if expanded == layer_end {
            break;
        }
        for id in expanded..layer_end {
            let s = states[id];
            for a in 0..n_actions {
                env.transitions(&s, a, &mut outcomes);
                let first = edges.len();
                for o in &outcomes {
                    let target = match o.status {
                        Status::Goal => Target::Goal,
                        Status::Crash => Target::Crash,
                        Status::Running => Target::State(*index.entry(o.state).or_insert_with(|| {
                            states.push(o.state);
                            (states.len() - 1) as u32
                        })),
                    };
                    match edges[first..].iter_mut().find(|e| e.target == target && e.reward == o.reward) {
                        Some(e) => e.prob += o.prob,
                        None => edges.push(Edge { prob: o.prob, target, reward: o.reward }),
                    }
                }
                row.push(edges.len());
            }
            if states.len() > max_states {
                return Err(TooManyStates { limit: max_states });
            }
        }
        expanded = layer_end;
        layer_end = states.len();
    }
    Ok(Mdp { states, n_actions, row, edges, starts, expanded })
}

/// The optimal goal probability and the optimal expected discounted return within `horizon`
/// steps, per MDP state (each maximised on its own).
pub fn solve_states<S>(mdp: &Mdp<S>, horizon: usize, gamma: f64) -> (Vec<f64>, Vec<f64>) {
    let n = mdp.states.len();
    let (mut goal, mut ret) = (vec![0.0; n], vec![0.0; n]);
    let (mut goal_next, mut ret_next) = (vec![0.0; n], vec![0.0; n]);
    for _k in 1..=horizon {
        for i in 0..mdp.expanded {
            let (mut best_g, mut best_r) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
            for a in 0..mdp.n_actions {
                let (g, r) = backup(mdp.out(i, a), &goal, &ret, gamma);
                best_g = best_g.max(g);
                best_r = best_r.max(r);
            }
            goal_next[i] = best_g;
            ret_next[i] = best_r;
        }
        std::mem::swap(&mut goal, &mut goal_next);
        std::mem::swap(&mut ret, &mut ret_next);
    }
    (goal, ret)
}

/// The optima per region (averaged over each region's initial distribution: the optimal
/// policy sees which initial state it is in).
pub fn solve_regions<S>(mdp: &Mdp<S>, horizon: usize, gamma: f64) -> Vec<ExactValues> {
    let (goal, ret) = solve_states(mdp, horizon, gamma);
    mdp.starts
        .iter()
        .map(|dist| ExactValues {
            goal: dist.iter().map(|&(p, i)| p * goal[i as usize]).sum(),
            ret: dist.iter().map(|&(p, i)| p * ret[i as usize]).sum(),
        })
        .collect()
}

/// The MDP in Storm's DRN format, with one choice per action (`action <a>`, its expected
/// step reward in brackets) and the labels of the chain export: `init`, `start_<x>_<y>`,
/// `goal`, `crash`. States `n` and `n+1` are the absorbing goal and crash; unexpanded states
/// get one self-loop choice (they cannot influence a property bounded by T).
pub fn to_drn<E: FiniteEnvironment>(env: &E, mdp: &Mdp<E::State>, header: &str) -> String {
    let n = mdp.states.len();
    let target = |t: Target| match t {
        Target::State(j) => j as usize,
        Target::Goal => n,
        Target::Crash => n + 1,
    };
    let mut labels = vec![Vec::new(); n + 2];
    for (region, dist) in mdp.starts.iter().enumerate() {
        let (x, y) = env.region_cells()[region];
        for &(_, i) in dist {
            if !labels[i as usize].iter().any(|s: &String| s == "init") {
                labels[i as usize].push("init".to_string());
            }
            if dist.len() == 1 {
                labels[i as usize].push(format!("start_{x}_{y}"));
            }
        }
    }
    labels[n].push("goal".into());
    labels[n + 1].push("crash".into());
    let choices = mdp.expanded * mdp.n_actions + (n - mdp.expanded) + 2;
    let mut s = String::with_capacity(48 * (mdp.edges.len() + n));
    for line in header.lines() {
        let _ = writeln!(s, "// {line}");
    }
    let _ = writeln!(
        s,
        "@type: MDP\n@parameters\n\n@reward_models\nreward\n@nr_states\n{}\n@nr_choices\n{choices}\n@model",
        n + 2
    );
    let mut merged: Vec<(usize, f64)> = Vec::new();
    for (i, state_labels) in labels.iter().enumerate() {
        let _ = write!(s, "state {i}");
        for l in state_labels {
            let _ = write!(s, " {l}");
        }
        s.push('\n');
        if i >= mdp.expanded {
            let _ = writeln!(s, "\taction 0 [0]\n\t\t{i} : 1");
            continue;
        }
        for a in 0..mdp.n_actions {
            let out = mdp.out(i, a);
            let reward: f64 = out.iter().map(|e| e.prob * e.reward as f64).sum();
            merged.clear();
            for e in out {
                let t = target(e.target);
                match merged.iter_mut().find(|(j, _)| *j == t) {
                    Some(m) => m.1 += e.prob,
                    None => merged.push((t, e.prob)),
                }
            }
            merged.sort_by_key(|&(j, _)| j);
            let _ = writeln!(s, "\taction {a} [{reward}]");
            for &(j, p) in &merged {
                let _ = writeln!(s, "\t\t{j} : {p}");
            }
        }
    }
    s
}

/// The optimum per region, the MDP's size, and the MDP.
pub type Optimum<S> = (Vec<crate::RegionResult>, crate::ChainSize, Mdp<S>);

/// The optimum per region of `task` (its regions and properties, T and γ; its method is not
/// read): the MDP reachable from those regions, of at most `max_states` states, value
/// iteration of at most `max_steps` choice updates. Results carry the optimum as a point (lo = value = hi, 0 runs), in the
/// schema of a check's, with the MDP's size.
pub fn optimal_within<E: FiniteEnvironment>(
    env: &E,
    task: &crate::CheckTask,
    max_states: usize,
    max_steps: f64,
) -> Result<Optimum<E::State>, crate::TaskError> {
    use crate::TaskError;
    if let Some(&r) = task.regions.iter().find(|&&r| r >= env.n_regions()) {
        return Err(TaskError::Region(r, env.n_regions()));
    }
    let mdp = build_mdp_within(env, &task.regions, task.horizon, max_states)
        .map_err(|e| TaskError::ChainTooLarge(e.limit))?;
    let work = (mdp.expanded * mdp.n_actions) as f64 * task.horizon as f64;
    if work > max_steps {
        return Err(TaskError::ExactTooLong {
            states: mdp.states.len(),
            horizon: task.horizon,
            work,
            limit: max_steps,
        });
    }
    let results = point_results(env, task, &solve_regions(&mdp, task.horizon, task.gamma));
    let size = crate::ChainSize { states: mdp.states.len(), transitions: mdp.edges.len() };
    Ok((results, size, mdp))
}
