//! Mutation fuzzer for sweep files: the shipped sweep files with random edits (characters
//! replaced, inserted or deleted, lines cut or repeated, numbers and ranges made huge) must
//! parse and expand to a plan or give an error, never panic, and never expand to more than
//! the runs a sweep may have. Runs for half of `ESRL_FUZZ_SECONDS` (default 3; CI sets 30).

use esrl_rng::Rng;
use esrl_sweep::{file::fingerprint, SweepFile};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

const SEEDS: [&str; 6] = [
    include_str!("../../../examples/sweeps/quick.toml"),
    include_str!("../../../examples/sweeps/paper-racetrack.toml"),
    include_str!("../../../examples/sweeps/paper-minigrid.toml"),
    include_str!("../../../examples/sweeps/calibration-dqn.toml"),
    include_str!("../../../examples/sweeps/calibration-dqnpr.toml"),
    include_str!("../../../examples/sweeps/calibration-minigrid.toml"),
];

fn mutate(text: &str, rng: &mut Rng) -> String {
    let mut b: Vec<u8> = text.as_bytes().to_vec();
    const ALPHABET: &[u8] = b"[]{}=\"',.#\n -019eE+_axesfixedexcludefromtoseed\xff\t";
    const WORDS: [&str; 12] = [
        "9223372036854775807",
        "-1",
        "1e308",
        "nan",
        "{ from = 1, to = 18446744073709551615 }",
        "{ from = 5, to = 1 }",
        "[]",
        "[[1]]",
        "\"\"",
        "{}",
        "[axes]",
        "[[exclude]]\nseed = 1\n",
    ];
    for _ in 0..1 + rng.index(5) {
        let len = b.len().max(1);
        match rng.index(6) {
            0 if !b.is_empty() => {
                let i = rng.index(b.len());
                b[i] = ALPHABET[rng.index(ALPHABET.len())];
            }
            1 => b.insert(rng.index(len).min(b.len()), ALPHABET[rng.index(ALPHABET.len())]),
            2 if !b.is_empty() => {
                b.remove(rng.index(b.len()));
            }
            3 => {
                // A value replaced by one of the words: after an `=` sign.
                let eqs: Vec<usize> = b.iter().enumerate().filter(|(_, &c)| c == b'=').map(|(i, _)| i).collect();
                if let Some(&at) = eqs.get(rng.index(eqs.len().max(1))) {
                    let end = b[at..].iter().position(|&c| c == b'\n').map_or(b.len(), |p| at + p);
                    let word = WORDS[rng.index(WORDS.len())].as_bytes();
                    b.splice(at + 1..end, std::iter::once(b' ').chain(word.iter().copied()));
                }
            }
            4 => b.truncate(rng.index(len)),
            _ => {
                let lines: Vec<&[u8]> = b.split(|&c| c == b'\n').collect();
                let k = rng.index(lines.len());
                let mut out: Vec<&[u8]> = lines.clone();
                if rng.index(2) == 0 {
                    out.insert(k, lines[k]);
                } else {
                    out.remove(k);
                }
                b = out.join(&b'\n');
            }
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

#[test]
fn fuzzed_sweep_files_never_panic() {
    let seconds: f64 = std::env::var("ESRL_FUZZ_SECONDS").ok().and_then(|v| v.parse::<f64>().ok()).unwrap_or(3.0) / 2.0;
    let mut rng = Rng::seed_from_u64(11);
    let started = std::time::Instant::now();
    let (mut tried, mut plans) = (0u64, 0u64);
    while started.elapsed().as_secs_f64() < seconds {
        let text = mutate(SEEDS[rng.index(SEEDS.len())], &mut rng);
        let r = catch_unwind(AssertUnwindSafe(|| {
            let Ok(file) = SweepFile::parse(&text, Path::new("fuzz.toml")) else { return false };
            let Ok((specs, _)) = file.expand() else { return false };
            assert!(specs.len() <= esrl_sweep::file::MAX_RUNS, "{} runs", specs.len());
            // The fingerprint is a function of the expansion alone.
            assert_eq!(fingerprint(&specs), fingerprint(&file.expand().unwrap().0));
            true
        }));
        match r {
            Ok(ok) => plans += ok as u64,
            Err(_) => panic!("case {tried} panicked on this sweep file:\n{text}"),
        }
        tried += 1;
    }
    eprintln!("fuzzed {tried} sweep files in {seconds} s, {plans} expanded");
    assert!(tried > 0 && plans > 0);
}
