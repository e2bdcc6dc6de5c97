//! The checker against hand-computed chains and against its own exact analysis: intervals
//! must contain the exact value at the promised rate, results must not depend on threads.

use esrl_check::exact::build_chain;
use esrl_check::{check_exact, check_statistical, CheckTask, Method, Property, RegionResult};
use esrl_env::racetrack::parse_track;
use esrl_env::{Environment, Racetrack, Rng};
use esrl_nn::{ActionRule, Head, Mlp, MlpSpec, Policy};

/// A policy that always takes `action` (no hidden layer, bias only).
fn constant_policy(action: usize) -> Policy {
    let mut net = Mlp::zeros(MlpSpec { input: 15, hidden: vec![], output: 9, head: Head::Linear });
    let b = net.slots()[0].b;
    net.params[b + action] = 1.0;
    Policy { net, rule: ActionRule::Greedy }
}

fn task(method: Method, horizon: usize, regions: Vec<usize>) -> CheckTask {
    CheckTask {
        properties: vec![Property::Goal, Property::Return],
        regions,
        method,
        eps_goal: 0.05,
        eps_return: 5.0,
        kappa: 0.1,
        simultaneous: false,
        seed: 1,
        horizon,
        gamma: 0.99,
        clamp_return: None,
    }
}

#[test]
fn exact_analysis_matches_a_hand_computed_chain() {
    // Row ". . . g": always accelerate right (action 7 = (0, +1)), noise p.
    // From (0,0) at rest: success -> (0,1) v=(0,1); failure: stay, -5.
    // From (0,1,0,1): success -> v=(0,2), path (0,2),(0,3): goal; failure -> (0,2,0,1).
    // From (0,2,0,1): either outcome reaches (0,3): goal.
    let p: f64 = 0.5;
    let g: f64 = 0.99;
    let env = Racetrack::new("row", parse_track("row", "dim: 1 4\n...g\n").unwrap(), p).unwrap();
    let policy = constant_policy(7);
    let (res, size) = check_exact(&env, &policy, &task(Method::Exact, 3, vec![0, 1, 2])).unwrap();
    let q = 1.0 - p;
    // T = 3 from (0,0): SS, SF·goal, FSS.
    let goal = q * q + q * p + p * q * q;
    let ret = q * q * 100.0 * g
        + q * p * 100.0 * g * g
        + p * q * q * (-5.0 + 100.0 * g * g)
        + p * q * p * (-5.0)
        + p * p * q * (-5.0 - 5.0 * g)
        + p * p * p * (-5.0 - 5.0 * g - 5.0 * g * g);
    let r0 = &res[0];
    assert!((r0.goal.as_ref().unwrap().value - goal).abs() < 1e-12, "{r0:?}");
    assert!((r0.ret.as_ref().unwrap().value - ret).abs() < 1e-9, "{} vs {ret}", r0.ret.as_ref().unwrap().value);
    // Region (0,2) at rest: success -> v=(0,1), reaches (0,3) in one step: goal (1−p);
    // failure: standstill; within 3 steps the goal is missed only by failing 3 times.
    assert!((res[2].goal.as_ref().unwrap().value - (1.0 - p * p * p)).abs() < 1e-12);
    // States: three start states, (0,1,0,1), (0,2,0,1), (0,2,0,1 from region 1 ...) etc.
    assert!(size.states >= 4 && size.transitions > 0);
}

#[test]
fn stochastic_policy_chain_sums_over_actions() {
    // A zero network with the sampling rule is uniform over the 9 actions.
    let net = Mlp::zeros(MlpSpec { input: 15, hidden: vec![], output: 9, head: Head::Linear });
    let policy = Policy { net, rule: ActionRule::Sample };
    let env = Racetrack::new("row", parse_track("row", "dim: 1 2\n.g\n").unwrap(), 0.0).unwrap();
    let (res, _) = check_exact(&env, &policy, &task(Method::Exact, 1, vec![0])).unwrap();
    // From (0,0): actions with ay = +1 (6, 7, 8) move right: (0,1) is the goal; ax = ±1
    // actions 6 and 8 move diagonally off the one-row grid... the path (0,0)->(±1,1): the
    // first cell after the start is (±1,1), off the grid: crash. So only action 7 wins.
    assert!((res[0].goal.as_ref().unwrap().value - 1.0 / 9.0).abs() < 1e-7);
}

/// A 3x5 map with a goal column and a seeded random stochastic policy: goal probabilities
/// spread between near 0 and near 1 over the regions.
fn tiny_setup() -> (Racetrack, Policy) {
    let env = Racetrack::new("open", parse_track("open", "dim: 3 5\n....g\n....g\n....g\n").unwrap(), 0.3).unwrap();
    let net =
        Mlp::new(MlpSpec { input: 15, hidden: vec![16], output: 9, head: Head::Linear }, &mut Rng::seed_from_u64(42));
    (env, Policy { net, rule: ActionRule::Sample })
}

#[test]
fn every_method_covers_the_exact_value_at_the_promised_rate() {
    let (env, policy) = tiny_setup();
    let regions: Vec<usize> = (0..env.n_regions()).collect();
    let (exact, _) = check_exact(&env, &policy, &task(Method::Exact, 20, regions.clone())).unwrap();
    let spread = exact
        .iter()
        .map(|r| r.goal.as_ref().unwrap().value)
        .fold((1.0f64, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    assert!(spread.1 - spread.0 > 0.2, "the test needs varied probabilities: {spread:?}");
    let seeds = if std::env::var_os("ESRL_SLOW_TESTS").is_some() { 40 } else { 12 };
    for method in [Method::Okamoto, Method::ClopperPearson, Method::Bernstein, Method::Wilson, Method::ChowRobbins] {
        let mut misses = [0usize; 2];
        let mut total = 0usize;
        let mut runs = 0u64;
        for seed in 0..seeds {
            let mut t = task(method, 20, regions.clone());
            t.seed = 1000 + seed;
            let res = check_statistical(&env, &policy, &t, &|| {}).unwrap();
            assert_eq!(t.accepts(&res), Ok(()), "{method:?}: a real answer is accepted");
            for (r, e) in res.iter().zip(&exact) {
                total += 1;
                for (k, (est, ex)) in [(&r.goal, &e.goal), (&r.ret, &e.ret)].into_iter().enumerate() {
                    let (est, ex) = (est.as_ref().unwrap(), ex.as_ref().unwrap().value);
                    runs += est.runs;
                    if ex < est.lo - 1e-9 || ex > est.hi + 1e-9 {
                        misses[k] += 1;
                    }
                    if !method.is_approximate() {
                        assert!(est.hi - est.lo <= 2.0 * if k == 0 { 0.05 } else { 5.0 } + 1e-9, "{method:?}: {est:?}");
                    }
                }
            }
        }
        let kappa = 0.1;
        // Binomial tolerance: κ·total + 3 standard deviations.
        let limit = kappa * total as f64 + 3.0 * (kappa * (1.0 - kappa) * total as f64).sqrt();
        let limit = if method.is_approximate() { 2.0 * limit } else { limit };
        eprintln!("{method:?}: goal misses {}, return misses {} of {total}; {runs} runs", misses[0], misses[1]);
        assert!(
            (misses[0] as f64) <= limit && (misses[1] as f64) <= limit,
            "{method:?}: {misses:?} of {total} (limit {limit:.1})"
        );
    }
}

#[test]
fn results_read_back_are_refused_when_they_cannot_be_the_tasks_answer() {
    let (env, policy) = tiny_setup();
    let t = task(Method::Exact, 20, (0..env.n_regions()).collect());
    let (res, _) = check_exact(&env, &policy, &t).unwrap();
    assert_eq!(t.accepts(&res), Ok(()));
    let damaged = |f: &dyn Fn(&mut Vec<RegionResult>)| {
        let mut r = res.clone();
        f(&mut r);
        t.accepts(&r).unwrap_err()
    };
    assert!(damaged(&|r| r.truncate(1)).contains("1 region results"));
    assert!(damaged(&|r| r.swap(0, 1)).contains("region 1 where the task has region 0"));
    assert!(damaged(&|r| r[0].goal.as_mut().unwrap().value = 1.5).contains("goal estimate 1.5"));
    assert!(damaged(&|r| r[0].ret.as_mut().unwrap().lo = f64::NAN).contains("return estimate"));
    assert!(damaged(&|r| {
        let e = r[0].ret.as_mut().unwrap();
        (e.lo, e.hi) = (e.value + 1.0, e.value + 2.0);
    })
    .contains("not a possible result"));
    assert!(damaged(&|r| r[1].goal = None).contains("no goal estimate"));
    // A certain goal that backward induction rounded to 1 + 1.2e-9 (as on Racetrack A2C
    // policies) is a possible result; 1.001 is not.
    let mut rounded = res.clone();
    let g = rounded[0].goal.as_mut().unwrap();
    (g.value, g.lo, g.hi) = (1.0 + 1.2e-9, 1.0 + 1.2e-9, 1.0 + 1.2e-9);
    assert_eq!(t.accepts(&rounded), Ok(()));
    assert!(damaged(&|r| {
        let g = r[0].goal.as_mut().unwrap();
        (g.value, g.lo, g.hi) = (1.001, 1.001, 1.001);
    })
    .contains("goal estimate 1.001"));
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let (env, policy) = tiny_setup();
    let t = task(Method::ClopperPearson, 30, (0..env.n_regions()).collect());
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| check_statistical(&env, &policy, &t, &|| {}).unwrap())
    };
    assert_eq!(run(1), run(2));
    assert_eq!(run(1), run(3));
}

#[test]
fn sequential_methods_need_fewer_runs_than_okamoto_near_certain_outcomes() {
    // Always accelerate right on ". . . g" with low noise: goal probability near 1.
    let env = Racetrack::new("row", parse_track("row", "dim: 1 4\n...g\n").unwrap(), 0.05).unwrap();
    let policy = constant_policy(7);
    let runs = |m| {
        let mut t = task(m, 100, vec![0, 1, 2]);
        t.properties = vec![Property::Goal];
        check_statistical(&env, &policy, &t, &|| {}).unwrap().iter().map(|r| r.goal.as_ref().unwrap().runs).sum::<u64>()
    };
    let (ok, cp) = (runs(Method::Okamoto), runs(Method::ClopperPearson));
    assert_eq!(ok, 3 * esrl_check::stats::okamoto_runs(0.05, 0.1, 1.0));
    assert!(cp * 3 < ok, "clopper-pearson {cp} vs okamoto {ok}");
}

#[test]
fn invalid_tasks_are_rejected_with_reasons() {
    let (env, policy) = tiny_setup();
    let mut t = task(Method::Okamoto, 10, vec![0]);
    t.kappa = 1.5;
    assert!(check_statistical(&env, &policy, &t, &|| {}).unwrap_err().to_string().contains("strictly between 0 and 1"));
    t.kappa = 0.05;
    t.regions = vec![999];
    assert!(check_statistical(&env, &policy, &t, &|| {}).unwrap_err().to_string().contains("region 999"));
    let wrong = Policy {
        net: Mlp::zeros(MlpSpec { input: 10, hidden: vec![], output: 9, head: Head::Linear }),
        rule: ActionRule::Greedy,
    };
    t.regions = vec![0];
    assert!(check_exact(&env, &wrong, &t).unwrap_err().to_string().contains("expects 10 inputs"));
}

#[test]
fn drn_and_prism_exports_describe_the_same_chain() {
    let env = Racetrack::new("row", parse_track("row", "dim: 1 4\n...g\n").unwrap(), 0.5).unwrap();
    let policy = constant_policy(7);
    let chain = build_chain(&env, &policy, 100);
    let n = chain.states.len();
    let drn = esrl_check::export::to_drn(&env, &chain, "test");
    assert!(drn.contains("@type: DTMC"));
    assert!(drn.contains(&format!("@nr_states\n{}", n + 2)));
    // The start state of region (0,0) carries init and its start label; standstill reward.
    assert!(drn.contains("state 0 [-2.5] init start_0_0"), "{drn}");
    assert!(drn.contains(&format!("state {n} [0] goal")));
    let [tra, lab, sta, srew] = esrl_check::export::to_prism(&env, &chain);
    let mut lines = tra.lines();
    let head: Vec<usize> = lines.next().unwrap().split(' ').map(|v| v.parse().unwrap()).collect();
    assert_eq!(head[0], n + 2);
    assert_eq!(lines.clone().count(), head[1]);
    // Each row sums to 1.
    let mut sums = vec![0.0; n + 2];
    for l in lines {
        let v: Vec<&str> = l.split(' ').collect();
        sums[v[0].parse::<usize>().unwrap()] += v[2].parse::<f64>().unwrap();
    }
    assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-12), "{sums:?}");
    assert!(lab.starts_with("0=\"init\" 1=\"deadlock\" 2=\"goal\" 3=\"crash\""));
    assert!(sta.starts_with("(x,y,vx,vy,outcome)\n0:(0,0,0,0,0)"));
    assert!(srew.lines().nth(1).unwrap().starts_with("0 -2.5"));
}
