//! Helpers shared by the binary's integration tests.

use std::path::Path;
use std::process::Command;

/// Whether `python3` can import every module of `modules` (comma-separated, as in an
/// `import` statement). When it cannot, the calling test is skipped with a message, unless
/// `ESRL_PYTHON_TESTS` is set (as in CI), where a missing module is a failure.
#[allow(dead_code)]
pub fn python_has(modules: &str) -> bool {
    let ok = Command::new("python3").args(["-c", &format!("import {modules}")]).status().is_ok_and(|s| s.success());
    if !ok {
        assert!(
            std::env::var_os("ESRL_PYTHON_TESTS").is_none(),
            "ESRL_PYTHON_TESTS is set but python3 cannot import {modules}"
        );
        eprintln!("skipped: python3 cannot import {modules} (CI installs it)");
    }
    ok
}

/// Runs the esrl binary; returns its exit status and its stderr followed by its stdout.
#[allow(dead_code)]
pub fn esrl_status(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_esrl")).args(args).output().unwrap();
    let text = String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout);
    (out.status.code().unwrap_or(-1), text)
}

/// A path as the `&str` a command line takes.
#[allow(dead_code)]
pub fn path_str(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// metrics.csv without the wall-clock column.
#[allow(dead_code)]
pub fn metrics(d: &Path) -> Vec<String> {
    std::fs::read_to_string(d.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

/// Every file of two finished runs that must be bit-identical: policy, snapshots,
/// checkpoint, config, intensity, stage values, the final check; metrics but wall time.
#[allow(dead_code)]
pub fn assert_same_run(a: &Path, b: &Path, what: &str) {
    let mut files = vec![
        // (checkpoint.bin carries the metrics' wall-clock seconds, so it differs run to run.)
        "policy.safetensors".to_string(),
        "config.toml".into(),
        "intensity.csv".into(),
        "check/results.csv".into(),
    ];
    for e in std::fs::read_dir(a.join("checkpoints")).unwrap().flatten() {
        files.push(format!("checkpoints/{}", e.file_name().to_string_lossy()));
    }
    if a.join("stages").exists() {
        files.extend(["stages/stage-01/evaluation.csv".into(), "stages/stage-02/evaluation.csv".into()]);
    }
    // The best network by the training window, where the run is long enough to have one.
    if a.join("policy-best.safetensors").exists() || b.join("policy-best.safetensors").exists() {
        files.push("policy-best.safetensors".into());
    }
    for f in &files {
        let (x, y) = (std::fs::read(a.join(f)), std::fs::read(b.join(f)));
        assert!(x.is_ok() && y.is_ok(), "{what}: {f} missing ({} / {})", a.display(), b.display());
        assert!(x.unwrap() == y.unwrap(), "{what}: {f} differs");
    }
    assert!(files.len() >= 10, "{what}: too few files compared: {files:?}");
    assert_eq!(metrics(a), metrics(b), "{what}: metrics differ");
}
