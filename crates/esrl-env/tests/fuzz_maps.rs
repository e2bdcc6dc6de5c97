//! Mutation fuzzer for the `.track` parser and map construction: shipped maps with random
//! edits (characters replaced, inserted or deleted, lines cut or repeated, the `dim:` line
//! rewritten) must give a map or an error, never a panic. Runs for `ESRL_FUZZ_SECONDS`
//! (default 3; CI sets 30).

use esrl_env::racetrack::{parse_track, Racetrack, BUILTIN_MAPS};
use esrl_env::{Environment, MiniGrid, Rng};
use std::panic::{catch_unwind, AssertUnwindSafe};

fn mutate(text: &str, rng: &mut Rng) -> String {
    let mut b: Vec<u8> = text.as_bytes().to_vec();
    const ALPHABET: &[u8] = b"x.sgi#\n\r :-0123456789dimq\xff";
    for _ in 0..1 + rng.index(6) {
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
            3 => b.truncate(rng.index(len)),
            4 => {
                let dims = [0u64, 1, 2, 3, 4095, 4096, 4097, 1 << 40, u64::MAX];
                let (h, w) = (dims[rng.index(dims.len())], dims[rng.index(dims.len())]);
                let rest = b.iter().position(|&c| c == b'\n').map_or(Vec::new(), |p| b[p..].to_vec());
                b = format!("dim: {h} {w}").into_bytes();
                b.extend(rest);
            }
            _ => {
                // Repeat or drop a line.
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
fn fuzzed_maps_never_panic() {
    let seconds: f64 = std::env::var("ESRL_FUZZ_SECONDS").ok().and_then(|v| v.parse().ok()).unwrap_or(3.0);
    let seeds: Vec<&str> = BUILTIN_MAPS.iter().map(|m| m.text).filter(|t| t.len() < 20_000).collect();
    let mut rng = Rng::seed_from_u64(7);
    let started = std::time::Instant::now();
    let (mut tried, mut maps) = (0u64, 0u64);
    while started.elapsed().as_secs_f64() < seconds {
        let text = mutate(seeds[rng.index(seeds.len())], &mut rng);
        let r = catch_unwind(AssertUnwindSafe(|| {
            let Ok(layout) = parse_track("fuzz.track", &text) else { return false };
            if layout.cells.len() > 1 << 16 {
                return false; // parsed; too large to build repeatedly here
            }
            match Racetrack::new("fuzz", layout, 0.1) {
                Ok(t) => {
                    // A map that loads can be stepped from every region.
                    let mut rng = Rng::seed_from_u64(1);
                    for r in 0..t.n_regions() {
                        let s = t.sample_initial(r, &mut rng);
                        let _ = t.step(&s, 8, &mut rng);
                    }
                    true
                }
                Err(_) => false,
            }
        }));
        match r {
            Ok(ok) => maps += ok as u64,
            Err(_) => panic!("case {tried} panicked on this map text:\n{text}"),
        }
        // MiniGrid layouts use the same format.
        let dir = std::env::temp_dir().join(format!("esrl-fuzz-mg-{}.track", std::process::id()));
        if tried % 50 == 0 && std::fs::write(&dir, &text).is_ok() {
            let r = catch_unwind(AssertUnwindSafe(|| {
                let _ = MiniGrid::load(Some(dir.to_str().unwrap()), 1 + tried as usize % 8);
            }));
            assert!(r.is_ok(), "MiniGrid panicked on this layout:\n{text}");
        }
        tried += 1;
    }
    let _ = std::fs::remove_file(std::env::temp_dir().join(format!("esrl-fuzz-mg-{}.track", std::process::id())));
    eprintln!("fuzzed {tried} map texts in {seconds} s, {maps} gave a map");
    assert!(tried > 0);
}
