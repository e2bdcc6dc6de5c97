//! Mutation fuzzer for the files `esrl reproduce` and `esrl plot` read back from run
//! directories: a check's `results.json`, `intensity.csv` and `stages/summary.csv` (real
//! files of a tiny run, under tests/data/), with random edits to their bytes and, for the
//! JSON, to its values (numbers made huge, negative or NaN-like, strings and arrays changed,
//! keys dropped). Each must read back or give an error, never panic, and what reads back
//! keeps the readers' promises (counts, stage numbers, E in [0, 1]). Runs for half of
//! `ESRL_FUZZ_SECONDS` (default 3; CI sets 30).

use esrl_env::Rng;
use esrl_report::results::{read_results, results_csv};
use esrl_report::stagefiles::{read_intensity, read_stage_summary};
use std::panic::{catch_unwind, AssertUnwindSafe};

const RESULTS: &str = include_str!("data/results-tiny.json");
const INTENSITY: &str = include_str!("data/intensity-tiny.csv");
const SUMMARY: &str = include_str!("data/summary-tiny.csv");

fn mutate_bytes(text: &str, rng: &mut Rng) -> Vec<u8> {
    let mut b = text.as_bytes().to_vec();
    const ALPHABET: &[u8] = b"0123456789.,-+eE\n\r\"{}[]:nulNaInf \xff";
    for _ in 0..1 + rng.index(4) {
        let len = b.len().max(1);
        match rng.index(4) {
            0 if !b.is_empty() => {
                let i = rng.index(b.len());
                b[i] = ALPHABET[rng.index(ALPHABET.len())];
            }
            1 => b.insert(rng.index(len).min(b.len()), ALPHABET[rng.index(ALPHABET.len())]),
            2 if !b.is_empty() => {
                b.remove(rng.index(b.len()));
            }
            _ => b.truncate(rng.index(len)),
        }
    }
    b
}

/// One random leaf or key of a JSON value changed.
fn mutate_json(v: &mut serde_json::Value, rng: &mut Rng) {
    use serde_json::Value;
    match v {
        Value::Object(m) if !m.is_empty() => {
            let keys: Vec<String> = m.keys().cloned().collect();
            let k = &keys[rng.index(keys.len())];
            if rng.index(8) == 0 {
                m.remove(k);
            } else {
                mutate_json(m.get_mut(k).unwrap(), rng);
            }
        }
        Value::Array(a) if !a.is_empty() => match rng.index(6) {
            0 => {
                a.truncate(rng.index(a.len()));
            }
            1 => {
                let x = a[rng.index(a.len())].clone();
                a.push(x);
            }
            _ => {
                let i = rng.index(a.len());
                mutate_json(&mut a[i], rng);
            }
        },
        _ => {
            const LEAVES: [&str; 14] = [
                "0",
                "-1",
                "1",
                "2",
                "1e308",
                "-1e308",
                "18446744073709551615",
                "4294967296",
                "null",
                "true",
                "\"\"",
                "\"x\"",
                "[]",
                "{}",
            ];
            *v = serde_json::from_str(LEAVES[rng.index(LEAVES.len())]).unwrap();
        }
    }
}

#[test]
fn fuzzed_run_files_read_back_or_give_an_error() {
    let seconds: f64 = std::env::var("ESRL_FUZZ_SECONDS").ok().and_then(|v| v.parse::<f64>().ok()).unwrap_or(3.0) / 2.0;
    let dir = std::env::temp_dir().join(format!("esrl-fuzz-readback-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("stages")).unwrap();
    let results: serde_json::Value = serde_json::from_str(RESULTS).unwrap();
    let points = [100u64, 200];
    // The real files read back.
    std::fs::write(dir.join("r.json"), RESULTS).unwrap();
    assert!(read_results(&dir.join("r.json")).is_ok());
    std::fs::write(dir.join("intensity.csv"), INTENSITY).unwrap();
    assert_eq!(read_intensity(&dir).unwrap().len(), INTENSITY.lines().count() - 1);
    std::fs::write(dir.join("stages/summary.csv"), SUMMARY).unwrap();
    assert_eq!(read_stage_summary(&dir, &points).unwrap().len(), 2);
    let mut rng = Rng::seed_from_u64(13);
    let started = std::time::Instant::now();
    let (mut tried, mut read) = (0u64, 0u64);
    while started.elapsed().as_secs_f64() < seconds {
        let case = rng.index(4);
        let bytes = match case {
            0 => {
                let mut v = results.clone();
                for _ in 0..1 + rng.index(3) {
                    mutate_json(&mut v, &mut rng);
                }
                serde_json::to_vec(&v).unwrap()
            }
            1 => mutate_bytes(RESULTS, &mut rng),
            2 => mutate_bytes(INTENSITY, &mut rng),
            _ => mutate_bytes(SUMMARY, &mut rng),
        };
        let r = catch_unwind(AssertUnwindSafe(|| match case {
            0 | 1 => {
                std::fs::write(dir.join("r.json"), &bytes).unwrap();
                let Ok(res) = read_results(&dir.join("r.json")) else { return false };
                // What reproduce and plot do with results that read back.
                let _ = res.task.accepts(&res.regions);
                let _ = results_csv(&res);
                true
            }
            2 => {
                std::fs::write(dir.join("intensity.csv"), &bytes).unwrap();
                read_intensity(&dir).is_ok()
            }
            _ => {
                std::fs::write(dir.join("stages/summary.csv"), &bytes).unwrap();
                let Ok(rows) = read_stage_summary(&dir, &points) else { return false };
                assert_eq!(rows.len(), points.len());
                for (k, row) in rows.iter().enumerate() {
                    assert_eq!((row.stage, row.episode), (k as u64 + 1, points[k]));
                    for e in [row.mean_e, row.mean_e_selected] {
                        assert!(e.is_nan() || (0.0..=1.0).contains(&e), "E {e}");
                    }
                }
                true
            }
        }));
        match r {
            Ok(ok) => read += ok as u64,
            Err(_) => panic!("case {tried} (kind {case}) panicked on:\n{}", String::from_utf8_lossy(&bytes)),
        }
        tried += 1;
    }
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!("fuzzed {tried} run files in {seconds} s, {read} read back");
    assert!(tried > 0);
}
