//! Mutation fuzzer for the policy loader: valid safetensors files with random edits to the
//! header (numbers, names, dtypes, the length prefix) and the data must load or give an
//! error, never panic or abort; a file that loads can be evaluated. Runs for
//! `ESRL_FUZZ_SECONDS` (default 3; CI sets 30).

use esrl_nn::{from_safetensors, to_safetensors, Head, Mlp, MlpSpec};
use esrl_rng::Rng;
use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};

fn seed_files() -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for (hidden, head) in [
        (vec![4, 3], Head::Linear),
        (vec![5], Head::Dueling { mean_subtract: true, separate: false }),
        (vec![4, 3], Head::Dueling { mean_subtract: true, separate: true }),
        (vec![], Head::Linear),
        (vec![3, 2, 2], Head::Dueling { mean_subtract: false, separate: false }),
    ] {
        let net = Mlp::new(MlpSpec { input: 6, hidden, output: 3, head }, &mut Rng::seed_from_u64(1));
        let meta = BTreeMap::from([("horizon".to_string(), "100".to_string())]);
        out.push(to_safetensors(&net, &meta));
    }
    out
}

fn mutate(file: &[u8], rng: &mut Rng) -> Vec<u8> {
    let n = u64::from_le_bytes(file[..8].try_into().unwrap()) as usize;
    let mut header = String::from_utf8(file[8..8 + n].to_vec()).unwrap();
    let mut data = file[8 + n..].to_vec();
    let mut raw_len: Option<u64> = None;
    for _ in 0..1 + rng.index(3) {
        match rng.index(7) {
            0 | 1 => {
                // A number in the header (shape, offset) replaced.
                let digits: Vec<usize> = header.char_indices().filter(|c| c.1.is_ascii_digit()).map(|c| c.0).collect();
                if let Some(&i) = digits.get(rng.index(digits.len().max(1))) {
                    let v = ["0", "1", "7", "4000000000", "18446744073709551615", "", "-1"][rng.index(7)];
                    header.replace_range(i..i + 1, v);
                }
            }
            2 => {
                let swaps = [
                    ("F32", "F16"),
                    ("hidden.1", "hidden.5"),
                    ("hidden.0.weight", "hidden.0.w"),
                    ("\"out.", "\"value."),
                    ("advantage", "advantag"),
                    ("[3,", "[],"),
                    ("relu", "tanh"),
                    ("linear", "dueling-mean"),
                ];
                let (a, b) = swaps[rng.index(swaps.len())];
                header = header.replacen(a, b, 1);
            }
            3 if !data.is_empty() => {
                let i = rng.index(data.len());
                data[i] = rng.next_u64() as u8;
            }
            4 => data.truncate(rng.index(data.len() + 1)),
            5 => raw_len = Some([0, 1, 7, n as u64 + 8, u64::MAX, 1 << 40][rng.index(6)]),
            _ => {
                let i = rng.index(header.len().max(1)).min(header.len());
                if header.is_char_boundary(i) {
                    header.insert(i, ['{', '}', ',', '"', ' ', ']'][rng.index(6)]);
                }
            }
        }
    }
    while !header.len().is_multiple_of(8) {
        header.push(' ');
    }
    let mut out = raw_len.unwrap_or(header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(&data);
    out
}

#[test]
fn fuzzed_policy_files_never_panic() {
    let seconds: f64 = std::env::var("ESRL_FUZZ_SECONDS").ok().and_then(|v| v.parse().ok()).unwrap_or(3.0);
    let seeds = seed_files();
    for s in &seeds {
        assert!(from_safetensors(s).is_ok());
    }
    let mut rng = Rng::seed_from_u64(11);
    let started = std::time::Instant::now();
    let (mut tried, mut loaded) = (0u64, 0u64);
    while started.elapsed().as_secs_f64() < seconds {
        let bytes = mutate(&seeds[rng.index(seeds.len())], &mut rng);
        let r = catch_unwind(AssertUnwindSafe(|| match from_safetensors(&bytes) {
            Ok((net, _)) => {
                let x = vec![0.5f32; net.n_in()];
                let out = net.forward_one(&x, &mut Default::default()).to_vec();
                assert_eq!(out.len(), net.n_out());
                true
            }
            Err(_) => false,
        }));
        match r {
            Ok(ok) => loaded += ok as u64,
            Err(_) => {
                panic!("case {tried} panicked; header: {:?}", String::from_utf8_lossy(&bytes[8.min(bytes.len())..]))
            }
        }
        tried += 1;
    }
    eprintln!("fuzzed {tried} policy files in {seconds} s, {loaded} loaded");
    assert!(tried > 0);
}
