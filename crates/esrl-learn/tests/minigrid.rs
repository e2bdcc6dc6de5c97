//! Every learner on MiniGrid, where the network's first layer takes the sparse path (the
//! grids of a batch differ in a few entries): determinism, resume, and learning a corridor.

use esrl_env::{Environment, MiniGrid, Purpose, Rng, Status};
use esrl_learn::{Algo, TrainConfig, Trainer};
use esrl_nn::Scratch;

/// A corridor of five free cells with the goal at its east end, no obstacles: the agent has
/// to turn east and walk. 8 × 3 cells give 73 inputs, wide enough for the sparse path.
fn corridor() -> MiniGrid {
    let text = "dim: 3 8\nxxxxxxxx\nx.....gx\nxxxxxxxx\n";
    let layout = esrl_env::racetrack::parse_track("corridor.track", text).unwrap();
    MiniGrid::new("corridor", layout, 0).unwrap()
}

fn config(algo: Algo, episodes: u64, seed: u64) -> TrainConfig {
    let mut c = TrainConfig {
        env: esrl_env::EnvKind::Minigrid,
        map: "corridor".into(),
        obstacles: 0,
        algo,
        episodes,
        seed,
        hidden: vec![32, 32],
        ..TrainConfig::default()
    };
    c.dqn.eps_decay = 0.995;
    c.dqn.lr = 1e-4;
    c.apply_algo();
    c.validate().unwrap();
    c
}

fn train<'e>(env: &'e MiniGrid, cfg: &TrainConfig) -> Trainer<'e, MiniGrid> {
    let mut t = Trainer::new(env, cfg);
    while t.episode < cfg.episodes {
        t.run_episode();
    }
    t
}

#[test]
fn every_algorithm_is_deterministic_and_resumes_bit_identically() {
    let env = corridor();
    assert!(env.obs_len() >= esrl_nn::mlp::INPUT_MAJOR_MIN_INPUTS);
    for algo in [Algo::Dqn, Algo::Dqnpr, Algo::Ddqn, Algo::A2c] {
        let cfg = config(algo, 60, 4);
        let full = train(&env, &cfg);
        assert!(full.policy().net.params.iter().all(|p| p.is_finite()), "{algo:?}");
        assert!(full.policy().net.slots()[0].input_major, "{algo:?}: the first layer is wide");
        let mut part = Trainer::new(&env, &cfg);
        while part.episode < 25 {
            part.run_episode();
        }
        let bytes = part.checkpoint("cfg");
        drop(part);
        let mut resumed = Trainer::resume(&env, &cfg, &|s| s == "cfg", &bytes).unwrap();
        while resumed.episode < cfg.episodes {
            resumed.run_episode();
        }
        assert_eq!(resumed.policy().net.params, full.policy().net.params, "{algo:?}");
        let other = train(&env, &config(algo, 60, 5));
        assert_ne!(other.policy().net.params, full.policy().net.params, "{algo:?}: seed must matter");
    }
}

/// Greedy success of a policy from every cell and heading (8 rollouts each, 20 steps).
fn greedy_success(env: &MiniGrid, policy: &esrl_nn::Policy) -> f64 {
    let mut scratch = Scratch::default();
    let mut obs = vec![0.0; env.obs_len()];
    let (mut wins, mut runs) = (0, 0);
    for region in 0..env.n_regions() {
        for k in 0..8 {
            runs += 1;
            let mut rng = Rng::stream(3, Purpose::Evaluation, region as u64, k);
            let mut s = env.sample_initial(region, &mut rng);
            for _ in 0..20 {
                env.observe(&s, &mut obs);
                let tr = env.step(&s, policy.act_one(&obs, &mut scratch, rng.uniform()), &mut rng);
                wins += (tr.status == Status::Goal) as usize;
                if tr.status.is_terminal() {
                    break;
                }
                s = tr.state;
            }
        }
    }
    wins as f64 / runs as f64
}

/// From every cell and heading the shortest plan is at most 2 turns and 5 steps; an untrained
/// network turns in place or walks into a wall. Walking into walls while exploring is costly
/// (−1, as in MiniGrid), so turning in place for ever is a local optimum some seeds settle
/// in within this budget: the test asks for most of five seeds, not all.
#[test]
fn dqn_learns_to_turn_east_and_walk_the_corridor() {
    let env = corridor();
    let untrained = greedy_success(&env, &Trainer::new(&env, &config(Algo::Dqn, 1, 1)).policy());
    let rates: Vec<f64> =
        (1..=5).map(|seed| greedy_success(&env, &train(&env, &config(Algo::Dqn, 3000, seed)).policy())).collect();
    eprintln!("DQN corridor: greedy success per seed {rates:.2?} (untrained {untrained:.2})");
    assert!(untrained < 0.5, "the untrained policy already succeeds in {untrained:.2}");
    let solved = rates.iter().filter(|&&r| r > 0.95).count();
    assert!(solved >= 3, "DQN solves the corridor for only {solved} of 5 seeds: {rates:.2?}");
}
