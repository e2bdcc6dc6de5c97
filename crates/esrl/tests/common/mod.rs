//! Helpers shared by the binary's integration tests.

use std::process::Command;

/// Whether `python3` can import every module of `modules` (comma-separated, as in an
/// `import` statement). When it cannot, the calling test is skipped with a message, unless
/// `ESRL_PYTHON_TESTS` is set (as in CI), where a missing module is a failure.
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
