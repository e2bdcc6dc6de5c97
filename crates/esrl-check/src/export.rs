//! Writing the induced chain for independent model checkers: Storm's explicit DRN format and
//! PRISM's explicit files (`.tra`, `.lab`, `.sta`, `.srew`).
//!
//! Layout: chain states `0..n`, then two absorbing states `n` (goal) and `n+1` (crash).
//! Labels: `init` on every region's start state, `start_<x>_<y>` on the start state of the
//! region at cell (x, y), `goal`, `crash`. The reward model `reward` gives each state its
//! expected step reward, so `R=? [ C<=T ]` is the expected undiscounted reward of T steps
//! and `P=? [ F<=T "goal" ]` the goal probability. States never expanded (first reached at
//! step T) get a self-loop: they cannot influence any property bounded by T.

use crate::exact::{Chain, Target};
use esrl_env::FiniteEnvironment;
use std::fmt::Write;

fn target_index(t: Target, n: usize) -> usize {
    match t {
        Target::State(j) => j as usize,
        Target::Goal => n,
        Target::Crash => n + 1,
    }
}

/// Per state: its labels.
fn labels<E: FiniteEnvironment>(env: &E, chain: &Chain<E::State>) -> Vec<Vec<String>> {
    let n = chain.states.len();
    let mut l = vec![Vec::new(); n + 2];
    for (region, dist) in chain.starts.iter().enumerate() {
        let (x, y) = env.region_cells()[region];
        for &(_, i) in dist {
            if !l[i as usize].iter().any(|s| s == "init") {
                l[i as usize].push("init".into());
            }
            if dist.len() == 1 {
                l[i as usize].push(format!("start_{x}_{y}"));
            }
        }
    }
    l[n].push("goal".into());
    l[n + 1].push("crash".into());
    l
}

/// Rows of the full transition matrix: (probability, successor) per state, absorbing states
/// and unexpanded states as self-loops.
fn rows<S>(chain: &Chain<S>) -> Vec<Vec<(f64, usize)>> {
    let n = chain.states.len();
    let mut out = Vec::with_capacity(n + 2);
    for i in 0..n {
        let e = chain.out(i);
        if e.is_empty() {
            out.push(vec![(1.0, i)]);
        } else {
            let mut r: Vec<(f64, usize)> = Vec::new();
            for edge in e {
                let t = target_index(edge.target, n);
                match r.iter_mut().find(|(_, j)| *j == t) {
                    Some(x) => x.0 += edge.prob,
                    None => r.push((edge.prob, t)),
                }
            }
            r.sort_by_key(|&(_, j)| j);
            out.push(r);
        }
    }
    out.push(vec![(1.0, n)]);
    out.push(vec![(1.0, n + 1)]);
    out
}

fn state_rewards<S>(chain: &Chain<S>) -> Vec<f64> {
    let n = chain.states.len();
    let mut r: Vec<f64> = (0..n).map(|i| chain.out(i).iter().map(|e| e.prob * e.reward as f64).sum()).collect();
    r.extend([0.0, 0.0]);
    r
}

/// The chain in Storm's DRN format.
pub fn to_drn<E: FiniteEnvironment>(env: &E, chain: &Chain<E::State>, header: &str) -> String {
    let n = chain.states.len();
    let (labels, rows, rew) = (labels(env, chain), rows(chain), state_rewards(chain));
    let mut s = String::with_capacity(64 * (n + 2));
    for line in header.lines() {
        let _ = writeln!(s, "// {line}");
    }
    let _ = writeln!(
        s,
        "@type: DTMC\n@parameters\n\n@reward_models\nreward\n@nr_states\n{}\n@nr_choices\n{}\n@model",
        n + 2,
        n + 2
    );
    for i in 0..n + 2 {
        let _ = write!(s, "state {i} [{}]", rew[i]);
        for l in &labels[i] {
            let _ = write!(s, " {l}");
        }
        s.push_str("\n\taction 0\n");
        for &(p, j) in &rows[i] {
            let _ = writeln!(s, "\t\t{j} : {p}");
        }
    }
    s
}

/// PRISM explicit files: (`.tra`, `.lab`, `.sta`, `.srew`) contents.
pub fn to_prism<E: FiniteEnvironment>(env: &E, chain: &Chain<E::State>) -> [String; 4] {
    let n = chain.states.len();
    let (labels, rows, rew) = (labels(env, chain), rows(chain), state_rewards(chain));
    let n_trans: usize = rows.iter().map(Vec::len).sum();
    let mut tra = format!("{} {}\n", n + 2, n_trans);
    for (i, r) in rows.iter().enumerate() {
        for &(p, j) in r {
            let _ = writeln!(tra, "{i} {j} {p}");
        }
    }
    // Label names: index 0 = init, 1 = deadlock (PRISM convention), then goal, crash, starts.
    let mut names: Vec<String> = vec!["init".into(), "deadlock".into(), "goal".into(), "crash".into()];
    for l in labels.iter().flatten() {
        if !names.contains(l) {
            names.push(l.clone());
        }
    }
    let mut lab = names.iter().enumerate().map(|(k, l)| format!("{k}=\"{l}\"")).collect::<Vec<_>>().join(" ");
    lab.push('\n');
    for (i, ls) in labels.iter().enumerate() {
        if ls.is_empty() {
            continue;
        }
        let mut ids: Vec<usize> = ls.iter().map(|l| names.iter().position(|m| m == l).expect("named")).collect();
        ids.sort();
        let _ = writeln!(lab, "{i}: {}", ids.iter().map(|k| k.to_string()).collect::<Vec<_>>().join(" "));
    }
    let mut vars = env.state_var_names();
    vars.push("outcome");
    let mut sta = format!("({})\n", vars.join(","));
    let width = vars.len() - 1;
    for (i, st) in chain.states.iter().enumerate() {
        let v = env.state_values(st);
        let _ = writeln!(sta, "{i}:({},0)", v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(","));
    }
    let zeros = vec!["0"; width].join(",");
    let _ = writeln!(sta, "{}:({zeros},1)", n);
    let _ = writeln!(sta, "{}:({zeros},2)", n + 1);
    let nonzero: Vec<(usize, f64)> = rew.iter().copied().enumerate().filter(|&(_, r)| r != 0.0).collect();
    let mut srew = format!("{} {}\n", n + 2, nonzero.len());
    for (i, r) in nonzero {
        let _ = writeln!(srew, "{i} {r}");
    }
    [tra, lab, sta, srew]
}
