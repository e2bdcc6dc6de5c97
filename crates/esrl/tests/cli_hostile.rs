//! The binary against a careful and hostile user: killed runs, two writers, edited files,
//! crafted policies, absurd parameters. Each test reproduces a defect that once existed.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::metrics;

fn esrl(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_esrl")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("esrl-hostile-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `esrl train` on tiny for `episodes` episodes into `out`, plus `extra`.
fn train_args(out: &Path, episodes: u64, extra: &[&str]) -> Vec<String> {
    let mut v: Vec<String> =
        ["train", "--map", "tiny", "--episodes", &episodes.to_string(), "--out", s(out), "--quiet"]
            .iter()
            .map(|x| x.to_string())
            .collect();
    v.extend(extra.iter().map(|x| x.to_string()));
    v
}

fn run(args: &[String]) -> (bool, String) {
    esrl(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

/// The files of a finished run that must be bit-identical however it was interrupted.
fn assert_same_run(a: &Path, b: &Path, what: &str) {
    for f in [
        "policy.safetensors",
        "intensity.csv",
        "config.toml",
        "check/results.csv",
        "checkpoints/policy-0000150.safetensors",
    ] {
        let (x, y) = (std::fs::read(a.join(f)), std::fs::read(b.join(f)));
        assert!(x.is_ok() && y.is_ok(), "{what}: {f} missing");
        assert!(x.unwrap() == y.unwrap(), "{what}: {f} differs");
    }
    assert_eq!(metrics(a), metrics(b), "{what}: metrics differ");
    let tmp = walk(b).into_iter().filter(|p| p.file_name().unwrap().to_string_lossy().ends_with(".tmp")).count();
    assert_eq!(tmp, 0, "{what}: temporary files left");
}

fn walk(d: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(d).unwrap().flatten() {
        if e.file_type().unwrap().is_dir() {
            out.extend(walk(&e.path()));
        } else {
            out.push(e.path());
        }
    }
    out
}

#[test]
fn a_run_stopped_before_its_first_checkpoint_resumes_from_the_start() {
    let (full, part) = (dir("first-full"), dir("first-part"));
    let (ok, err) = run(&train_args(&full, 150, &[]));
    assert!(ok, "{err}");
    // A run directory as a kill before the first checkpoint leaves it: the config only
    // (plus whatever a killed write left).
    std::fs::create_dir_all(part.join("checkpoints")).unwrap();
    std::fs::copy(full.join("config.toml"), part.join("config.toml")).unwrap();
    std::fs::write(part.join(".metrics.csv.4242.tmp"), b"half").unwrap();
    let (ok, err) = run(&train_args(&part, 150, &[]));
    assert!(!ok && err.contains("--resume"), "{err}");
    let (ok, err) = esrl(&["train", "--resume", s(&part), "--quiet"]);
    assert!(ok && err.contains("no checkpoint yet"), "{err}");
    assert_same_run(&full, &part, "resumed from the start");
}

#[test]
fn a_finished_run_missing_its_final_files_is_completed_by_resume() {
    let (full, part) = (dir("final-full"), dir("final-part"));
    let (ok, err) = run(&train_args(&full, 150, &[]));
    assert!(ok, "{err}");
    let (ok, err) = run(&train_args(&part, 150, &[]));
    assert!(ok, "{err}");
    // As a kill right after the final checkpoint leaves it.
    for f in ["policy.safetensors", "intensity.csv", "intensity-starts.png"] {
        std::fs::remove_file(part.join(f)).unwrap();
    }
    std::fs::remove_dir_all(part.join("check")).unwrap();
    std::fs::write(part.join(".intensity.csv.77.tmp"), b"x").unwrap();
    let (ok, err) = esrl(&["train", "--resume", s(&part), "--quiet"]);
    assert!(ok && err.contains("complete"), "{err}");
    assert!(part.join("intensity-starts.png").exists());
    assert_same_run(&full, &part, "finished by resume");
    // And again: finishing is idempotent.
    let (ok, err) = esrl(&["train", "--resume", s(&part), "--quiet"]);
    assert!(ok, "{err}");
    assert_same_run(&full, &part, "finished twice");
}

/// Kills a training process at many moments (before the first checkpoint, between
/// checkpoints, while finishing) and resumes it until it completes: every run ends
/// bit-identical to an uninterrupted one.
#[test]
fn kill_at_any_moment_then_resume_gives_the_same_run() {
    let reference = dir("kill-ref");
    let extra = ["--set", "checkpoint_every=50", "--algo", "dqnpr"];
    let (ok, err) = run(&train_args(&reference, 150, &extra));
    assert!(ok, "{err}");
    // How long an uninterrupted run takes here, to spread the kill moments over it.
    let t0 = Instant::now();
    let probe = dir("kill-probe");
    assert!(run(&train_args(&probe, 150, &extra)).0);
    let total = t0.elapsed().as_secs_f64();
    let moments: Vec<f64> = if std::env::var_os("ESRL_SLOW_TESTS").is_some() {
        (0..16).map(|k| k as f64 / 15.0).collect()
    } else {
        vec![0.0, 0.2, 0.5, 0.8, 0.95]
    };
    for (k, frac) in moments.iter().enumerate() {
        let d = dir(&format!("kill-{k}"));
        let args = train_args(&d, 150, &extra);
        let mut child = Command::new(env!("CARGO_BIN_EXE_esrl"))
            .args(&args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_secs_f64(total * frac));
        let _ = child.kill();
        let _ = child.wait();
        // Resume (killing once more, half-way, on odd moments) until complete.
        for attempt in 0..6 {
            if !d.join("config.toml").exists() {
                // Killed before it wrote anything: the same command starts it.
                let (ok, err) = run(&args);
                assert!(ok, "moment {frac}: {err}");
                break;
            }
            if attempt == 0 && k % 2 == 1 {
                let mut c = Command::new(env!("CARGO_BIN_EXE_esrl"))
                    .args(["train", "--resume", s(&d), "--quiet"])
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap();
                std::thread::sleep(Duration::from_secs_f64(total * 0.3));
                let _ = c.kill();
                let _ = c.wait();
                continue;
            }
            let (ok, err) = esrl(&["train", "--resume", s(&d), "--quiet"]);
            assert!(ok, "moment {frac}: {err}");
            break;
        }
        assert_same_run(&reference, &d, &format!("killed at {frac:.2} of the run"));
    }
}

#[test]
fn a_second_writer_is_refused_with_the_holders_pid() {
    let d = dir("lock");
    let args = train_args(&d, 200_000, &["--no-check"]);
    let mut first = Command::new(env!("CARGO_BIN_EXE_esrl")).args(&args).stderr(Stdio::null()).spawn().unwrap();
    let waited = Instant::now();
    while !(d.join(".lock").exists() && d.join("config.toml").exists()) {
        assert!(waited.elapsed() < Duration::from_secs(20), "the first run never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    let pid = first.id().to_string();
    for second in [
        train_args(&d, 200_000, &["--force"]),
        vec!["train".into(), "--resume".into(), s(&d).into(), "--quiet".into()],
        train_args(&d, 100, &["--seed", "2", "--force"]),
    ] {
        let (ok, err) = run(&second);
        assert!(!ok && err.contains(&format!("in use by esrl process {pid}")), "{second:?}: {err}");
    }
    let (ok, err) = esrl(&["check", s(&d), "--quiet"]);
    assert!(!ok && err.contains(&format!("being trained by esrl process {pid}")) && !err.contains("--resume"), "{err}");
    first.kill().unwrap();
    first.wait().unwrap();
    // The lock dies with its holder: the run can be continued.
    let (ok, err) = esrl(&["train", "--resume", s(&d), "--stop-after", "5", "--quiet"]);
    assert!(ok, "{err}");
}

/// A finished 150-episode tiny run, shared by the checks below (each test its own copy).
fn finished_run(name: &str) -> PathBuf {
    let d = dir(name);
    let (ok, err) = run(&train_args(&d, 150, &["--no-check"]));
    assert!(ok, "{err}");
    d
}

#[test]
fn check_validates_the_runs_config_like_train_does() {
    let d = finished_run("cfg");
    let text = std::fs::read_to_string(d.join("config.toml")).unwrap();
    for (from, to, field) in [
        ("gamma = 0.99", "gamma = 2.0", "gamma"),
        ("horizon = 100", "horizon = -1", "horizon"),
        ("horizon = 100", "horizon = 3000000000", "horizon"),
        ("gamma = 0.99", "gamma = 0.99\nbogus = 1", "bogus"),
    ] {
        assert!(text.contains(from));
        std::fs::write(d.join("config.toml"), text.replacen(from, to, 1)).unwrap();
        let (ok, err) = esrl(&["check", s(&d), "--quiet"]);
        assert!(!ok && err.contains("config.toml") && err.contains(field), "{to}: {err}");
    }
}

/// Rewrites a policy file's metadata (the JSON header) with `edit`, as a deliberate edit
/// would: without the checksum, which the edit would fail ([`edit_keeping_checksum`]).
fn edit_metadata(src: &Path, dst: &Path, edit: impl Fn(&mut serde_json::Map<String, serde_json::Value>)) {
    edit_keeping_checksum(src, dst, |m| {
        m.remove("checksum");
        edit(m)
    })
}

/// Rewrites a policy file's metadata with `edit`, the checksum left as it was.
fn edit_keeping_checksum(src: &Path, dst: &Path, edit: impl Fn(&mut serde_json::Map<String, serde_json::Value>)) {
    let bytes = std::fs::read(src).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    edit(header["__metadata__"].as_object_mut().unwrap());
    let mut text = serde_json::to_string(&header).unwrap();
    while !text.len().is_multiple_of(8) {
        text.push(' ');
    }
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(text.as_bytes());
    out.extend_from_slice(&bytes[8 + n..]);
    std::fs::write(dst, out).unwrap();
}

#[test]
fn policy_metadata_is_validated_and_non_finite_weights_refused() {
    let d = finished_run("meta");
    let src = d.join("policy.safetensors");
    let f = d.join("edited.safetensors");
    for (key, value) in [
        ("horizon", "0"),
        ("horizon", "-1"),
        ("horizon", "abc"),
        ("gamma", "nan"),
        ("gamma", "inf"),
        ("gamma", "2.0"),
        ("activation", "tanh"),
        ("noise", "1.5"),
    ] {
        edit_metadata(&src, &f, |m| {
            m.insert(key.into(), value.into());
        });
        let (ok, err) = esrl(&["check", s(&f), "--quiet"]);
        assert!(!ok && err.contains(s(&f)) && err.contains(&format!("`{key}`")), "{key} = {value}: {err}");
    }
    // One weight set to infinity: refused, naming the tensor (was "mean NaN, exact").
    let bytes = std::fs::read(&src).unwrap();
    let (net, meta) = esrl_nn::from_safetensors(&bytes).unwrap();
    let mut bad = net.clone();
    let mut w = bad.weight(0).to_vec();
    w[3] = f32::INFINITY;
    bad.set_weight(0, &w);
    std::fs::write(&f, esrl_nn::to_safetensors(&bad, &meta)).unwrap();
    let (ok, err) = esrl(&["check", s(&f), "--quiet"]);
    assert!(!ok && err.contains("`hidden.0.weight`") && err.contains("finite"), "{err}");
    // A DQN policy edited to sample its actions was checked as a sampling policy (another
    // chain, another goal probability): the checksum refuses the edit, and without it the
    // algorithm does.
    edit_keeping_checksum(&src, &f, |m| {
        m.insert("action_rule".into(), "sample".into());
    });
    let (ok, err) = esrl(&["check", s(&f), "--quiet"]);
    assert!(!ok && err.contains("`checksum`") && err.contains("changed after esrl wrote it"), "{err}");
    for (rule, want) in [("sample", "disagrees with algorithm \"dqn\""), ("bogus", "give greedy or sample")] {
        edit_metadata(&src, &f, |m| {
            m.insert("action_rule".into(), rule.into());
        });
        let (ok, err) = esrl(&["check", s(&f), "--quiet"]);
        assert!(!ok && err.contains("action_rule") && err.contains(want), "{rule}: {err}");
    }
    // A weight byte flipped so that the weight stays finite: only the checksum tells.
    let mut flipped = std::fs::read(&src).unwrap();
    let last = flipped.len() - 2;
    flipped[last] ^= 0x01;
    std::fs::write(&f, &flipped).unwrap();
    let (ok, err) = esrl(&["check", s(&f), "--quiet"]);
    assert!(!ok && err.contains("`checksum`"), "{err}");
    // The run's own file passes.
    let (ok, err) = esrl(&["check", s(&src), "--quiet"]);
    assert!(ok, "{err}");
}

#[test]
fn json_lines_service_answers_an_open_pipe_and_survives_bad_bytes() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_esrl"))
        .args(["env", "transitions", "--map", "maze"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            if tx.send(line.unwrap()).is_err() {
                break;
            }
        }
    });
    // The README's interactive use: one query, stdin stays open, the reply must come.
    stdin.write_all(b"{\"state\": [27, 29, 0, 0], \"action\": 3}\n").unwrap();
    stdin.flush().unwrap();
    let reply = rx.recv_timeout(Duration::from_secs(10)).expect("no reply while stdin is open");
    assert!(reply.starts_with("{\"outcomes\":"), "{reply}");
    // Invalid UTF-8 gets an error line and the service goes on.
    stdin.write_all(b"\xff\xfe\n{\"state\": [27, 29, 0, 0], \"action\": 4}\n").unwrap();
    stdin.flush().unwrap();
    let err = rx.recv_timeout(Duration::from_secs(10)).unwrap();
    assert!(err.contains("\"error\"") && err.contains("line 2") && err.contains("UTF-8"), "{err}");
    let next = rx.recv_timeout(Duration::from_secs(10)).unwrap();
    assert!(next.starts_with("{\"outcomes\":"), "{next}");
    // A line of 8 MiB is answered with an error and skipped unread (a 1.5 GB line once
    // aborted the service under a memory limit, losing every later query).
    let mut long = vec![b'['; 8 << 20];
    long.extend_from_slice(b"\n{\"state\": [27, 29, 0, 0], \"action\": 4}\n");
    stdin.write_all(&long).unwrap();
    stdin.flush().unwrap();
    let err = rx.recv_timeout(Duration::from_secs(10)).unwrap();
    assert!(err.contains("line 4") && err.contains("longer than 1048576 bytes"), "{err}");
    let next = rx.recv_timeout(Duration::from_secs(10)).unwrap();
    assert!(next.starts_with("{\"outcomes\":"), "{next}");
    drop(stdin);
    assert!(child.wait().unwrap().success());
}

#[test]
fn every_results_file_reads_back() {
    // barto-small has no selected regions: the selected means are NaN, written as null.
    let d = dir("plot");
    let (ok, err) = esrl(&["train", "--map", "barto-small", "--episodes", "50", "--out", s(&d), "--quiet"]);
    assert!(ok, "{err}");
    let stat = d.join("stat");
    for out in [d.join("check"), stat.clone()] {
        if out == stat {
            let (ok, err) = esrl(&[
                "check",
                s(&d),
                "--method",
                "okamoto",
                "--eps",
                "0.2",
                "--eps-return",
                "40",
                "--out",
                s(&stat),
                "--quiet",
            ]);
            assert!(ok, "{err}");
        }
        let json = std::fs::read_to_string(out.join("results.json")).unwrap();
        assert!(json.contains("\"mean_selected\": null"), "{json}");
        let redrawn = d.join("redrawn");
        let (ok, err) = esrl(&["plot", "heatmap", s(&out.join("results.json")), "--out", s(&redrawn)]);
        assert!(ok, "{err}");
        for f in ["heatmap-goal.png", "heatmap-return.svg"] {
            assert_eq!(std::fs::read(out.join(f)).unwrap(), std::fs::read(redrawn.join(f)).unwrap(), "{f}");
        }
    }
}

#[test]
fn a_map_edited_between_stop_and_resume_is_refused() {
    let d = dir("edited-map");
    std::fs::create_dir_all(&d).unwrap();
    let map = d.join("m.track");
    let text = "dim: 5 5\n.....\n..xx.\ns.xg.\n..xx.\n.....\n";
    std::fs::write(&map, text).unwrap();
    let run_dir = d.join("run");
    let (ok, err) =
        esrl(&["train", "--map", s(&map), "--episodes", "100", "--stop-after", "50", "--out", s(&run_dir), "--quiet"]);
    assert!(ok, "{err}");
    for edited in [text.replacen(".....\n", "....x\n", 1), "dim: 4 5\n.....\n..xx.\ns.xg.\n..xx.\n".to_string()] {
        std::fs::write(&map, &edited).unwrap();
        let (ok, err) = esrl(&["train", "--resume", s(&run_dir), "--quiet"]);
        assert!(!ok && err.contains("was the map or layout file edited"), "{err}");
    }
    std::fs::write(&map, text).unwrap();
    let (ok, err) = esrl(&["train", "--resume", s(&run_dir), "--quiet", "--no-check"]);
    assert!(ok, "{err}");
}

#[test]
fn absurd_check_parameters_are_refused_before_any_work() {
    let d = finished_run("absurd");
    let t0 = Instant::now();
    let (ok, err) = esrl(&["check", s(&d), "--method", "okamoto", "--eps", "1e-6", "--quiet"]);
    assert!(!ok && err.contains("--max-steps") && err.contains("simulated steps"), "{err}");
    let (ok, err) = esrl(&["check", s(&d), "--method", "okamoto", "--eps", "1e-4", "--quiet"]);
    assert!(!ok && err.contains("--max-steps"), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(10), "refusing took {:?}", t0.elapsed());
    for t in ["0", "100000"] {
        let (ok, err) = esrl(&["check", s(&d), "--method", "okamoto", "--eps", "0.1", "--threads", t, "--quiet"]);
        assert!(!ok && err.contains(&format!("--threads {t}")), "{err}");
    }
    let (ok, err) = esrl(&["check", s(&d), "--max-states", "10", "--quiet"]);
    assert!(!ok && err.contains("more than 10 reachable states") && err.contains("--max-states"), "{err}");
    // Stage settings that would take hours fail before the first episode.
    let e = dir("absurd-stages");
    let small = ["--set", "stages.pretrain=50", "--set", "stages.interval=25", "--set", "stages.count=2"];
    let (ok, err) = run(&train_args(&e, 100, &[&small[..], &["--stages", "eid", "--set", "stages.eps=1e-6"]].concat()));
    assert!(!ok && err.contains("stages") && !e.join("metrics.csv").exists(), "{err}");
    let (ok, err) =
        run(&train_args(&e, 100, &[&small[..], &["--stages", "eid", "--set", "stages.method=okamotoo"]].concat()));
    assert!(!ok && err.contains("okamotoo") && !e.join("metrics.csv").exists(), "{err}");
}

#[test]
fn compare_refuses_a_run_given_twice_and_works_without_a_writable_cache() {
    let d = finished_run("twice");
    let out = dir("twice-out");
    let other = format!("{}/", s(&d));
    let (ok, err) = esrl(&["compare", s(&d), &other, "--out", s(&out), "--quiet"]);
    assert!(!ok && err.contains("given twice"), "{err}");
    // The cache cannot be written (a file where its folder belongs): noted, not fatal.
    std::fs::write(d.join("compare-cache"), b"not a folder").unwrap();
    let (ok, err) = esrl(&[
        "compare",
        s(&d),
        "--method",
        "okamoto",
        "--eps",
        "0.2",
        "--eps-return",
        "40",
        "--out",
        s(&out),
        "--quiet",
    ]);
    assert!(ok && err.contains("not cached"), "{err}");
    assert!(out.join("table.csv").exists());
}

#[test]
fn errors_name_the_file_once_and_small_inputs_are_checked() {
    let d = dir("small");
    std::fs::create_dir_all(&d).unwrap();
    let bad = d.join("bad.track");
    std::fs::write(&bad, "dim: 2 3\n.sg\n.q.\n").unwrap();
    let (ok, err) = esrl(&["map", "show", s(&bad)]);
    assert!(!ok && err.matches("unknown cell character").count() == 1, "{err}");
    let (ok, err) = esrl(&["map", "show", s(&d)]);
    assert!(!ok && err.matches("not a regular file").count() == 1, "{err}");
    std::fs::write(&bad, "dimension: 2 3\n.sg\n...\n").unwrap();
    let (ok, err) = esrl(&["map", "show", s(&bad)]);
    assert!(!ok && err.contains("bad.track:1:1") && err.contains("dim: HEIGHT WIDTH"), "{err}");
    let (ok, err) = run(&train_args(&d.join("r"), 10, &["--seed", "9223372036854775808"]));
    assert!(!ok && err.contains("--seed") && err.contains("9223372036854775807"), "{err}");
    // An output that cannot be written names its path.
    let file = d.join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let (ok, err) = esrl(&["map", "show", "tiny", "--png", s(&file.join("m.png"))]);
    assert!(!ok && err.contains(s(&file.join("m.png"))), "{err}");
}

#[test]
fn time_based_checkpoints_resume_to_the_same_policy() {
    let (reference, timed) = (dir("timed-ref"), dir("timed"));
    let (ok, err) = run(&train_args(&reference, 150, &["--no-check"]));
    assert!(ok, "{err}");
    // Episode checkpoints off, a time-based one at every episode (1 µs apart).
    let timed_args = ["--no-check", "--set", "checkpoint_every=0", "--set", "checkpoint_minutes=0.00000001"];
    let mut child = Command::new(env!("CARGO_BIN_EXE_esrl"))
        .args(train_args(&timed, 150, &timed_args))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let waited = Instant::now();
    while !timed.join("checkpoint.bin").exists() {
        assert!(waited.elapsed() < Duration::from_secs(20), "no time-based checkpoint was written");
        std::thread::sleep(Duration::from_millis(1));
    }
    let _ = child.kill();
    let _ = child.wait();
    let (ok, err) = esrl(&["train", "--resume", s(&timed), "--quiet", "--no-check"]);
    assert!(ok, "{err}");
    assert_eq!(
        std::fs::read(reference.join("policy.safetensors")).unwrap(),
        std::fs::read(timed.join("policy.safetensors")).unwrap()
    );
    assert_eq!(metrics(&reference), metrics(&timed));
    // Time-based checkpoints write no policy snapshots: checkpoints/ holds the final one only.
    let snapshots: Vec<_> = std::fs::read_dir(timed.join("checkpoints")).unwrap().collect();
    assert_eq!(snapshots.len(), 1);
}

#[test]
fn force_and_restart_touch_only_run_directories_and_esrls_own_files() {
    let d = dir("not-a-run");
    std::fs::create_dir_all(d.join("sub")).unwrap();
    std::fs::write(d.join("thesis.tex"), b"important").unwrap();
    let (ok, err) = run(&train_args(&d, 10, &["--force"]));
    assert!(!ok && err.contains("neither empty nor a run directory"), "{err}");
    assert!(d.join("thesis.tex").exists() && d.join("sub").exists());
    // A run directory with a user's notes: restarting it keeps them.
    let r = dir("notes-run");
    let (ok, err) = run(&train_args(&r, 60, &["--no-check"]));
    assert!(ok, "{err}");
    std::fs::write(r.join("notes.txt"), b"mine").unwrap();
    std::fs::remove_file(r.join("checkpoint.bin")).unwrap();
    let (ok, err) = esrl(&["train", "--resume", s(&r), "--quiet", "--no-check"]);
    assert!(ok, "{err}");
    let (ok, err) = run(&train_args(&r, 60, &["--no-check", "--force"]));
    assert!(ok, "{err}");
    assert_eq!(std::fs::read(r.join("notes.txt")).unwrap(), b"mine");
}

#[test]
fn every_method_and_command_bounds_its_work_and_memory() {
    let d = finished_run("bounds");
    for m in ["wilson", "chow-robbins", "clopper-pearson", "bernstein"] {
        let t0 = Instant::now();
        let (ok, err) = esrl(&["check", s(&d), "--method", m, "--eps", "1e-7", "--eps-return", "1e-5", "--quiet"]);
        assert!(!ok && err.contains("--max-steps"), "{m}: {err}");
        assert!(t0.elapsed() < Duration::from_secs(10), "{m} took {:?}", t0.elapsed());
    }
    let e = dir("bounds-stages");
    let small = ["--set", "stages.pretrain=50", "--set", "stages.interval=25", "--set", "stages.count=2"];
    let (ok, err) = run(&train_args(
        &e,
        100,
        &[&small[..], &["--stages", "eid", "--set", "stages.method=wilson", "--set", "stages.eps=1e-6"]].concat(),
    ));
    assert!(!ok && err.contains("stages"), "{err}");
    // Exact analysis: the chain's size and its backward induction are bounded too.
    let (ok, err) = esrl(&["check", s(&d), "--max-steps", "100", "--quiet"]);
    assert!(!ok && err.contains("state updates") && err.contains("--max-steps"), "{err}");
    let (ok, err) = esrl(&["export-chain", s(&d), "--max-states", "10", "--out", s(&d.join("chain"))]);
    assert!(!ok && err.contains("more than 10 reachable states"), "{err}");
    // Networks of absurd size are refused before anything is allocated.
    for hidden in ["[100000000]", "[10000,10000]"] {
        let (ok, err) = run(&train_args(&dir("huge-net"), 10, &["--set", &format!("hidden={hidden}")]));
        assert!(!ok && err.contains("`hidden`"), "{hidden}: {err}");
    }
    let (_, err, ok) = {
        let out = Command::new(env!("CARGO_BIN_EXE_esrl"))
            .args(["env", "transitions", "--env", "minigrid", "--samples", "4294967295"])
            .stdin(Stdio::null())
            .output()
            .unwrap();
        ((), String::from_utf8_lossy(&out.stderr).into_owned(), out.status.success())
    };
    assert!(!ok && err.contains("--samples"), "{err}");
}

#[test]
fn devices_and_pipes_are_refused_as_input_files() {
    let d = finished_run("devices");
    let (ok, err) = esrl(&["check", "/dev/zero", "--map", "tiny", "--quiet"]);
    assert!(!ok && err.contains("not a regular file"), "{err}");
    let (ok, err) = esrl(&["map", "show", "/dev/zero"]);
    assert!(!ok && err.contains("not a regular file"), "{err}");
    let (ok, err) = esrl(&["train", "/dev/zero", "--quiet", "--out", s(&dir("dev-cfg"))]);
    assert!(!ok && err.contains("not a regular file"), "{err}");
    let (ok, err) = esrl(&["check", s(&d), "--regions", "/dev/zero", "--quiet"]);
    assert!(!ok && err.contains("not a regular file"), "{err}");
    // A map with a byte-order mark reads as without it.
    let m = d.join("bom.track");
    std::fs::write(&m, b"\xef\xbb\xbfdim: 1 3\ns.g\n").unwrap();
    let (ok, err) = esrl(&["map", "show", s(&m)]);
    assert!(ok, "{err}");
}

#[test]
fn a_check_is_refused_on_another_map_than_the_run_was_trained_on() {
    let d = dir("moved-map");
    std::fs::create_dir_all(&d).unwrap();
    let map = d.join("m.track");
    let text = "dim: 5 5\n.....\n..xx.\ns.xg.\n..xx.\n.....\n";
    std::fs::write(&map, text).unwrap();
    let r = d.join("run");
    let (ok, err) = esrl(&["train", "--map", s(&map), "--episodes", "60", "--no-check", "--out", s(&r), "--quiet"]);
    assert!(ok, "{err}");
    std::fs::write(&map, text.replacen(".....\n", "....x\n", 1)).unwrap();
    let (ok, err) = esrl(&["check", s(&r), "--quiet"]);
    assert!(!ok && err.contains("not the one this run was trained on"), "{err}");
    // Checking on another map on purpose is still possible.
    let (ok, err) = esrl(&["check", s(&r), "--map", "tiny", "--quiet"]);
    assert!(ok, "{err}");
    assert!(r.join("check-tiny").join("results.json").exists());
}

#[test]
fn compare_pools_only_seeds_of_one_experiment_and_its_cache_knows_the_noise() {
    let a = finished_run("pool-a");
    let copy = dir("pool-copy");
    std::fs::create_dir_all(&copy).unwrap();
    for f in ["config.toml", "policy.safetensors", "checkpoint.bin"] {
        std::fs::copy(a.join(f), copy.join(f)).unwrap();
    }
    let out = dir("pool-out");
    let stat = ["--method", "okamoto", "--eps", "0.2", "--eps-return", "40", "--quiet"];
    let (ok, err) = esrl(&[&["compare", s(&a), s(&copy), "--out", s(&out)][..], &stat[..]].concat());
    assert!(!ok && err.contains("same experiment twice"), "{err}");
    let b = dir("pool-b");
    let (ok, err) = run(&train_args(&b, 150, &["--no-check", "--seed", "2", "--noise", "0.5"]));
    assert!(ok, "{err}");
    let (ok, err) = esrl(&[&["compare", s(&a), s(&b), "--out", s(&out)][..], &stat[..]].concat());
    assert!(!ok && err.contains("differ in noise"), "{err}");
    // The cache is keyed by the environment too: a changed noise is checked afresh.
    let (ok, err) = esrl(&[&["compare", s(&a), "--out", s(&out)][..], &stat[..]].concat());
    assert!(ok, "{err}");
    let cached = std::fs::read_to_string(out.join("table.csv")).unwrap();
    let text = std::fs::read_to_string(a.join("config.toml")).unwrap();
    std::fs::write(a.join("config.toml"), text.replacen("seed = 1", "seed = 1\nnoise = 0.9", 1)).unwrap();
    let (ok, err) = esrl(&[&["compare", s(&a), "--out", s(&out)][..], &stat[..]].concat());
    assert!(ok, "{err}");
    let again = std::fs::read_to_string(out.join("table.csv")).unwrap();
    let (ok, err) = esrl(&[&["compare", s(&a), "--out", s(&out), "--no-cache"][..], &stat[..]].concat());
    assert!(ok, "{err}");
    let fresh = std::fs::read_to_string(out.join("table.csv")).unwrap();
    assert_eq!(again, fresh, "the cache gave results of another noise");
    assert_ne!(cached, fresh);
}

#[test]
fn a_check_running_on_a_run_holds_its_lock() {
    let d = dir("check-lock");
    let (ok, err) =
        esrl(&["train", "--map", "barto-small", "--episodes", "50", "--no-check", "--out", s(&d), "--quiet"]);
    assert!(ok, "{err}");
    let mut check = Command::new(env!("CARGO_BIN_EXE_esrl"))
        .args([
            "check",
            s(&d),
            "--method",
            "okamoto",
            "--eps",
            "0.002",
            "--property",
            "goal",
            "--quiet",
            "--threads",
            "1",
        ])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let waited = Instant::now();
    while esrl_report::rundir::writer(&d) != Some(check.id().to_string()) {
        assert!(waited.elapsed() < Duration::from_secs(20), "the check never took the lock");
        std::thread::sleep(Duration::from_millis(5));
    }
    let (ok, err) = run(&train_args(&d, 60, &["--force"]));
    assert!(!ok && err.contains(&format!("in use by esrl process {}", check.id())), "{err}");
    check.kill().unwrap();
    check.wait().unwrap();
}

#[test]
fn smaller_inputs_get_precise_messages() {
    let d = finished_run("precise");
    let (ok, err) = esrl(&["check", s(&d), "--method", "okamoto", "--eps-return", "0", "--quiet"]);
    assert!(!ok && err.contains("eps_return = 0"), "{err}");
    let small = ["--set", "stages.pretrain=50", "--set", "stages.interval=0", "--set", "stages.count=2"];
    let (ok, err) = run(&train_args(&dir("interval"), 50, &[&small[..], &["--stages", "eid"]].concat()));
    assert!(!ok && err.contains("stages.interval"), "{err}");
    let (ok, err) = run(&train_args(&dir("episodes"), 1, &["--episodes", "18446744073709551615"]));
    assert!(!ok && err.contains("--episodes"), "{err}");
    // A return-only check leaves no goal heat map of an earlier check behind.
    let (ok, err) = esrl(&["check", s(&d), "--quiet"]);
    assert!(ok && d.join("check/heatmap-goal.png").exists(), "{err}");
    let (ok, err) = esrl(&["check", s(&d), "--property", "return", "--quiet"]);
    assert!(ok, "{err}");
    assert!(!d.join("check/heatmap-goal.png").exists() && d.join("check/heatmap-return.png").exists());
    // Metadata that contradicts the network.
    let f = d.join("n-actions.safetensors");
    edit_metadata(&d.join("policy.safetensors"), &f, |m| {
        m.insert("n_actions".into(), "4".into());
    });
    let (ok, err) = esrl(&["check", s(&f), "--quiet"]);
    assert!(!ok && err.contains("`n_actions`"), "{err}");
}

#[test]
fn minigrid_sample_streams_follow_the_line_number() {
    let q = r#"{"state":{"agent":[1,1],"dir":0,"obstacles":[[3,1],[1,3],[3,3],[5,5],[5,1],[1,5]]},"action":2}"#;
    let reply = |input: String| -> String {
        let mut child = Command::new(env!("CARGO_BIN_EXE_esrl"))
            .args(["env", "transitions", "--env", "minigrid", "--samples", "3"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
        let out = child.wait_with_output().unwrap();
        String::from_utf8(out.stdout).unwrap().lines().last().unwrap().to_string()
    };
    let after_garbage = reply(format!("not json\n{q}\n"));
    let after_query = reply(format!("{q}\n{q}\n"));
    assert!(after_query.starts_with("{\"samples\""), "{after_query}");
    assert_eq!(after_garbage, after_query, "line 2's stream must not depend on line 1");
}

#[test]
fn a_third_hostile_pass_found_these() {
    // A velocity of i64::MIN slipped through the range check (abs() wraps) and read as 0.
    let mut child = Command::new(env!("CARGO_BIN_EXE_esrl"))
        .args(["env", "observe", "--map", "tiny"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(b"{\"state\":[0,0,-9223372036854775808,0]}\n").unwrap();
    let out = String::from_utf8(child.wait_with_output().unwrap().stdout).unwrap();
    assert!(out.contains("\"error\"") && out.contains("velocity"), "{out}");
    let d = finished_run("third");
    // A bad --noise is named as the flag, not as the run's config.
    let (ok, err) = esrl(&["check", s(&d), "--noise", "nan", "--quiet"]);
    assert!(!ok && err.contains("--noise NaN") && !err.contains("config.toml"), "{err}");
    // export-chain's limit names its own flag only.
    let (ok, err) = esrl(&["export-chain", s(&d), "--max-states", "1", "--out", s(&d.join("x"))]);
    assert!(!ok && err.contains("--max-states") && !err.contains("--method"), "{err}");
    let (ok, err) = esrl(&["export-chain", s(&d), "--max-states", "0", "--out", s(&d.join("x"))]);
    assert!(!ok && err.contains("must be positive"), "{err}");
    // An unknown key's error lists the stages table too.
    let (ok, err) = run(&train_args(&dir("nosuch"), 20, &["--set", "nosuch=1"]));
    assert!(!ok && err.contains("nosuch") && err.contains("or stages"), "{err}");
    // Flags that would have no effect are refused.
    let (ok, err) = run(&train_args(&dir("objective"), 20, &["--objective", "return"]));
    assert!(!ok && err.contains("--stages"), "{err}");
    let (ok, err) = esrl(&["check", s(&d), "--method", "okamoto", "--eps", "2", "--quiet"]);
    assert!(!ok && err.contains("--eps 2"), "{err}");
}

/// Absurd bench budgets are refused before any work, naming the flag; `bench train --set`
/// names a bad setting.
#[test]
fn absurd_bench_budgets_are_refused_up_front() {
    for args in [
        ["bench", "train", "--episodes", "100000000000"],
        ["bench", "env", "--queries", "100000000000"],
        ["bench", "env", "--steps", "1000000000000"],
    ] {
        let (ok, err) = esrl(&args);
        assert!(!ok && err.contains(args[2]) && err.contains("not in"), "{args:?}: {err}");
    }
    let (ok, err) = esrl(&["bench", "train", "--episodes", "3", "--set", "dqn.batch=0"]);
    assert!(!ok && err.contains("dqn.batch"), "{err}");
    let (ok, err) = esrl(&["bench", "train", "--episodes", "3", "--set", "nonsense"]);
    assert!(!ok && err.contains("KEY=VALUE"), "{err}");
}

/// Schedules and batches too large for any machine are refused before any work, naming the
/// setting the user gave (an 8 TB allocation once aborted `train`; `sweep plan` used 7.8 GB).
#[test]
fn absurd_schedules_and_batches_name_their_own_setting() {
    for (sets, field) in [
        (vec!["stages.count=1000000000000", "stages.interval=1", "stages.pretrain=1"], "stages.count"),
        (vec!["stages.count=100000000000000000", "stages.interval=100"], "stages.count"),
        (vec!["dqn.batch=100000000000"], "dqn.batch"),
    ] {
        let mut args = vec!["train".to_string(), "--map".into(), "tiny".into(), "--stages".into(), "eid".into()];
        args.extend(["--out".into(), s(&dir("schedule")).into()]);
        for set in &sets {
            args.extend(["--set".to_string(), set.to_string()]);
        }
        let (ok, err) = run(&args);
        assert!(!ok && err.contains(&format!("`{field}`")) && !err.contains("episodes"), "{sets:?}: {err}");
    }
    let d = dir("sweep-schedule");
    std::fs::create_dir_all(&d).unwrap();
    let file = d.join("s.toml");
    std::fs::write(
        &file,
        "[fixed]\nmap = \"tiny\"\nstages = \"eid\"\n\"stages.count\" = 1000000000\n[axes]\nseed = [1]\n",
    )
    .unwrap();
    let (ok, err) = esrl(&["sweep", "plan", s(&file)]);
    assert!(!ok && err.contains("stages.count") && err.contains("at most 100000"), "{err}");
    // The message of a batch larger than the buffer names both settings.
    let (ok, err) =
        run(&train_args(&dir("batch"), 20, &["--set", "dqn.batch=4096", "--set", "dqn.buffer_capacity=1000"]));
    assert!(!ok && err.contains("dqn.buffer_capacity") && err.contains("dqn.batch = 4096"), "{err}");
}

/// A run stopped early keeps only the fixed snapshot counts in checkpoints/ (an interrupted,
/// killed or deadline-stopped run once left `policy-<episode it stopped at>` behind, so its
/// directory was not the uninterrupted run's).
#[test]
fn a_run_stopped_early_has_the_snapshots_of_an_uninterrupted_one() {
    let snapshots = |d: &Path| {
        let mut v: Vec<String> = std::fs::read_dir(d.join("checkpoints"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    let (straight, stopped) = (dir("snap-straight"), dir("snap-stopped"));
    let every = ["--set", "checkpoint_every=100"];
    let (ok, err) = run(&train_args(&straight, 300, &every));
    assert!(ok, "{err}");
    let (ok, err) = run(&train_args(&stopped, 300, &[&every[..], &["--stop-after", "150"]].concat()));
    assert!(ok, "{err}");
    assert_eq!(snapshots(&stopped), ["policy-0000100.safetensors"]);
    let (ok, err) = esrl(&["train", "--resume", s(&stopped), "--quiet"]);
    assert!(ok, "{err}");
    assert_eq!(snapshots(&stopped), snapshots(&straight));
    assert_eq!(
        std::fs::read(stopped.join("policy.safetensors")).unwrap(),
        std::fs::read(straight.join("policy.safetensors")).unwrap()
    );
}
