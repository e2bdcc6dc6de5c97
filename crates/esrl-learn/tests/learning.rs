//! Tiny-budget learning tests (greedy or sampled rollouts from every start cell), and
//! determinism and resume checks.

use esrl_env::{Environment, Purpose, Racetrack, Rng};
use esrl_learn::{Algo, TrainConfig, Trainer};
use esrl_nn::{Policy, Scratch};

/// Fraction of (region, rollout) pairs that reach the goal within T steps, over the regions
/// whose Manhattan distance to the goal is at most `max_dist`.
fn success_rate_within(env: &Racetrack, policy: &Policy, rollouts: usize, horizon: usize, max_dist: f32) -> f64 {
    let mut scratch = Scratch::default();
    let mut obs = vec![0.0; env.obs_len()];
    let mut wins = 0;
    let mut runs = 0;
    for region in 0..env.n_regions() {
        let (x, y) = env.region_cells()[region];
        if env.features(x as usize, y as usize)[10] > max_dist {
            continue;
        }
        for k in 0..rollouts {
            runs += 1;
            let mut rng = Rng::stream(99, Purpose::Evaluation, region as u64, k as u64);
            let mut s = env.sample_initial(region, &mut rng);
            for _ in 0..horizon {
                env.observe(&s, &mut obs);
                let a = policy.act_one(&obs, &mut scratch, rng.uniform());
                let tr = env.step(&s, a, &mut rng);
                if tr.status == esrl_env::Status::Goal {
                    wins += 1;
                }
                if tr.status.is_terminal() {
                    break;
                }
                s = tr.state;
            }
        }
    }
    wins as f64 / runs as f64
}

/// Success rate over all regions.
fn success_rate(env: &Racetrack, policy: &Policy, rollouts: usize, horizon: usize) -> f64 {
    success_rate_within(env, policy, rollouts, horizon, f32::INFINITY)
}

fn config(map: &str, algo: Algo, episodes: u64, seed: u64) -> TrainConfig {
    let mut c = TrainConfig { map: map.into(), algo, episodes, seed, ..TrainConfig::default() };
    // Small budgets: ε reaches its floor after about 1,500 episodes instead of 3,000, and a
    // learning step of 64 after every environment step (the default, 512 every 4 steps, was
    // chosen for the paper's 110,000 episodes and learns tiny in 3,000 episodes to 0.52 only).
    c.dqn.eps_decay = 0.998;
    (c.dqn.batch, c.dqn.learn_start, c.dqn.train_every) = (64, 64, 1);
    c.apply_algo();
    c.validate().unwrap();
    c
}

fn train<'e>(env: &'e Racetrack, cfg: &TrainConfig) -> Trainer<'e, Racetrack> {
    let mut t = Trainer::new(env, cfg);
    while t.episode < cfg.episodes {
        t.run_episode();
    }
    t
}

#[test]
fn dqn_learns_tiny() {
    let env = Racetrack::load("tiny", None).unwrap();
    let t = train(&env, &config("tiny", Algo::Dqn, 3000, 1));
    let rate = success_rate(&env, &t.policy(), 20, 100);
    eprintln!("DQN tiny: {rate:.2}");
    assert!(rate > 0.8, "DQN on tiny reaches the goal in only {rate:.2} of rollouts");
}

#[test]
fn dqn_learns_barto_small() {
    let env = Racetrack::load("barto-small", None).unwrap();
    let t = train(&env, &config("barto-small", Algo::Dqn, 2000, 1));
    let rate = success_rate(&env, &t.policy(), 5, 100);
    eprintln!("DQN barto-small: {rate:.2}");
    assert!(rate > 0.7, "DQN on barto-small reaches the goal in only {rate:.2} of rollouts");
}

/// A2C with the paper's hyperparameters learns what the paper reports (section 5.1.3): it
/// solves the part of the map close to the goal line, and a one-step decision exactly. (It
/// does not solve most of these maps: crashing early is a stable local optimum of this reward
/// structure for an on-policy learner.)
#[test]
fn a2c_learns_near_the_goal() {
    let dir = std::env::temp_dir().join(format!("esrl-bandit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bandit.track");
    std::fs::write(&path, "dim: 1 2\n.g\n").unwrap();
    let env = Racetrack::load(path.to_str().unwrap(), Some(0.0)).unwrap();
    let t = train(&env, &config("bandit", Algo::A2c, 1000, 1));
    assert!(success_rate(&env, &t.policy(), 50, 100) > 0.95);
    for (map, episodes) in [("tiny", 20_000), ("barto-small", 20_000)] {
        let env = Racetrack::load(map, None).unwrap();
        let t = train(&env, &config(map, Algo::A2c, episodes, 1));
        let near = success_rate_within(&env, &t.policy(), 20, 100, 2.0);
        let untrained = Trainer::new(&env, &config(map, Algo::A2c, 1, 1)).policy();
        let before = success_rate_within(&env, &untrained, 20, 100, 2.0);
        eprintln!(
            "A2C {map}: near-goal success {near:.2} (untrained {before:.2}), overall {:.2}",
            success_rate(&env, &t.policy(), 5, 100)
        );
        assert!(near > 0.4 && near > before + 0.3, "A2C on {map}: near-goal success {near:.2}, untrained {before:.2}");
    }
}

#[test]
fn same_seed_gives_bit_identical_weights_for_every_algorithm() {
    let env = Racetrack::load("tiny", None).unwrap();
    for algo in [Algo::Dqn, Algo::Dqnpr, Algo::Ddqn, Algo::A2c] {
        let cfg = config("tiny", algo, 60, 7);
        let a = train(&env, &cfg);
        let b = train(&env, &cfg);
        assert_eq!(a.policy().net.params, b.policy().net.params, "{algo:?}");
        assert_eq!(a.metrics_csv().lines().count(), 61);
        let other = train(&env, &config("tiny", algo, 60, 8));
        assert_ne!(a.policy().net.params, other.policy().net.params, "{algo:?}: seed must matter");
    }
}

#[test]
fn resume_from_checkpoint_is_bit_identical_to_an_uninterrupted_run() {
    let env = Racetrack::load("tiny", None).unwrap();
    for algo in [Algo::Dqn, Algo::Dqnpr, Algo::Ddqn, Algo::A2c] {
        let cfg = config("tiny", algo, 80, 3);
        let full = train(&env, &cfg);
        let mut part = Trainer::new(&env, &cfg);
        while part.episode < 35 {
            part.run_episode();
        }
        let bytes = part.checkpoint("cfg");
        drop(part);
        let mut resumed = Trainer::resume(&env, &cfg, &|s| s == "cfg", &bytes).unwrap();
        while resumed.episode < cfg.episodes {
            resumed.run_episode();
        }
        assert_eq!(resumed.policy().net.params, full.policy().net.params, "{algo:?}");
        // After the 24-byte header (magic, version, length, checksum: the checksum covers the
        // wall-clock time, which differs), the payload starts identically.
        assert_eq!(resumed.checkpoint("cfg")[24..224], full.checkpoint("cfg")[24..224]);
        let strip = |t: &Trainer<Racetrack>| {
            t.records
                .iter()
                .map(|r| (r.region, r.stats.steps, r.stats.ret.to_bits(), r.stats.mean_loss.to_bits()))
                .collect::<Vec<_>>()
        };
        assert_eq!(strip(&resumed), strip(&full));
        assert!(Trainer::resume(&env, &cfg, &|s| s == "other", &bytes).is_err());
        assert!(Trainer::resume(&env, &cfg, &|s| s == "cfg", &bytes[..bytes.len() / 2]).is_err());
    }
}

#[test]
fn every_algorithm_draws_the_same_start_cells() {
    let env = Racetrack::load("tiny", None).unwrap();
    let starts = |algo| {
        let t = train(&env, &config("tiny", algo, 50, 11));
        t.records.iter().map(|r| r.region).collect::<Vec<_>>()
    };
    let dqn = starts(Algo::Dqn);
    for algo in [Algo::Dqnpr, Algo::Ddqn, Algo::A2c] {
        assert_eq!(starts(algo), dqn, "{algo:?}");
    }
}
