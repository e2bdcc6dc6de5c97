//! A sweep on a real Slurm cluster (the localhost cluster `.ci/slurm.sh` starts in CI): the
//! job array's runs, with tasks that reach their deadline and are requeued, are the runs the
//! local executor makes; and the overhead per run of the Slurm path. Runs when
//! `ESRL_SLURM_TESTS` is set (CI sets it after starting the daemons); elsewhere it says so
//! and passes.

use std::path::{Path, PathBuf};

use std::time::{Duration, Instant};

mod common;
use common::assert_same_run;
use common::{esrl_status as esrl, path_str as s};

/// Four runs; the two on barto-small take longer than a task's 3 s and are requeued.
const SWEEP: &str = r#"
[fixed]
"stages.pretrain" = 1000
"stages.interval" = 1000
"stages.count" = 2
checkpoint_every = 200
[axes]
map = ["tiny", "barto-small"]
stages = ["none", "eid"]
objective = ["goal"]
seed = [1]
"#;

const RUNS: [&str; 4] =
    ["tiny-dqn-seed1", "tiny-eid-g-dqn-seed1", "barto-small-dqn-seed1", "barto-small-eid-g-dqn-seed1"];

/// Waits (at most 5 minutes) until no run of the sweep is running or queued.
fn wait(file: &Path, out: &Path) -> String {
    let t = Instant::now();
    loop {
        let (code, text) = esrl(&["sweep", "status", s(file), "--out", s(out)]);
        // The summary line: "sweep s: 4 runs: 1 done, 2 running, 1 queued, ...".
        let busy = !(text.contains(", 0 running,") && text.contains(", 0 queued,"));
        if !busy || t.elapsed() > Duration::from_secs(300) {
            assert_eq!(code, 0, "{text}");
            return text;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn root() -> PathBuf {
    // The tasks run as the submitting user on this node: a temporary directory is shared.
    let d = std::env::temp_dir().join(format!("esrl-slurm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_slurm_job_array_makes_the_runs_the_local_executor_makes() {
    if std::env::var_os("ESRL_SLURM_TESTS").is_none() {
        eprintln!("skipped: ESRL_SLURM_TESTS is not set (CI starts a localhost Slurm and sets it)");
        return;
    }
    let root = root();
    let file = root.join("s.toml");
    std::fs::write(&file, SWEEP).unwrap();
    let (slurm, local) = (root.join("slurm"), root.join("local"));
    // Tasks of 60 s that stop 57 s early: every run longer than 3 s is requeued, resumed.
    let t = Instant::now();
    let (code, text) = esrl(&[
        "sweep",
        "submit",
        s(&file),
        "--out",
        s(&slurm),
        "--slurm",
        "--time",
        "00:01:00",
        "--stop-before",
        "57",
    ]);
    assert_eq!(code, 0, "{text}");
    assert!(text.contains("submitted job"), "{text}");
    let status = wait(&file, &slurm);
    eprintln!("slurm sweep with requeues: {:.1} s\n{status}", t.elapsed().as_secs_f64());
    assert!(status.contains("4 done"), "{status}");
    let logs: String = std::fs::read_dir(slurm.join("logs"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("slurm-"))
        .map(|e| std::fs::read_to_string(e.path()).unwrap())
        .collect();
    assert!(logs.contains("stopped before the time limit; requeueing"), "no task was requeued:\n{logs}");
    // The same sweep on the local executor gives the same files.
    let (code, text) = esrl(&["sweep", "run", s(&file), "--out", s(&local), "--quiet"]);
    assert_eq!(code, 0, "{text}");
    for name in RUNS {
        assert_same_run(&local.join("runs").join(name), &slurm.join("runs").join(name), name);
    }
    // Submitting a finished sweep submits nothing.
    let (code, text) =
        esrl(&["sweep", "submit", s(&file), "--out", s(&slurm), "--time", "00:01:00", "--stop-before", "57"]);
    assert!(code == 0 && text.contains("submitting 0"), "{text}");

    // The overhead of the Slurm path: the same runs one at a time without requeues, from
    // submission to the last record, minus the runs' own wall time.
    let serial = root.join("serial");
    let t = Instant::now();
    let (code, text) =
        esrl(&["sweep", "submit", s(&file), "--out", s(&serial), "--time", "00:10:00", "--max-parallel", "1"]);
    assert_eq!(code, 0, "{text}");
    let status = wait(&file, &serial);
    let wall = t.elapsed().as_secs_f64();
    assert!(status.contains("4 done"), "{status}");
    let mut own = 0.0;
    for name in RUNS {
        let rec: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(serial.join(".sweep/state").join(format!("{name}.json"))).unwrap(),
        )
        .unwrap();
        own += rec["seconds"].as_f64().unwrap();
    }
    eprintln!(
        "slurm overhead: {wall:.2} s from submission to the last of 4 serial runs, {own:.2} s in the runs: {:.2} s per run",
        (wall - own) / 4.0
    );
    let _ = std::fs::remove_dir_all(&root);
}
