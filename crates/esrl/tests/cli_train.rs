//! `esrl train` end to end: run directory contents, resume bit-identity, clear errors.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;

fn esrl(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_esrl")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("esrl-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn run_directory_has_config_metrics_policy_and_checkpoints() {
    let d = dir("files");
    let (ok, err) = esrl(&[
        "train",
        "--map",
        "tiny",
        "--episodes",
        "120",
        "--set",
        "checkpoint_every=50",
        "--out",
        s(&d),
        "--quiet",
    ]);
    assert!(ok, "{err}");
    let cfg = std::fs::read_to_string(d.join("config.toml")).unwrap();
    assert!(cfg.contains("esrl 0.1.0") && cfg.contains("episodes = 120") && cfg.contains("lr = 0.0008"), "{cfg}");
    let metrics = std::fs::read_to_string(d.join("metrics.csv")).unwrap();
    let mut lines = metrics.lines();
    assert_eq!(
        lines.next().unwrap(),
        "episode,start_row,start_col,steps,return,discounted_return,outcome,epsilon,mean_loss,elapsed_s"
    );
    assert_eq!(lines.count(), 120);
    for k in [50, 100, 120] {
        assert!(d.join("checkpoints").join(format!("policy-{k:07}.safetensors")).exists());
    }
    let bytes = std::fs::read(d.join("policy.safetensors")).unwrap();
    let (net, meta) = esrl_nn::from_safetensors(&bytes).unwrap();
    assert_eq!(net.spec().describe(), "15-64-64-9");
    assert_eq!(meta["env"], "racetrack:tiny");
    assert_eq!(meta["algorithm"], "dqn");
    // No temporary files are left behind.
    assert!(std::fs::read_dir(&d).unwrap().all(|e| !e.unwrap().file_name().to_string_lossy().ends_with(".tmp")));
    // A second run into the same directory is refused.
    let (ok, err) = esrl(&["train", "--map", "tiny", "--episodes", "10", "--out", s(&d), "--quiet"]);
    assert!(!ok && err.contains("--resume"), "{err}");
}

#[test]
fn stopped_and_resumed_run_ends_bit_identical() {
    for algo in ["dqnpr", "a2c"] {
        let (a, b) = (dir(&format!("full-{algo}")), dir(&format!("part-{algo}")));
        let args = |d: &Path| {
            vec![
                "train".to_string(),
                "--map".into(),
                "tiny".into(),
                "--algo".into(),
                algo.into(),
                "--episodes".into(),
                "90".into(),
                "--out".into(),
                s(d).into(),
                "--quiet".into(),
            ]
        };
        let full: Vec<String> = args(&a);
        let (ok, err) = esrl(&full.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(ok, "{err}");
        let mut part = args(&b);
        part.extend(["--stop-after".into(), "40".into()]);
        let (ok, err) = esrl(&part.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(ok && err.contains("--resume"), "{err}");
        assert!(!b.join("policy.safetensors").exists(), "a stopped run has no final policy yet");
        let (ok, err) = esrl(&["train", "--resume", s(&b), "--quiet"]);
        assert!(ok, "{err}");
        assert_eq!(
            std::fs::read(a.join("policy.safetensors")).unwrap(),
            std::fs::read(b.join("policy.safetensors")).unwrap()
        );
        let strip = |p: &Path| -> Vec<String> {
            std::fs::read_to_string(p.join("metrics.csv"))
                .unwrap()
                .lines()
                .map(|l| l.rsplit_once(',').unwrap().0.to_string())
                .collect()
        };
        assert_eq!(strip(&a), strip(&b));
    }
}

#[test]
fn bad_configuration_names_the_field() {
    let d = dir("bad");
    let (ok, err) = esrl(&["train", "--map", "tiny", "--set", "dqn.tau=1.5", "--out", s(&d), "--quiet"]);
    assert!(!ok && err.contains("dqn.tau") && err.contains("(0, 1]"), "{err}");
    let (ok, err) = esrl(&["train", "--algo", "sarsa", "--out", s(&d), "--quiet"]);
    assert!(!ok && err.contains("sarsa"), "{err}");
    let cfg = d.with_extension("toml");
    std::fs::write(&cfg, "[dqn]\nlearning_rate = 0.1\n").unwrap();
    let (ok, err) = esrl(&["train", s(&cfg), "--out", s(&d), "--quiet"]);
    assert!(!ok && err.contains(s(&cfg)) && err.contains("learning_rate"), "{err}");
    let (ok, err) = esrl(&["train", "--resume", s(&d.join("nothing")), "--quiet"]);
    assert!(!ok && err.contains("not a run directory"), "{err}");
}

#[test]
fn every_instruction_set_trains_the_same_bits_and_a_bad_request_is_refused() {
    // DQN and dueling DQN (both heads, the gated backward, Adam) on the widest instruction set
    // this CPU has, on AVX2 where it has it, and on the plain loops: the same policy bytes.
    let run = |algo: &str, isa: Option<&str>| {
        let d = dir(&format!("isa-{algo}-{}", isa.unwrap_or("default")));
        let mut c = Command::new(env!("CARGO_BIN_EXE_esrl"));
        c.args([
            "train",
            "--map",
            "tiny",
            "--algo",
            algo,
            "--episodes",
            "150",
            "--no-check",
            "--quiet",
            "--out",
            s(&d),
        ]);
        if let Some(isa) = isa {
            c.env("ESRL_ISA", isa);
        }
        let out = c.output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        std::fs::read(d.join("policy.safetensors")).unwrap()
    };
    let avx2 = std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
    for algo in ["dqn", "ddqn"] {
        let widest = run(algo, None);
        assert_eq!(widest, run(algo, Some("plain")), "{algo}: plain loops differ from the widest kernels");
        if avx2 {
            assert_eq!(widest, run(algo, Some("avx2")), "{algo}: AVX2 differs from the widest kernels");
        }
    }
    let out = Command::new(env!("CARGO_BIN_EXE_esrl")).args(["maps"]).env("ESRL_ISA", "sse9").output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("ESRL_ISA=sse9") && err.contains("avx512, avx2 or plain"), "{err}");
}

#[test]
fn the_event_file_reads_back_in_tensorboard_and_a_resumed_run_continues_its_stream() {
    // Without TensorBoard: the file exists and a resumed run's stream has no step twice
    // (read with esrl's own reader); with it (CI), TensorBoard's reader checks every value
    // against metrics.csv, the stage files and the final check.
    let (a, b) = (dir("board-full"), dir("board-part"));
    let args = |d: &Path| -> Vec<String> {
        [
            "train",
            "--map",
            "tiny",
            "--stages",
            "eid",
            "--episodes",
            "250",
            "--set",
            "stages.pretrain=100",
            "--set",
            "stages.interval=50",
            "--set",
            "stages.count=3",
            "--set",
            "checkpoint_every=60",
            "--out",
            s(d),
            "--quiet",
        ]
        .map(String::from)
        .to_vec()
    };
    let strs = |v: &[String]| v.iter().map(String::clone).collect::<Vec<_>>();
    let full = args(&a);
    let (ok, err) = esrl(&full.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "{err}");
    // A kill after the checkpoint at 120 and 50 episodes later: stopped at 120, the
    // checkpoint kept, trained on to 170 (its events and the stage at 150 written), then the
    // checkpoint of 120 put back as a kill at 170 would leave it. The resume cuts the stream
    // back to episode 120 and writes 130-250 again.
    let run_to = |stop: &str| {
        let mut part = strs(&args(&b));
        if !b.exists() {
            part.extend(["--stop-after".into(), stop.into()]);
        } else {
            part = ["train", "--resume", s(&b), "--stop-after", stop, "--quiet"].map(String::from).to_vec();
        }
        let (ok, err) = esrl(&part.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(ok, "{err}");
    };
    run_to("120");
    let at_120 = std::fs::read(b.join("checkpoint.bin")).unwrap();
    run_to("170");
    let before = esrl_report::tensorboard::read_events(&b.join(esrl_report::tensorboard::EVENTS_FILE)).unwrap();
    assert!(before.iter().any(|e| e.step == 150), "the stage at 150 was written before the kill");
    std::fs::write(b.join("checkpoint.bin"), at_120).unwrap();
    let (ok, err) = esrl(&["train", "--resume", s(&b), "--quiet"]);
    assert!(ok, "{err}");
    for d in [&a, &b] {
        let events = esrl_report::tensorboard::read_events(&d.join(esrl_report::tensorboard::EVENTS_FILE)).unwrap();
        let mut seen = std::collections::BTreeSet::new();
        for e in &events[1..] {
            for (tag, _) in &e.scalars {
                assert!(seen.insert((tag.clone(), e.step)), "{}: {tag} twice at {}", d.display(), e.step);
            }
        }
        let returns = seen.iter().filter(|(t, _)| t == "train/return").count();
        assert_eq!(returns, 3, "windows end at 100, 200 and 250");
        assert!(
            seen.contains(&("stage/mean_E".to_string(), 150)) && seen.contains(&("check/final_goal_mean".into(), 250))
        );
    }
    if !common::python_has("tensorboard") {
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/tensorboard_check.py");
    let out = Command::new("python3").args([s(&script), s(&a), s(&b)]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("the same steps and values"), "{text}");
    // A damaged event file: the resumed run starts it again, its earlier training windows
    // written from the trainer's records (stopped at 120, the window of 100 among them;
    // without stages, whose earlier events are not made again).
    let c = dir("board-damaged");
    let (ok, err) = esrl(&[
        "train",
        "--map",
        "tiny",
        "--episodes",
        "250",
        "--set",
        "checkpoint_every=60",
        "--stop-after",
        "120",
        "--out",
        s(&c),
        "--quiet",
    ]);
    assert!(ok, "{err}");
    std::fs::write(c.join(esrl_report::tensorboard::EVENTS_FILE), b"not an event file, but long enough").unwrap();
    let (ok, err) = esrl(&["train", "--resume", s(&c), "--quiet"]);
    assert!(ok, "{err}");
    let out = Command::new("python3").args([s(&script), s(&c)]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
}
