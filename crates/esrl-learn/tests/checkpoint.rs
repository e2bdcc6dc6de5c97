//! Damaged and crafted checkpoints. Every bit flip is caught by the checksum; bytes changed
//! behind a recomputed checksum (a crafted file) give an error or a run that goes on, never a
//! panic; a checkpoint of another map is refused. The mutation fuzzer runs for
//! `ESRL_FUZZ_SECONDS` (default 3; CI sets 30).

use esrl_env::{Racetrack, Rng};
use esrl_learn::{Algo, TrainConfig, Trainer};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Header: magic (8), version (4), payload length (8), CRC-32 (4).
const HEADER: usize = 24;

fn config(algo: Algo) -> TrainConfig {
    let mut c = TrainConfig { map: "tiny".into(), algo, episodes: 60, seed: 5, ..TrainConfig::default() };
    // A small buffer that wraps within the run, with a batch it holds (batch 64 with a
    // learning step every step, so the 60 episodes learn often).
    c.dqn.buffer_capacity = 400;
    (c.dqn.batch, c.dqn.learn_start, c.dqn.train_every) = (64, 64, 1);
    c.apply_algo();
    c.validate().unwrap();
    c
}

/// A checkpoint after 30 episodes; DQN-family runs also carry EPR region priorities (as after
/// a stage) so every part of the format is present.
fn checkpoint(env: &Racetrack, cfg: &TrainConfig) -> Vec<u8> {
    let mut t = Trainer::new(env, cfg);
    while t.episode < 20 {
        t.run_episode();
    }
    if cfg.algo != Algo::A2c {
        let n = esrl_env::Environment::n_regions(env);
        t.set_region_priorities((0..n).map(|i| 1.0 + i as f64).collect()).unwrap();
        t.set_start_weights(Some(vec![1.0; n]));
    }
    while t.episode < 30 {
        t.run_episode();
    }
    t.checkpoint("cfg")
}

fn same(s: &str) -> bool {
    s == "cfg"
}

/// Recomputes the checksum after the payload was edited (format 3: over the version and
/// the payload; format 2: the payload alone).
fn reframe(bytes: &mut [u8]) {
    let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
    let mut covered = if version >= 3 { bytes[8..12].to_vec() } else { Vec::new() };
    covered.extend_from_slice(&bytes[HEADER..]);
    let crc = crc32(&covered);
    bytes[20..24].copy_from_slice(&crc.to_le_bytes());
}

/// Bitwise CRC-32 (IEEE), independent of the crate the checkpoint writer uses.
fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { (c >> 1) ^ 0xEDB8_8320 } else { c >> 1 };
        }
    }
    !c
}

#[test]
fn the_checksum_is_crc32_of_the_payload() {
    let env = Racetrack::load("tiny", None).unwrap();
    let bytes = checkpoint(&env, &config(Algo::Dqn));
    assert_eq!(&bytes[..8], b"ESRLCKPT");
    assert_eq!(u32::from_le_bytes(bytes[8..12].try_into().unwrap()), 4);
    assert_eq!(u64::from_le_bytes(bytes[12..20].try_into().unwrap()) as usize, bytes.len() - HEADER);
    // Formats 3 and 4: CRC-32 of the version (4 bytes) and the payload.
    let mut covered = bytes[8..12].to_vec();
    covered.extend_from_slice(&bytes[HEADER..]);
    assert_eq!(u32::from_le_bytes(bytes[20..24].try_into().unwrap()), crc32(&covered));
}

#[test]
fn every_bit_flip_is_refused() {
    let env = Racetrack::load("tiny", None).unwrap();
    for algo in [Algo::Dqnpr, Algo::A2c] {
        let cfg = config(algo);
        let bytes = checkpoint(&env, &cfg);
        assert!(Trainer::resume(&env, &cfg, &same, &bytes).is_ok());
        // Every byte of the header, then about 1,500 positions spread over the payload.
        let stride = (bytes.len() / 1500).max(1);
        for pos in (0..HEADER).chain((HEADER..bytes.len()).step_by(stride)) {
            let mut b = bytes.clone();
            b[pos] ^= 1 << (pos % 8);
            let r = catch_unwind(AssertUnwindSafe(|| Trainer::resume(&env, &cfg, &same, &b).map(|_| ())));
            assert!(matches!(r, Ok(Err(_))), "{algo:?}: a flip at byte {pos} was not refused");
        }
    }
}

#[test]
fn a_checkpoint_of_an_edited_map_is_refused() {
    let dir = std::env::temp_dir().join(format!("esrl-ckpt-map-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.track");
    let text = "dim: 5 5\n.....\n..xx.\ns.xg.\n..xx.\n.....\n";
    std::fs::write(&path, text).unwrap();
    let env = Racetrack::load(path.to_str().unwrap(), None).unwrap();
    let mut cfg = config(Algo::Dqn);
    cfg.map = path.to_str().unwrap().into();
    let bytes = checkpoint(&env, &cfg);
    // One free cell turned into a wall: same size, same start and goal, another map.
    std::fs::write(&path, text.replacen(".....\n", "....x\n", 1)).unwrap();
    let edited = Racetrack::load(path.to_str().unwrap(), None).unwrap();
    let e = Trainer::resume(&edited, &cfg, &same, &bytes).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains("was the map or layout file edited"), "{e}");
    assert!(Trainer::resume(&env, &cfg, &same, &bytes).is_ok());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn crafted_values_behind_a_valid_checksum_are_refused() {
    let env = Racetrack::load("tiny", None).unwrap();
    let cfg = config(Algo::Dqn);
    let bytes = checkpoint(&env, &cfg);
    // The episode counter (after the config string "cfg": 8 + 3 bytes, and the fingerprint).
    let at = HEADER + 8 + 3 + 8;
    assert_eq!(u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()), 30);
    for episode in [29u64, 31, u64::MAX] {
        let mut b = bytes.clone();
        b[at..at + 8].copy_from_slice(&episode.to_le_bytes());
        reframe(&mut b);
        let e = Trainer::resume(&env, &cfg, &same, &b).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("damaged"), "episode {episode}: {e}");
    }
}

/// One random mutation: a few bytes overwritten, a length field set huge, or the file cut.
fn mutate(bytes: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = bytes.to_vec();
    let payload = b.len() - HEADER;
    match rng.index(4) {
        0 => {
            for _ in 0..1 + rng.index(4) {
                let pos = HEADER + rng.index(payload);
                b[pos] = rng.next_u64() as u8;
            }
        }
        1 => {
            // Near the front, where the counts and lengths live.
            let pos = HEADER + rng.index(payload.min(4096).saturating_sub(8));
            let v = [u64::MAX, 1 << 40, 1 << 31, 0, 1][rng.index(5)];
            b[pos..pos + 8].copy_from_slice(&v.to_le_bytes());
        }
        2 => {
            let pos = HEADER + rng.index(payload);
            b[pos] = b[pos].wrapping_add(1 + rng.index(3) as u8);
        }
        _ => {
            let keep = HEADER + rng.index(payload);
            b.truncate(keep);
            let len = (keep - HEADER) as u64;
            b[12..20].copy_from_slice(&len.to_le_bytes());
        }
    }
    reframe(&mut b);
    b
}

#[test]
fn fuzzed_checkpoints_never_panic() {
    let seconds: f64 = std::env::var("ESRL_FUZZ_SECONDS").ok().and_then(|v| v.parse().ok()).unwrap_or(3.0);
    let env = Racetrack::load("tiny", None).unwrap();
    let cases: Vec<(TrainConfig, Vec<u8>)> = [Algo::Dqn, Algo::Dqnpr, Algo::A2c]
        .into_iter()
        .map(|a| {
            let cfg = config(a);
            let b = checkpoint(&env, &cfg);
            (cfg, b)
        })
        .collect();
    let started = std::time::Instant::now();
    let mut rng = Rng::seed_from_u64(2026);
    let (mut tried, mut accepted) = (0u64, 0u64);
    while started.elapsed().as_secs_f64() < seconds {
        let (cfg, bytes) = &cases[tried as usize % cases.len()];
        let b = mutate(bytes, &mut rng);
        let outcome = catch_unwind(AssertUnwindSafe(|| match Trainer::resume(&env, cfg, &same, &b) {
            Ok(mut t) => {
                // Whatever was accepted must also train and write a checkpoint.
                for _ in 0..3 {
                    if t.episode < cfg.episodes {
                        t.run_episode();
                    }
                }
                let _ = t.metrics_csv();
                let _ = t.checkpoint("cfg");
                true
            }
            Err(_) => false,
        }));
        match outcome {
            Ok(ok) => accepted += ok as u64,
            Err(_) => panic!("case {tried} ({:?}) panicked; replay with the same seed", cfg.algo),
        }
        tried += 1;
    }
    eprintln!("fuzzed {tried} checkpoints in {seconds} s, {accepted} accepted (changes to values no check can see)");
    assert!(tried > 0);
}

#[test]
fn checkpoints_of_formats_1_to_3_still_resume_to_the_same_run() {
    let env = Racetrack::load("tiny", None).unwrap();
    let cfg = config(Algo::Dqn);
    let full = {
        let mut t = Trainer::new(&env, &cfg);
        while t.episode < cfg.episodes {
            t.run_episode();
        }
        t.policy().net.params
    };
    let mut part = Trainer::new(&env, &cfg);
    while part.episode < 30 {
        part.run_episode();
    }
    let v4 = part.checkpoint("cfg");
    let n = esrl_env::Environment::n_regions(&env);
    // Format 4 adds the best network by the training window after the episode records: one
    // flag byte, 0 before 100 episodes. Before it: the config "cfg" (8 + 3), the fingerprint
    // and the episode (8 each), four generators (32 each), the start-weight flag (1), the
    // start counts (8 + 8n), the elapsed time and the record count (8 each), 30 records of 57.
    let best_flag = HEADER + 11 + 8 + 8 + 4 * 32 + 1 + (8 + 8 * n) + 8 + 8 + 30 * 57;
    assert_eq!(v4[best_flag], 0, "no best network before {} episodes", esrl_learn::BEST_WINDOW);
    let mut v3 = v4.clone();
    v3.remove(best_flag);
    v3[8..12].copy_from_slice(&3u32.to_le_bytes());
    let len3 = (v3.len() - HEADER) as u64;
    v3[12..20].copy_from_slice(&len3.to_le_bytes());
    reframe(&mut v3);
    // Format 3 ends with the replay draw counters (two length-prefixed vectors, 8 bytes a value).
    let payload_v2 = &v3[HEADER..v3.len() - 2 * (8 + 8 * n)];
    let mut v2 = v3[..HEADER].to_vec();
    v2[8..12].copy_from_slice(&2u32.to_le_bytes());
    v2[12..20].copy_from_slice(&(payload_v2.len() as u64).to_le_bytes());
    v2.extend_from_slice(payload_v2);
    reframe(&mut v2);
    // Format 1: no length, checksum or environment fingerprint (after the config "cfg").
    let mut v1 = b"ESRLCKPT".to_vec();
    v1.extend_from_slice(&1u32.to_le_bytes());
    v1.extend_from_slice(&payload_v2[..8 + 3]);
    v1.extend_from_slice(&payload_v2[8 + 3 + 8..]);
    for (version, bytes) in [(1, v1), (2, v2), (3, v3)] {
        let mut t = Trainer::resume(&env, &cfg, &same, &bytes).unwrap_or_else(|e| panic!("format {version}: {e}"));
        while t.episode < cfg.episodes {
            t.run_episode();
        }
        assert_eq!(t.policy().net.params, full, "format {version}");
    }
}

/// Bytes appended after a complete checkpoint are reported as appended, not as truncation;
/// bytes cut off are reported as truncation.
#[test]
fn appended_bytes_are_named_as_such_and_cut_ones_as_truncation() {
    let env = Racetrack::load("tiny", None).unwrap();
    let cfg = config(Algo::Dqn);
    let good = checkpoint(&env, &cfg);
    let mut longer = good.clone();
    longer.extend_from_slice(b"extra");
    let err = Trainer::resume(&env, &cfg, &same, &longer).err().expect("refused").to_string();
    assert!(err.contains("5 bytes follow") && err.contains("appended") && !err.contains("truncated"), "{err}");
    let shorter = &good[..good.len() - 5];
    let err = Trainer::resume(&env, &cfg, &same, shorter).err().expect("refused").to_string();
    assert!(err.contains("truncated"), "{err}");
    assert!(Trainer::resume(&env, &cfg, &same, &good).is_ok());
}
