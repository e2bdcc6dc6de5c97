//! MiniGrid through the whole pipeline: the JSON-lines commands, training with stages,
//! statistical checking, heat maps, and the refusal of exact analysis.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn esrl(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_esrl")).args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn pipe(args: &[&str], input: &str) -> String {
    let mut child = Command::new(env!("CARGO_BIN_EXE_esrl"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
    String::from_utf8(child.wait_with_output().unwrap().stdout).unwrap()
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("esrl-mg-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

const STATE: &str = r#"{"agent":[1,1],"dir":2,"obstacles":[[5,5],[6,6],[7,1],[9,3],[10,5],[13,2]],"steps":3}"#;

#[test]
fn sampled_transitions_and_observations_as_json_lines() {
    // Facing west at (1,1): the wall is ahead, forward crashes whatever the obstacles do.
    let out = pipe(
        &["env", "transitions", "--env", "minigrid", "--samples", "3"],
        &format!("{{\"state\":{STATE},\"action\":2}}\n"),
    );
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let samples = v["samples"].as_array().unwrap();
    assert_eq!(samples.len(), 3);
    for smp in samples {
        assert_eq!(smp["status"], "crash");
        assert_eq!(smp["reward"], -1.0);
        assert_eq!(smp["state"]["agent"], serde_json::json!([1, 1]));
        assert_eq!(smp["state"]["steps"], 4);
        // Every obstacle moved to one of its eight neighbours.
        let before: Vec<[i64; 2]> = serde_json::from_str(r#"[[5,5],[6,6],[7,1],[9,3],[10,5],[13,2]]"#).unwrap();
        for (k, o) in smp["state"]["obstacles"].as_array().unwrap().iter().enumerate() {
            let (x, y) = (o[0].as_i64().unwrap(), o[1].as_i64().unwrap());
            assert!(
                (x - before[k][0]).abs() <= 1
                    && (y - before[k][1]).abs() <= 1
                    && (x, y) != (before[k][0], before[k][1])
            );
        }
    }
    // Same seed, same samples.
    let again = pipe(
        &["env", "transitions", "--env", "minigrid", "--samples", "3"],
        &format!("{{\"state\":{STATE},\"action\":2}}\n"),
    );
    assert_eq!(out, again);
    let obs = pipe(&["env", "observe", "--env", "minigrid"], &format!("{{\"state\":{STATE}}}\n"));
    let v: serde_json::Value = serde_json::from_str(obs.trim()).unwrap();
    let o = v["obs"].as_array().unwrap();
    assert_eq!(o.len(), 385);
    // Agent at x=1, y=1: index (1*8+1)*3 = 27 holds (10, 0, dir 2); the counter is last.
    assert_eq!((o[27].as_f64(), o[28].as_f64(), o[29].as_f64()), (Some(10.0), Some(0.0), Some(2.0)));
    assert_eq!(o[384].as_f64(), Some(3.0));
    let bad = pipe(
        &["env", "transitions", "--env", "minigrid"],
        "{\"state\":{\"agent\":[0,0],\"dir\":0,\"obstacles\":[]},\"action\":2}\n",
    );
    assert!(bad.contains("error"), "{bad}");
}

#[test]
fn train_with_epr_stages_then_check_statistically() {
    let d = dir("train");
    let (ok, _, err) = esrl(&[
        "train",
        "--env",
        "minigrid",
        "--algo",
        "dqn",
        "--stages",
        "epr",
        "--objective",
        "goal",
        "--set",
        "stages.pretrain=40",
        "--set",
        "stages.interval=30",
        "--set",
        "stages.count=2",
        "--set",
        "stages.eps=0.2",
        "--set",
        "hidden=[32,32]",
        "--out",
        s(&d),
        "--quiet",
        "--no-check",
    ]);
    assert!(ok, "{err}");
    assert!(err.contains("EPR^G_DQN"), "{err}");
    let cfg = std::fs::read_to_string(d.join("config.toml")).unwrap();
    assert!(
        cfg.contains("env = \"minigrid\"")
            && cfg.contains("map = \"zigzag\"")
            && cfg.contains("lr = 0.0001")
            && cfg.contains("episodes = 100"),
        "{cfg}"
    );
    assert!(d.join("stages/stage-02/evaluation.png").exists());
    let out = d.join("check");
    let (ok, _, err) = esrl(&["check", s(&d), "--property", "goal", "--eps", "0.2", "--out", s(&out), "--quiet"]);
    assert!(ok, "{err}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(r["regions"].as_array().unwrap().len(), 71);
    assert_eq!(r["task"]["method"], "betting");
    assert!(out.join("heatmap-goal.png").exists());
    std::fs::remove_file(out.join("heatmap-goal.png")).unwrap();
    let (ok, _, err) = esrl(&["plot", "heatmap", s(&out.join("results.json"))]);
    assert!(ok, "plot heatmap on MiniGrid results: {err}");
    assert!(out.join("heatmap-goal.png").exists());
    let (ok, _, err) = esrl(&["check", s(&d), "--method", "exact", "--quiet"]);
    assert!(!ok && err.contains("finite environment"), "{err}");
    let (ok, _, err) = esrl(&["export-chain", s(&d), "--out", s(&dir("chain"))]);
    assert!(!ok && err.contains("finite environment"), "{err}");
    let (ok, _, err) =
        esrl(&["train", "--env", "minigrid", "--set", "obstacles=80", "--out", s(&dir("bad")), "--quiet"]);
    assert!(!ok && err.contains("at most 12"), "{err}");
}

/// The rules against the Farama `minigrid` package itself: observations identical, successor
/// distributions equal within 5 standard errors (`scripts/minigrid_crosscheck.py`).
#[test]
fn farama_minigrid_agrees_with_our_rules() {
    if !common::python_has("minigrid") {
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/minigrid_crosscheck.py");
    let out = Command::new("python3")
        .arg(&script)
        .args([env!("CARGO_BIN_EXE_esrl"), "--states", "12", "--samples", "1500"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("observations identical"), "{stdout}");
}
