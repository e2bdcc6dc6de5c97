//! The betting confidence sequences against the `confseq` package (`scripts/confseq_check.py`):
//! on the same streams, for confseq's own default bets and for the width-tuned bets of
//! `--method betting`, the gamblers' capitals agree within 1e-9 and every interval lies
//! within confseq's grid step of its `hedged_cs` / `betting_cs`. Needs python3 with confseq's betting code
//! (the script's help says how); skipped without it unless `ESRL_PYTHON_TESTS` is set.

use esrl_check::betting::{Bets, BettingCs};
use esrl_env::{Purpose, Rng};
use std::path::Path;
use std::process::Command;

/// A named law of samples in [0, 1], drawn from one uniform number.
type Law = (&'static str, fn(f64) -> f64);

#[test]
fn capitals_and_intervals_agree_with_confseq() {
    let alpha = 0.05;
    let grid: Vec<f64> = (0..=20).map(|i| i as f64 / 20.0).collect();
    let laws: [Law; 6] = [
        ("bernoulli-0.3", |u| (u < 0.3) as u8 as f64),
        ("bernoulli-0.02", |u| (u < 0.02) as u8 as f64),
        ("bernoulli-0.97", |u| (u < 0.97) as u8 as f64),
        ("zeros", |_| 0.0),
        ("uniform-squared", |u| u * u),
        ("narrow", |u| 0.5 + 0.1 * (u - 0.5)),
    ];
    let width = Bets::Width { eps: 0.05, share: 0.8 };
    let mut streams = Vec::new();
    for (k, ((name, draw), bets)) in laws.iter().flat_map(|l| [(l, Bets::Anytime), (l, width)]).enumerate() {
        let mut rng = Rng::stream(17, Purpose::Evaluation, k as u64, 0);
        let mut cs = BettingCs::with_bets(alpha, bets);
        let (mut xs, mut lo, mut hi) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..250 {
            let x = draw(rng.uniform());
            cs.push(x);
            xs.push(x);
            let (l, u) = cs.interval();
            lo.push(l);
            hi.push(u);
        }
        // The log-capitals after every sample, for every candidate on the grid.
        let path = |m: f64, above: bool| -> Vec<f64> {
            let mut c = BettingCs::with_bets(alpha, bets);
            xs.iter()
                .map(|&x| {
                    c.push(x);
                    if above {
                        c.log_capital_above(m)
                    } else {
                        c.log_capital_below(m)
                    }
                })
                .collect()
        };
        let log_above: Vec<Vec<f64>> = grid.iter().map(|&m| path(m, true)).collect();
        let log_below: Vec<Vec<f64>> = grid.iter().map(|&m| path(m, false)).collect();
        let bets = match bets {
            Bets::Anytime => serde_json::json!({ "kind": "anytime" }),
            Bets::Width { eps, share } => serde_json::json!({ "kind": "width", "eps": eps, "share": share }),
        };
        streams.push(serde_json::json!({
            "name": name, "bets": bets, "x": xs, "lo": lo, "hi": hi, "log_above": log_above, "log_below": log_below,
        }));
    }
    let data = serde_json::json!({ "alpha": alpha, "breaks": 1000, "grid": grid, "streams": streams });
    let dir = std::env::temp_dir().join(format!("esrl-confseq-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("streams.json");
    std::fs::write(&file, serde_json::to_string(&data).unwrap()).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/confseq_check.py");
    let out = Command::new("python3").arg(&script).arg(&file).output().expect("python3 runs");
    std::fs::remove_dir_all(&dir).ok();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    if out.status.code() == Some(3) {
        assert!(std::env::var_os("ESRL_PYTHON_TESTS").is_none(), "ESRL_PYTHON_TESTS is set: {text}");
        eprintln!("skipped: {text}");
        return;
    }
    assert!(out.status.success(), "{text}");
    assert!(text.contains("confseq agrees"), "{text}");
    eprintln!("{text}");
}
