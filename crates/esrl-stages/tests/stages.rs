//! Evaluation stages: the formulas of eq. 15 and 16, the schedule, fairness between a
//! learner and its variants, start-region frequencies under EID, and resume across stages.

use esrl_check::Property;
use esrl_env::{Environment, Racetrack};
use esrl_learn::{Algo, TrainConfig, Trainer};
use esrl_stages::{eid_weights, epr_priorities, train, Exact, RunConfig, StageKind, Statistical};
use std::ops::ControlFlow;

fn config(algo: Algo, kind: StageKind, seed: u64) -> RunConfig {
    let mut c = RunConfig {
        train: TrainConfig { map: "tiny".into(), algo, seed, ..TrainConfig::default() },
        ..RunConfig::default()
    };
    c.stages.kind = kind;
    c.stages.objective = Property::Goal;
    c.stages.pretrain = 60;
    c.stages.interval = 40;
    c.stages.count = 2;
    c.train.episodes = c.stages.total_episodes();
    c.train.dqn.eps_decay = 0.99;
    // Tiny budgets: a learning step of 64 after every environment step, so the 60 episodes
    // before the first stage learn enough for the stages to matter.
    (c.train.dqn.batch, c.train.dqn.learn_start, c.train.dqn.train_every) = (64, 64, 1);
    c.apply_algo();
    c.validate().unwrap();
    c
}

fn run<'e>(env: &'e Racetrack, cfg: &RunConfig) -> Trainer<'e, Racetrack> {
    let mut t = Trainer::new(env, &cfg.train);
    train(&mut t, &cfg.stages, &Exact, cfg.train.episodes, |_, _| Ok(ControlFlow::Continue(())), |_, _| Ok(()))
        .unwrap();
    t
}

type Row = (u32, u32, u64, u64);

fn rows(t: &Trainer<Racetrack>, n: usize) -> Vec<Row> {
    t.records[..n]
        .iter()
        .map(|r| (r.region, r.stats.steps, r.stats.ret.to_bits(), r.stats.mean_loss.to_bits()))
        .collect()
}

#[test]
fn formulas_of_eq_15_and_16() {
    assert_eq!(eid_weights(&[0.0, 1.0, 0.5], 0.2), vec![1.2, 0.2, 0.7]);
    let p = epr_priorities(&[0.0, 1.0, 0.5], 0.2, 2.0);
    assert!((p[0] - 1.44).abs() < 1e-12 && (p[1] - 0.04).abs() < 1e-12 && (p[2] - 0.49).abs() < 1e-12);
}

#[test]
fn schedule_has_n_stages_every_l_episodes_after_p() {
    let c = config(Algo::Dqn, StageKind::Eid, 1);
    assert_eq!(c.stages.stage_points(), vec![60, 100]);
    assert_eq!(c.train.episodes, 140);
    let mut bad = c.clone();
    bad.train.episodes = 150;
    assert!(bad.validate().unwrap_err().to_string().contains("M = P + N·L"));
    // ε_p = 0 would give solved regions zero weight, which no checkpoint could restore.
    let mut zero = c.clone();
    zero.stages.eps_p = 0.0;
    assert!(zero.validate().unwrap_err().to_string().contains("stages.eps_p"));
    let mut huge = c.clone();
    huge.stages.count = u64::MAX;
    assert!(huge.validate().is_err());
}

#[test]
fn variants_agree_with_their_learner_for_the_first_p_episodes() {
    let env = Racetrack::load("tiny", None).unwrap();
    let p = 60;
    let dqn = run(&env, &config(Algo::Dqn, StageKind::None, 5));
    let eid = run(&env, &config(Algo::Dqn, StageKind::Eid, 5));
    let epr = run(&env, &config(Algo::Dqn, StageKind::Epr, 5));
    assert_eq!(rows(&eid, p), rows(&dqn, p), "EID differs from DQN before the first stage");
    assert_eq!(rows(&epr, p), rows(&dqn, p), "EPR differs from DQN before the first stage");
    // After the first stage they go their own ways.
    assert_ne!(rows(&eid, 140), rows(&dqn, 140));
    assert_ne!(rows(&epr, 140), rows(&dqn, 140));
    // The same for dueling DQN.
    let ddqn = run(&env, &config(Algo::Ddqn, StageKind::None, 5));
    let eid_d = run(&env, &config(Algo::Ddqn, StageKind::Eid, 5));
    assert_eq!(rows(&eid_d, p), rows(&ddqn, p));
    // Every algorithm, DQNPR and A2C included, draws the same start cells in those episodes.
    let starts = |t: &Trainer<Racetrack>| t.records[..p].iter().map(|r| r.region).collect::<Vec<_>>();
    for algo in [Algo::Dqnpr, Algo::A2c, Algo::Ddqn] {
        let t = run(&env, &config(algo, StageKind::None, 5));
        assert_eq!(starts(&t), starts(&dqn), "{algo:?}");
    }
    let a2c_eid = run(&env, &config(Algo::A2c, StageKind::Eid, 5));
    assert_eq!(starts(&a2c_eid), starts(&dqn));
}

#[test]
fn eid_draws_start_regions_in_proportion_to_the_weights() {
    let env = Racetrack::load("tiny", None).unwrap();
    let mut cfg = config(Algo::A2c, StageKind::Eid, 2);
    cfg.stages.pretrain = 10;
    cfg.stages.interval = 20_000;
    cfg.stages.count = 1;
    cfg.train.episodes = cfg.stages.total_episodes();
    let mut t = Trainer::new(&env, &cfg.train);
    let mut weights = Vec::new();
    let mut before = Vec::new();
    train(
        &mut t,
        &cfg.stages,
        &Exact,
        cfg.train.episodes,
        |_, _| Ok(ControlFlow::Continue(())),
        |t, o| {
            weights = o.distribution.clone();
            before = t.start_counts.clone();
            Ok(())
        },
    )
    .unwrap();
    let n: u64 = t.start_counts.iter().zip(&before).map(|(a, b)| a - b).sum();
    assert_eq!(n, 20_000);
    for (k, w) in weights.iter().enumerate() {
        let c = (t.start_counts[k] - before[k]) as f64;
        let sd = (n as f64 * w * (1.0 - w)).sqrt();
        assert!((c - n as f64 * w).abs() < 5.0 * sd + 1.0, "region {k}: {c} starts, expected {}", n as f64 * w);
    }
    // Weights follow eq. 15: (1 − E + 0.2), normalised; a region with E = 1 gets 0.2/Σ.
    assert!(weights.iter().all(|&w| w > 0.0));
}

#[test]
fn statistical_and_exact_stages_both_run_and_resume_is_bit_identical_across_a_stage() {
    let env = Racetrack::load("tiny", None).unwrap();
    let cfg = config(Algo::Dqn, StageKind::Epr, 9);
    let full = {
        let mut t = Trainer::new(&env, &cfg.train);
        train(
            &mut t,
            &cfg.stages,
            &Statistical { threads: 2 },
            cfg.train.episodes,
            |_, _| Ok(ControlFlow::Continue(())),
            |_, _| Ok(()),
        )
        .unwrap();
        t
    };
    // Stop right at the first stage point (the stage has run), checkpoint, resume.
    let mut part = Trainer::new(&env, &cfg.train);
    train(&mut part, &cfg.stages, &Statistical { threads: 1 }, 60, |_, _| Ok(ControlFlow::Continue(())), |_, _| Ok(()))
        .unwrap();
    let bytes = part.checkpoint("c");
    let mut resumed = Trainer::resume(&env, &cfg.train, &|s| s == "c", &bytes).unwrap();
    let mut stages_seen = 0;
    train(
        &mut resumed,
        &cfg.stages,
        &Statistical { threads: 2 },
        cfg.train.episodes,
        |_, _| Ok(ControlFlow::Continue(())),
        |_, _| {
            stages_seen += 1;
            Ok(())
        },
    )
    .unwrap();
    assert_eq!(stages_seen, 1, "the stage at episode 60 must not run again");
    assert_eq!(resumed.policy().net.params, full.policy().net.params);
    assert_eq!(rows(&resumed, 140), rows(&full, 140));
    assert!(env.n_regions() > 0);
}

#[test]
fn the_return_objective_is_normalised_over_the_terminal_rewards_by_default() {
    use esrl_check::{Estimate, RegionResult};
    use esrl_stages::{evaluation_values, ReturnRange};
    let env = Racetrack::load("tiny", None).unwrap();
    let result = |ret: f64| RegionResult {
        region: 0,
        cell: (0, 0),
        selected: false,
        goal: None,
        ret: Some(Estimate { value: ret, lo: ret, hi: ret, runs: 1 }),
    };
    let results: Vec<RegionResult> = [-50.0, 100.0, 25.0, -200.0, 0.0].into_iter().map(result).collect();
    // Racetrack's terminal rewards: crash −50 ↦ 0, goal +100 ↦ 1, linear between, clamped.
    let rewards = ReturnRange::Rewards.interval(env.rewards(), 0.99, 100);
    assert_eq!(rewards, (-50.0, 100.0));
    let e = evaluation_values(&results, Property::Return, rewards);
    assert_eq!(e, vec![0.0, 1.0, 0.5, 0.0, 50.0 / 150.0]);
    // The T-step bounds: −5·(1−0.99^99)/0.01 − 50·0.99^99 ≈ −333.6 and 100.
    let (lo, hi) = ReturnRange::Bounds.interval(env.rewards(), 0.99, 100);
    let g: f64 = 0.99;
    assert!((lo - (-5.0 * (1.0 - g.powi(99)) / (1.0 - g) - 50.0 * g.powi(99))).abs() < 1e-9 && hi == 100.0);
    let e = evaluation_values(&results, Property::Return, (lo, hi));
    for (v, r) in e.iter().zip([-50.0, 100.0, 25.0, -200.0, 0.0]) {
        assert!((v - ((r - lo) / (hi - lo)).clamp(0.0, 1.0)).abs() < 1e-12);
    }
    // The squeeze the default avoids: a crash-prone region (−50) gets E ≈ 0.65, not 0.
    assert!((e[0] - 0.654).abs() < 0.001, "{}", e[0]);
    // The default, and its record in the configuration.
    assert_eq!(RunConfig::default().stages.return_range, ReturnRange::Rewards);
}

#[test]
fn a_return_stage_clamps_each_run_and_takes_the_papers_738_runs() {
    use esrl_check::sim::{simulate, SimBuffers};
    use esrl_check::task::check_statistical;
    use esrl_stages::stage_task;
    let env = Racetrack::load("tiny", None).unwrap();
    let mut cfg = config(Algo::Dqn, StageKind::Eid, 4);
    cfg.stages.objective = Property::Return;
    let t = Trainer::new(&env, &cfg.train);
    let policy = t.policy();
    let task = stage_task(&env, &cfg.stages, 4, cfg.train.horizon, cfg.train.gamma, 1);
    assert_eq!(task.clamp_return, Some((-50.0, 100.0)));
    let results = check_statistical(&env, &policy, &task, &|| ()).unwrap();
    // Okamoto at ε = κ = 0.05 for a value in [0, 1]: ⌈ln(2/0.05) / (2·0.05²)⌉ = 738 runs.
    assert!(results.iter().all(|r| r.ret.as_ref().unwrap().runs == 738));
    // Each region's estimate is the mean of its runs' returns clamped to [−50, 100],
    // recomputed here from the same simulation streams.
    let mut buf = SimBuffers::default();
    let mut out = Vec::new();
    let mut any_below = false;
    for r in &results {
        simulate(&env, &policy, r.region, task.seed, task.horizon, task.gamma, 0, 738, &mut buf, &mut out);
        any_below |= out.iter().any(|o| o.ret < -50.0);
        let mean = out.iter().map(|o| o.ret.clamp(-50.0, 100.0)).sum::<f64>() / 738.0;
        let got = r.ret.as_ref().unwrap().value;
        assert!((got - mean).abs() < 1e-9, "region {}: {got} vs {mean}", r.region);
    }
    assert!(any_below, "an untrained policy has runs below the crash reward, so the clamp matters here");
    // Without per-run clamping the same ε needs the whole return range: 6,166 runs.
    cfg.stages.clamp_each_run = false;
    let task = stage_task(&env, &cfg.stages, 4, cfg.train.horizon, cfg.train.gamma, 1);
    assert_eq!(task.clamp_return, None);
    let bounds = env.rewards().return_bounds(task.gamma, task.horizon);
    assert_eq!(task.rule(Property::Return, bounds).max_runs(), 6166);
}

#[test]
fn epr_replays_each_region_in_the_share_its_priorities_intend() {
    // Priorities 1, 2, 3, ... by region, as a stage would install them; then the replay draws
    // of the next 200 episodes are compared with count × priority at the time of each draw.
    let env = Racetrack::load("tiny", None).unwrap();
    let cfg = config(Algo::Dqn, StageKind::None, 4);
    let mut t = Trainer::new(&env, &cfg.train);
    while t.episode < 40 {
        t.run_episode();
    }
    let n = env.n_regions();
    t.set_region_priorities((0..n).map(|i| 1.0 + i as f64).collect()).unwrap();
    let (d0, e0) = t.replay_draws().unwrap();
    assert!(e0.iter().all(|&e| e == 0.0), "nothing is expected before the first stage");
    while t.episode < 240 {
        t.run_episode();
    }
    let (d1, e1) = t.replay_draws().unwrap();
    let draws: Vec<f64> = d1.iter().zip(&d0).map(|(a, b)| (a - b) as f64).collect();
    let total: f64 = draws.iter().sum();
    assert!(total > 10_000.0, "{total} draws");
    assert!((e1.iter().sum::<f64>() - total).abs() < 1e-6 * total, "every draw is expected once");
    let mut worst: f64 = 0.0;
    for r in 0..n {
        // Draws are independent given the priorities: Poisson-like spread around the expectation.
        let z = (draws[r] - e1[r]) / e1[r].max(1.0).sqrt();
        worst = worst.max(z.abs());
        assert!(z.abs() < 5.0, "region {r}: {} draws, {:.1} expected", draws[r], e1[r]);
    }
    // And the priorities matter: the last region gets more than the first per stored transition.
    let counts = t.replay_region_counts().unwrap();
    let per = |r: usize| draws[r] / counts[r].max(1) as f64;
    assert!(per(n - 1) > 2.0 * per(0), "priority {} vs 1: {} vs {}", n, per(n - 1), per(0));
    eprintln!("largest |z| over {n} regions: {worst:.2}");
}
