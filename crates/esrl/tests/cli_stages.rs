//! `esrl train --stages` and `esrl compare` end to end.

use std::path::{Path, PathBuf};
use std::process::Command;

fn esrl(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_esrl")).args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("esrl-stages-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

const SMALL: [&str; 6] = ["--set", "stages.pretrain=100", "--set", "stages.interval=50", "--set", "stages.count=2"];

#[test]
fn stages_write_their_files_and_compare_tabulates_variants() {
    let mut dirs = Vec::new();
    for (kind, seed) in [("none", "1"), ("none", "2"), ("eid", "1"), ("eid", "2"), ("epr", "1")] {
        let d = dir(&format!("{kind}-{seed}"));
        let mut args =
            vec!["train", "--map", "tiny", "--stages", kind, "--seed", seed, "--out", s(&d), "--quiet", "--no-check"];
        // No --episodes: baselines too train for M = P + N·L = 100 + 2·50.
        args.extend(SMALL);
        let (ok, _, err) = esrl(&args);
        assert!(ok, "{err}");
        if kind != "none" {
            for f in [
                "stage-01/stage.json",
                "stage-01/evaluation.csv",
                "stage-01/evaluation.png",
                "stage-02/distribution.svg",
                "summary.csv",
            ] {
                assert!(d.join("stages").join(f).exists(), "{kind}: {f}");
            }
            let summary = std::fs::read_to_string(d.join("stages/summary.csv")).unwrap();
            assert_eq!(summary.lines().count(), 3, "{summary}");
            let stage: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(d.join("stages/stage-01/stage.json")).unwrap()).unwrap();
            assert_eq!(stage["episode"], 100);
            let dist: f64 = stage["distribution"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).sum();
            assert!((dist - 1.0).abs() < 1e-9);
        }
        for f in ["intensity.csv", "intensity-starts.png", "intensity-used.svg"] {
            assert!(d.join(f).exists(), "{f}");
        }
        let intensity = std::fs::read_to_string(d.join("intensity.csv")).unwrap();
        let started: u64 =
            intensity.lines().skip(1).map(|l| l.split(',').nth(3).unwrap().parse::<u64>().unwrap()).sum();
        assert_eq!(started, 200, "every episode starts somewhere");
        dirs.push(d);
    }
    let meta = std::fs::read(dirs[2].join("policy.safetensors")).unwrap();
    assert!(String::from_utf8_lossy(&meta[..600]).contains("EID^G_DQN"));
    let out = dir("compare");
    let mut args = vec!["compare", "--out", s(&out)];
    args.extend(dirs.iter().map(|d| s(d)));
    let (ok, stdout, err) = esrl(&args);
    assert!(ok, "{err}");
    assert!(
        stdout.contains("| tiny | DQN | 2 |")
            && stdout.contains("| tiny | EID^G_DQN | 2 |")
            && stdout.contains("| tiny | EPR^G_DQN | 1 |"),
        "{stdout}"
    );
    let csv = std::fs::read_to_string(out.join("table.csv")).unwrap();
    // Three variants × five measures, and the map's optimum for the four it judges.
    assert_eq!(csv.lines().count(), 1 + 3 * 5 + 4);
    assert!(csv.contains("tiny,optimum,,goal_mean,") && stdout.contains("*optimum (value iteration)*"), "{csv}");
    for m in ["goal_mean", "goal_mean_selected", "return_mean", "return_variance", "return_mean_selected"] {
        assert!(out.join(format!("{m}.png")).exists() && out.join(format!("{m}.svg")).exists(), "{m}");
    }

    // Statistical comparisons keep each run's results in RUN/compare-cache/ and reuse them
    // for the same task and policy: a doctored cache entry shows up in the table, a new task
    // or --no-cache checks afresh.
    let stat = |extra: &[&str]| {
        let mut args = vec!["compare", "--method", "clopper-pearson", "--eps", "0.1", "--eps-return", "10"];
        args.extend_from_slice(extra);
        args.extend(["--quiet", "--out", s(&out), s(&dirs[0])]);
        let (ok, stdout, err) = esrl(&args);
        assert!(ok, "{err}");
        stdout
    };
    let first = stat(&[]);
    let cache: Vec<_> = std::fs::read_dir(dirs[0].join("compare-cache")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(cache.len(), 1);
    let original = std::fs::read_to_string(&cache[0]).unwrap();
    let doctored = |value: f64, lo: f64, hi: f64| {
        let mut c: serde_json::Value = serde_json::from_str(&original).unwrap();
        for r in c["results"].as_array_mut().unwrap() {
            r["goal"] = serde_json::json!({"value": value, "lo": lo, "hi": hi, "runs": 100});
        }
        std::fs::write(&cache[0], c.to_string()).unwrap();
    };
    doctored(0.123, 0.05, 0.2);
    assert!(stat(&[]).contains("| 0.1230 |"), "the cached results were not used");
    // An entry no check can give (a value outside its interval) is a miss: checked afresh.
    doctored(0.123, 0.5, 0.6);
    assert_eq!(stat(&[]), first, "an impossible cache entry was used");
    assert_eq!(stat(&["--no-cache"]), first, "--no-cache checks afresh, with the same seed");
    assert!(!stat(&["--kappa", "0.1"]).contains("| 0.1230 |"), "another task must not hit the cache");
    assert_eq!(std::fs::read_dir(dirs[0].join("compare-cache")).unwrap().count(), 2);
}

#[test]
fn default_run_directories_name_the_variant() {
    let cwd = dir("cwd");
    std::fs::create_dir_all(&cwd).unwrap();
    for kind in ["none", "eid"] {
        let mut args = vec!["train", "--map", "tiny", "--stages", kind, "--quiet", "--no-check"];
        args.extend(SMALL);
        let out = Command::new(env!("CARGO_BIN_EXE_esrl")).args(&args).current_dir(&cwd).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    // Variants of one seed never share (and overwrite) a directory.
    assert!(cwd.join("runs/tiny-dqn-seed1/policy.safetensors").exists());
    assert!(cwd.join("runs/tiny-eid-g-dqn-seed1/policy.safetensors").exists());
}

#[test]
fn impossible_stage_settings_are_refused() {
    let d = dir("bad");
    let (ok, _, err) =
        esrl(&["train", "--map", "tiny", "--algo", "dqnpr", "--stages", "epr", "--out", s(&d), "--quiet"]);
    assert!(!ok && err.contains("EPR replaces the TD priorities"), "{err}");
    let (ok, _, err) =
        esrl(&["train", "--map", "tiny", "--stages", "eid", "--episodes", "99", "--out", s(&d), "--quiet"]);
    assert!(!ok && err.contains("M = P + N·L"), "{err}");
    let (ok, _, err) =
        esrl(&["train", "--map", "tiny", "--stages", "eid", "--set", "stages.kappa=0", "--out", s(&d), "--quiet"]);
    assert!(!ok && err.contains("stages.kappa"), "{err}");
    let (ok, _, err) = esrl(&["train", "--map", "tiny", "--stages", "sometimes", "--out", s(&d), "--quiet"]);
    assert!(!ok && err.contains("sometimes"), "{err}");
}
