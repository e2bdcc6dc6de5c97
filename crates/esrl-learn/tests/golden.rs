//! Golden bits: short training runs whose final parameters must hash to the values recorded
//! here, on every processor and instruction set (AVX-512, AVX2, the plain loops, ARM). The
//! values were computed on x86-64 (AVX2); `ESRL_ISA=plain` and the ARM build under
//! `qemu-aarch64` (scripts/arm_tests.sh) check them too. A change that makes training round
//! differently must raise `esrl_nn::NUMERICS` and record the new values.

use esrl_env::{MiniGrid, Racetrack};
use esrl_learn::{Algo, TrainConfig, Trainer};

/// FNV-1a over the bits of every parameter.
fn hash(params: &[f32]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for p in params {
        for b in p.to_bits().to_le_bytes() {
            h = (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

fn config(map: &str, algo: Algo, episodes: u64) -> TrainConfig {
    let mut c = TrainConfig { map: map.into(), algo, episodes, seed: 7, ..TrainConfig::default() };
    // A batch of 13 (not a multiple of any tile) after every step, from step 13.
    (c.dqn.batch, c.dqn.learn_start, c.dqn.train_every) = (13, 13, 1);
    // Prioritised replay's settings spelled out, so a change of defaults leaves these bits.
    (c.dqn.per_alpha, c.dqn.per_eps, c.dqn.per_beta0, c.dqn.per_beta_anneal) = (1.0, 1e-6, 0.5, false);
    c.apply_algo();
    c.validate().unwrap();
    c
}

fn final_hash<E: esrl_env::Environment>(env: &E, cfg: &TrainConfig) -> u64 {
    let mut t = Trainer::new(env, cfg);
    while t.episode < cfg.episodes {
        t.run_episode();
    }
    hash(&t.policy().net.params)
}

#[test]
fn racetrack_training_gives_the_recorded_bits() {
    let env = Racetrack::load("tiny", None).unwrap();
    let got: Vec<(Algo, u64)> = [Algo::Dqn, Algo::Dqnpr, Algo::Ddqn, Algo::A2c]
        .into_iter()
        .map(|a| (a, final_hash(&env, &config("tiny", a, 60))))
        .collect();
    eprintln!("{got:x?}");
    let want = [
        (Algo::Dqn, 0xa8f4_c022_4886_7720),
        (Algo::Dqnpr, 0x180e_ea99_c668_720a),
        (Algo::Ddqn, 0xb4c8_b94e_c055_1cb9),
        (Algo::A2c, 0x81fd_84e2_6979_3788),
    ];
    assert_eq!(got, want, "training rounds differently on {} ({})", std::env::consts::ARCH, esrl_nn::isa());
}

#[test]
fn minigrid_training_gives_the_recorded_bits() {
    // Two obstacles on the zig-zag layout; its first layer takes the sparse path.
    let env = MiniGrid::load(None, 2).unwrap();
    let mut cfg = config("zigzag", Algo::Dqn, 8);
    cfg.env = esrl_env::EnvKind::Minigrid;
    let got = final_hash(&env, &cfg);
    eprintln!("{got:x}");
    assert_eq!(
        got,
        0x71be_c527_598d_1130,
        "training rounds differently on {} ({})",
        std::env::consts::ARCH,
        esrl_nn::isa()
    );
}
