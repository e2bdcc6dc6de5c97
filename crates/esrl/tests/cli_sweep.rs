//! `esrl sweep` end to end: a sweep's runs are the runs `esrl train` makes by hand, a sweep
//! killed or interrupted part-way continues to the same files, a failed run is reported and
//! does not stop the others, and a sweep file with a mistake is refused at its line.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::assert_same_run;
use common::{esrl_status as esrl, path_str as s};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("esrl-sweep-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Four runs on barto-small of about a second each (a stage every 500 episodes).
const SWEEP: &str = r#"
[fixed]
"stages.pretrain" = 500
"stages.interval" = 500
"stages.count" = 2
checkpoint_every = 100
[axes]
seed = [1, 2]
stages = ["none", "eid"]
objective = ["goal"]
map = ["barto-small"]
"#;

/// The runs of [`SWEEP`] as `esrl train` flags, by directory name.
fn by_hand() -> Vec<(String, Vec<String>)> {
    let mut v = Vec::new();
    for seed in [1, 2] {
        for (stages, slug) in [("none", "dqn"), ("eid", "eid-g-dqn")] {
            let mut args: Vec<String> = ["--map", "barto-small", "--seed", &seed.to_string(), "--stages", stages]
                .iter()
                .map(|x| x.to_string())
                .collect();
            if stages != "none" {
                args.extend(["--objective".into(), "goal".into()]);
            }
            for set in ["stages.pretrain=500", "stages.interval=500", "stages.count=2", "checkpoint_every=100"] {
                args.extend(["--set".into(), set.into()]);
            }
            v.push((format!("barto-small-{slug}-seed{seed}"), args));
        }
    }
    v
}

fn spawn_sweep(file: &Path, out: &Path) -> Child {
    use std::os::unix::process::CommandExt;
    Command::new(env!("CARGO_BIN_EXE_esrl"))
        .args(["sweep", "run", s(file), "--out", s(out), "--jobs", "2", "--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap()
}

/// The pids holding the run directories' locks under `out/runs`.
fn holders(out: &Path) -> Vec<i32> {
    let Ok(rd) = std::fs::read_dir(out.join("runs")) else { return Vec::new() };
    rd.flatten()
        .filter_map(|e| std::fs::read_to_string(e.path().join(".lock")).ok())
        .filter_map(|t| t.trim().parse().ok())
        .filter(|&pid: &i32| Path::new(&format!("/proc/{pid}")).exists())
        .collect()
}

fn kill(pid: i32, sig: &str) {
    let _ = Command::new("kill").args([sig, &pid.to_string()]).status();
}

/// Waits until some run has trained past its first checkpoint.
fn wait_for_checkpoint(out: &Path, child: &mut Child) {
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(60) {
        if child.try_wait().unwrap().is_some() {
            return;
        }
        let any = std::fs::read_dir(out.join("runs"))
            .map(|rd| rd.flatten().any(|e| e.path().join("checkpoint.bin").exists()))
            .unwrap_or(false);
        if any {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_sweep_makes_the_runs_train_makes_by_hand_even_when_killed_and_interrupted() {
    let root = dir("identity");
    let file = root.join("s.toml");
    std::fs::write(&file, SWEEP).unwrap();
    // The plan names the runs as `esrl train` names them by default.
    let (code, plan) = esrl(&["sweep", "plan", s(&file), "--out", s(&root.join("a"))]);
    assert_eq!(code, 0, "{plan}");
    for (name, _) in by_hand() {
        assert!(plan.contains(&name), "{name} not in the plan:\n{plan}");
    }
    // By hand.
    for (name, args) in by_hand() {
        let out = root.join("hand").join(&name);
        let mut a: Vec<&str> = vec!["train", "--quiet", "--out", s(&out)];
        a.extend(args.iter().map(String::as_str));
        let (code, text) = esrl(&a);
        assert_eq!(code, 0, "{text}");
    }
    // The sweep, killed with kill -9 (executor and runs) after a first checkpoint, then
    // interrupted with Ctrl-C, then run to the end.
    let out = root.join("a");
    let mut child = spawn_sweep(&file, &out);
    wait_for_checkpoint(&out, &mut child);
    let runs = holders(&out);
    kill(child.id() as i32, "-KILL");
    for pid in runs {
        kill(pid, "-KILL");
    }
    child.wait().unwrap();
    let t = Instant::now();
    while !holders(&out).is_empty() && t.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut child = spawn_sweep(&file, &out);
    std::thread::sleep(Duration::from_millis(700));
    kill(child.id() as i32, "-INT");
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    if status.code() != Some(0) {
        // Interrupted (the sweep may have been done already on a fast machine).
        assert_eq!(status.code(), Some(130), "{err}");
        assert!(err.contains("run the same command again"), "{err}");
    }
    let (code, status) = esrl(&["sweep", "status", s(&file), "--out", s(&out)]);
    assert_eq!(code, 0, "{status}");
    let (code, text) = esrl(&["sweep", "run", s(&file), "--out", s(&out), "--quiet"]);
    assert_eq!(code, 0, "{text}");
    let (code, status) = esrl(&["sweep", "status", s(&file), "--out", s(&out), "--all"]);
    assert!(code == 0 && status.contains("4 done"), "{status}");
    for (name, _) in by_hand() {
        assert_same_run(&root.join("hand").join(&name), &out.join("runs").join(&name), &name);
    }
    // A second run of a finished sweep does nothing; collect writes one table per map.
    let (code, text) = esrl(&["sweep", "run", s(&file), "--out", s(&out), "--quiet"]);
    assert!(code == 0 && text.contains("4 done before, 0 to run"), "{text}");
    let (code, text) = esrl(&["sweep", "collect", s(&file), "--out", s(&out), "--quiet"]);
    assert_eq!(code, 0, "{text}");
    let table = std::fs::read_to_string(out.join("collect/barto-small/table.csv")).unwrap();
    assert!(table.contains("EID^G_DQN") && table.contains("DQN"), "{table}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_failed_run_is_reported_with_its_log_and_the_others_go_on() {
    let root = dir("failed");
    let file = root.join("s.toml");
    std::fs::write(&file, "[fixed]\nepisodes = 200\n[axes]\nmap = [\"tiny\"]\nseed = [1, 2, 3]\n").unwrap();
    let out = root.join("out");
    // Something that is not a run directory stands where run 2 goes: train refuses it.
    let blocked = out.join("runs/tiny-dqn-seed2");
    std::fs::create_dir_all(&blocked).unwrap();
    std::fs::write(blocked.join("notes.txt"), "mine").unwrap();
    let (code, text) = esrl(&["sweep", "run", s(&file), "--out", s(&out), "--quiet"]);
    assert_eq!(code, 1, "{text}");
    assert!(text.contains("FAILED   tiny-dqn-seed2") && text.contains("neither empty nor a run directory"), "{text}");
    assert!(text.contains("2 of 3 runs done, 1 failed"), "{text}");
    let (code, status) = esrl(&["sweep", "status", s(&file), "--out", s(&out)]);
    assert!(code == 0 && status.contains("failed") && status.contains("tiny-dqn-seed2.log"), "{status}");
    // Skipped until asked for; then it runs.
    let (code, text) = esrl(&["sweep", "run", s(&file), "--out", s(&out), "--quiet"]);
    assert!(code == 1 && text.contains("skipping 1 runs that failed before"), "{text}");
    std::fs::remove_file(blocked.join("notes.txt")).unwrap();
    let (code, text) = esrl(&["sweep", "run", s(&file), "--out", s(&out), "--quiet", "--retry-failed"]);
    assert_eq!(code, 0, "{text}");
    assert!(std::fs::read_to_string(out.join("notes.txt")).is_err());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn sweep_files_with_mistakes_are_refused_at_their_line_before_any_run() {
    let root = dir("mistakes");
    let cases: [(&str, &str); 7] = [
        ("[fixed]\n\"dqn.lrr\" = 0.1\n[axes]\nseed = [1]\n", "s.toml:2: [fixed] dqn.lrr"),
        ("[axes]\nseed = [1]\nalgo = [\"dqn\", \"dqm\"]\n", "s.toml:3: axis algo = \"dqm\""),
        ("[axes]\nseed = [1]\n\"dqn.lr\" = [0.001, -1.0]\n", "s.toml:3: axis dqn.lr = -1.0"),
        (
            "[axes]\nseed = [1]\nstages = [\"eid\"]\nobjective = [\"goal\", \"gaol\"]\n",
            "s.toml:4: axis objective = \"gaol\"",
        ),
        ("[axes]\nseed = [1]\nmap = [\"maze\", \"nowhere\"]\n", "s.toml:3: axis map = \"nowhere\""),
        ("[axes]\nseed = [1]\nmap = [\"maze\", \"ROOT/maze.track\"]\n", "would both be named maze-dqn-seed1"),
        ("[axes]\nseed = [1]\n[fixed]\nepisodes = -5\n", "s.toml:4: [fixed] episodes"),
    ];
    std::fs::write(root.join("maze.track"), "dim: 3 3\nxxx\nsg.\nxxx\n").unwrap();
    for (text, want) in cases {
        let file = root.join("s.toml");
        std::fs::write(&file, text.replace("ROOT", s(&root))).unwrap();
        let out = root.join("out");
        let (code, msg) = esrl(&["sweep", "run", s(&file), "--out", s(&out)]);
        let msg = msg.replace(&format!("{}/", root.display()), "");
        assert_eq!(code, 1, "{text}: {msg}");
        assert!(msg.contains(want), "{text}: wanted {want:?} in {msg}");
        assert!(!out.exists(), "{text}: a sweep directory was made before the plan was valid");
    }
    // run-one: an index beyond the plan, a plan that changed since submission.
    let file = root.join("s.toml");
    std::fs::write(&file, "[fixed]\nepisodes = 50\n[axes]\nmap = [\"tiny\"]\nseed = [1, 2]\n").unwrap();
    let out = root.join("out");
    let (code, msg) = esrl(&["sweep", "run-one", s(&file), "--out", s(&out), "--index", "2"]);
    assert!(code == 1 && msg.contains("runs 0 to 1"), "{msg}");
    let (code, msg) =
        esrl(&["sweep", "run-one", s(&file), "--out", s(&out), "--index", "0", "--expect", "0123456789abcdef"]);
    assert!(code == 77 && msg.contains("changed since this task was started"), "{msg}");
    // A run trained with other settings than the file now gives is not resumed into them.
    let (code, msg) = esrl(&["sweep", "run-one", s(&file), "--out", s(&out), "--index", "0"]);
    assert_eq!(code, 0, "{msg}");
    std::fs::write(out.join(".sweep/state/tiny-dqn-seed1.json"), "{}").unwrap();
    std::fs::write(&file, "[fixed]\nepisodes = 60\n[axes]\nmap = [\"tiny\"]\nseed = [1, 2]\n").unwrap();
    let (code, msg) = esrl(&["sweep", "run-one", s(&file), "--out", s(&out), "--index", "0"]);
    assert!(code == 1 && msg.contains("trained with other settings"), "{msg}");
    // Slurm options are checked before anything is written.
    let (code, msg) = esrl(&["sweep", "submit", s(&file), "--out", s(&root.join("o2")), "--time", "1:2:3:4"]);
    assert!(code == 1 && msg.contains("expected HH:MM:SS"), "{msg}");
    let (code, msg) =
        esrl(&["sweep", "submit", s(&file), "--out", s(&root.join("o2")), "--time", "00:01:00", "--stop-before", "60"]);
    assert!(code == 1 && msg.contains("must be shorter than --time"), "{msg}");
    assert!(!root.join("o2").exists());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_dry_run_submission_writes_a_job_array_for_the_runs_not_done() {
    let root = dir("dry");
    let file = root.join("s.toml");
    std::fs::write(&file, "[fixed]\nepisodes = 50\n[axes]\nmap = [\"tiny\"]\nseed = { from = 1, to = 4 }\n").unwrap();
    let out = root.join("out");
    let (code, msg) = esrl(&["sweep", "run-one", s(&file), "--out", s(&out), "--index", "1"]);
    assert_eq!(code, 0, "{msg}");
    let (code, text) = esrl(&[
        "sweep",
        "submit",
        s(&file),
        "--out",
        s(&out),
        "--slurm",
        "--dry-run",
        "--time",
        "00:30:00",
        "--max-parallel",
        "2",
    ]);
    assert_eq!(code, 0, "{text}");
    assert!(text.contains("#SBATCH --array=0,2-3%2"), "{text}");
    assert!(text.contains("--deadline-seconds 1620"), "{text}");
    assert!(text.contains("sweep run-one"), "{text}");
    let _ = std::fs::remove_dir_all(&root);
}

/// Three runs of about a second each on barto-small, with stages.
const SLOW: &str = "[fixed]\n\"stages.pretrain\" = 1000\n\"stages.interval\" = 1000\n\"stages.count\" = 2\ncheckpoint_every = 200\nmap = \"barto-small\"\n[axes]\nstages = [\"eid\"]\nseed = [1, 2, 3]\n";

fn failed_records(out: &Path) -> usize {
    std::fs::read_dir(out.join(".sweep/state"))
        .map(|rd| {
            rd.flatten().filter(|e| std::fs::read_to_string(e.path()).unwrap_or_default().contains("failed")).count()
        })
        .unwrap_or(0)
}

#[test]
fn a_second_ctrl_c_stops_the_runs_without_marking_them_failed() {
    let root = dir("double-int");
    let file = root.join("s.toml");
    std::fs::write(&file, SLOW).unwrap();
    let out = root.join("out");
    let mut child = spawn_sweep(&file, &out);
    wait_for_checkpoint(&out, &mut child);
    kill(child.id() as i32, "-INT");
    std::thread::sleep(Duration::from_millis(20));
    kill(child.id() as i32, "-INT");
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130));
    assert_eq!(failed_records(&out), 0, "interrupted runs were recorded as failed");
    let (code, text) = esrl(&["sweep", "run", s(&file), "--out", s(&out), "--quiet"]);
    assert!(code == 0 && !text.contains("failed before"), "{text}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn an_edited_sweep_file_stops_the_sweep_and_finished_runs_are_checked_against_it() {
    let root = dir("edited");
    let file = root.join("s.toml");
    std::fs::write(&file, SLOW).unwrap();
    let out = root.join("out");
    let mut child = Command::new(env!("CARGO_BIN_EXE_esrl"))
        .args(["sweep", "run", s(&file), "--out", s(&out), "--jobs", "1", "--quiet"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_checkpoint(&out, &mut child);
    std::fs::write(&file, SLOW.replace("[1, 2, 3]", "[1, 2, 3, 4]")).unwrap();
    let done = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&done.stderr);
    // The first run may finish; the next one finds the file changed and the sweep stops.
    assert_eq!(done.status.code(), Some(1), "{text}");
    assert!(text.contains("changed while the sweep ran"), "{text}");
    assert_eq!(failed_records(&out), 0, "{text}");
    let (code, text) = esrl(&["sweep", "run", s(&file), "--out", s(&out), "--quiet"]);
    assert_eq!(code, 0, "{text}");
    // Now the schedule changes under finished runs: they are stale, not done.
    std::fs::write(
        &file,
        SLOW.replace("[1, 2, 3]", "[1, 2, 3, 4]").replace("\"stages.interval\" = 1000", "\"stages.interval\" = 500"),
    )
    .unwrap();
    let (code, plan) = esrl(&["sweep", "plan", s(&file), "--out", s(&out)]);
    assert!(code == 0 && plan.contains("stale"), "{plan}");
    for cmd in ["run", "collect"] {
        let (code, text) = esrl(&["sweep", cmd, s(&file), "--out", s(&out), "--quiet"]);
        assert!(code == 1 && text.contains("4 runs of") && text.contains("stages.interval"), "{cmd}: {text}");
    }
    let (_, status) = esrl(&["sweep", "status", s(&file), "--out", s(&out)]);
    assert!(status.contains("4 stale"), "{status}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_run_held_by_another_process_is_not_reported_as_done() {
    let root = dir("busy");
    let file = root.join("s.toml");
    std::fs::write(&file, "[fixed]\nepisodes = 100\n[axes]\nmap = [\"tiny\"]\nseed = [1, 2]\n").unwrap();
    let out = root.join("out");
    let run = out.join("runs/tiny-dqn-seed2");
    std::fs::create_dir_all(&run).unwrap();
    // Another process holds the run's lock (as a second executor or a Slurm task would).
    let mut holder = Command::new("flock").arg("--close").arg(run.join(".lock")).args(["sleep", "30"]).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let (code, text) = esrl(&["sweep", "run", s(&file), "--out", s(&out), "--quiet"]);
    assert!(code == 1 && text.contains("another process is training"), "{text}");
    let (_, status) = esrl(&["sweep", "status", s(&file), "--out", s(&out)]);
    assert!(status.contains("1 done, 1 running"), "{status}");
    let (code, status) = esrl(&["sweep", "status", s(&file), "--out", s(&out), "--wait", "--timeout", "1"]);
    assert_eq!(code, 2, "{status}");
    holder.kill().unwrap();
    holder.wait().unwrap();
    let (code, text) = esrl(&["sweep", "run", s(&file), "--out", s(&out), "--quiet"]);
    assert_eq!(code, 0, "{text}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_second_hostile_review_found_these() {
    let root = dir("review2");
    let file = root.join("s.toml");
    let refused = |text: &str, want: &str| {
        std::fs::write(&file, text).unwrap();
        let (code, msg) = esrl(&["sweep", "plan", s(&file)]);
        assert!(code == 1 && msg.contains(want), "{text}: wanted {want:?} in {msg}");
    };
    // One value written twice in two forms.
    refused("[axes]\nseed = [1]\n\"dqn.lr\" = [1, 1.0]\n", "have the same configuration");
    // An objective axis in a sweep without stages.
    refused("[fixed]\nepisodes = 100\n[axes]\nseed = [1]\nobjective = [\"goal\"]\n", "no run of this sweep has stages");
    // A run name too long for the file system.
    let long = root.join(format!("{}.track", "m".repeat(240)));
    std::fs::write(&long, "dim: 3 3\nxxx\nsg.\nxxx\n").unwrap();
    refused(&format!("[axes]\nseed = [1]\nmap = [{:?}]\n", s(&long)), "at most 200");
    // Deadlines beyond any time limit are refused by the parser, not by a panic.
    std::fs::write(&file, "[fixed]\nepisodes = 10\n[axes]\nmap = [\"tiny\"]\nseed = [1]\n").unwrap();
    let (code, msg) = esrl(&[
        "sweep",
        "run-one",
        s(&file),
        "--out",
        s(&root.join("o")),
        "--index",
        "0",
        "--deadline-seconds",
        "18446744073709551615",
    ]);
    assert!(code == 2 && msg.contains("--deadline-seconds"), "{msg}");
    // No time to save the checkpoint before the limit.
    let (code, msg) =
        esrl(&["sweep", "submit", s(&file), "--out", s(&root.join("o")), "--dry-run", "--stop-before", "0"]);
    assert!(code == 1 && msg.contains("--stop-before 0"), "{msg}");
    // A path a job script cannot carry.
    let spaced = root.join("with space");
    std::fs::create_dir_all(&spaced).unwrap();
    let (code, msg) = esrl(&["sweep", "submit", s(&file), "--out", s(&spaced.join("o")), "--dry-run"]);
    assert!(code == 1 && msg.contains("a Slurm job script cannot carry"), "{msg}");
    let _ = std::fs::remove_dir_all(&root);
}

/// The plan fingerprint `esrl sweep plan` prints ("(plan 0123456789abcdef)").
fn fingerprint(file: &Path) -> String {
    let (code, text) = esrl(&["sweep", "plan", s(file)]);
    assert_eq!(code, 0, "{text}");
    let at = text.find("(plan ").expect("the plan line names the fingerprint") + 6;
    text[at..at + 16].to_string()
}

#[test]
fn a_task_whose_sweep_file_is_briefly_broken_or_gone_stops_and_records_nothing() {
    let root = dir("broken-task");
    let file = root.join("s.toml");
    let good = "[fixed]\nepisodes = 20\n[axes]\nmap = [\"tiny\"]\nseed = [1, 2]\n";
    std::fs::write(&file, good).unwrap();
    let fp = fingerprint(&file);
    let out = root.join("out");
    let task = |file: &Path| {
        esrl(&["sweep", "run-one", s(file), "--out", s(&out), "--index", "0", "--expect", &fp, "--threads", "1"])
    };
    // Overwritten with a half-written file, then moved away: a changed plan (exit 77), so
    // `sweep run` stops the sweep instead of recording the run as failed.
    std::fs::write(&file, "[axes").unwrap();
    let (code, text) = task(&file);
    assert!(code == 77 && text.contains("cannot be used now") && text.contains("Nothing was recorded"), "{text}");
    std::fs::remove_file(&file).unwrap();
    let (code, text) = task(&file);
    assert!(code == 77 && text.contains("cannot be used now"), "{text}");
    assert!(!out.join(".sweep").exists() && !out.join("runs").exists(), "a task that cannot read its plan wrote state");
    // Restored, the same task trains its run.
    std::fs::write(&file, good).unwrap();
    let (code, text) = task(&file);
    assert_eq!(code, 0, "{text}");
    assert!(out.join("runs/tiny-dqn-seed1/policy.safetensors").exists());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_task_resolves_its_own_run_only() {
    // Run 3 (batch 4096 in a buffer of 2,000) is impossible, which `sweep plan` finds; a task
    // for run 0 does not resolve the others, so it trains (on a 100,000-run sweep, resolving
    // the whole plan cost each task seconds).
    let root = dir("one-run");
    let file = root.join("s.toml");
    std::fs::write(
        &file,
        "[fixed]\nepisodes = 20\nmap = \"tiny\"\n[axes]\n\"dqn.batch\" = [64, 4096]\n\"dqn.buffer_capacity\" = [100000, 2000]\n",
    )
    .unwrap();
    let (code, text) = esrl(&["sweep", "plan", s(&file)]);
    assert!(code == 1 && text.contains("run 3") && text.contains("dqn.buffer_capacity"), "{text}");
    let out = root.join("out");
    let (code, text) = esrl(&["sweep", "run-one", s(&file), "--out", s(&out), "--index", "0", "--threads", "1"]);
    assert_eq!(code, 0, "{text}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_done_run_whose_policy_was_deleted_is_trained_to_its_files_again() {
    let root = dir("deleted-policy");
    let file = root.join("s.toml");
    std::fs::write(&file, "[fixed]\nepisodes = 150\n[axes]\nmap = [\"tiny\"]\nseed = [1]\n").unwrap();
    let out = root.join("out");
    let (code, text) = esrl(&["sweep", "run", s(&file), "--out", s(&out), "--quiet"]);
    assert_eq!(code, 0, "{text}");
    let run = out.join("runs/tiny-dqn-seed1");
    let policy = std::fs::read(run.join("policy.safetensors")).unwrap();
    let results = std::fs::read(run.join("check/results.json")).unwrap();
    std::fs::remove_file(run.join("policy.safetensors")).unwrap();
    std::fs::remove_file(run.join("check/results.json")).unwrap();
    let (_, status) = esrl(&["sweep", "status", s(&file), "--out", s(&out)]);
    assert!(status.contains("1 stopped") && !status.contains("1 done"), "{status}");
    let (code, text) = esrl(&["sweep", "run", s(&file), "--out", s(&out), "--quiet"]);
    assert!(code == 0 && text.contains("1 of 1 runs done"), "{text}");
    // Resumed from its final checkpoint: the same bytes as before.
    assert_eq!(std::fs::read(run.join("policy.safetensors")).unwrap(), policy);
    let again = std::fs::read_to_string(run.join("check/results.json")).unwrap();
    assert_eq!(strip_times(&again), strip_times(&String::from_utf8(results).unwrap()));
    // A damaged policy (cut short) is written again too, and so is the best-window network.
    let best = std::fs::read(run.join("policy-best.safetensors")).unwrap();
    for (name, bytes) in [("policy.safetensors", &policy), ("policy-best.safetensors", &best)] {
        std::fs::write(run.join(name), &bytes[..bytes.len() / 2]).unwrap();
        // Status says what sweep run will do: the run is not done.
        let (_, status) = esrl(&["sweep", "status", s(&file), "--out", s(&out)]);
        assert!(status.contains("1 stopped") && status.contains("does not read back"), "{name}: {status}");
        let (code, text) = esrl(&["sweep", "run", s(&file), "--out", s(&out), "--quiet"]);
        assert!(code == 0 && text.contains("1 of 1 runs done"), "{name}: {text}");
        assert_eq!(&std::fs::read(run.join(name)).unwrap(), bytes, "{name}");
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// results.json without its lines that hold wall-clock times.
fn strip_times(text: &str) -> String {
    text.lines().filter(|l| !l.contains("seconds") && !l.contains("created")).collect::<Vec<_>>().join("\n")
}
