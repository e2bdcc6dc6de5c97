//! How esrl starts itself as a child process (a sweep's runs, the benchmarks' pipes, Slurm
//! job scripts): this executable by default, or the prefix a host program sets (the Python
//! package: its interpreter with `-m esrl`).

use std::sync::OnceLock;

static SELF_COMMAND: OnceLock<Vec<std::ffi::OsString>> = OnceLock::new();

/// Sets how child esrl processes are started when esrl runs inside another program (the
/// Python package: its interpreter with `-m esrl`); by default, this executable.
pub fn set_self_command(prefix: Vec<std::ffi::OsString>) {
    let _ = SELF_COMMAND.set(prefix);
}

/// A `Command` that runs esrl itself (for sweeps' runs and the benchmarks' pipes).
pub fn self_command() -> anyhow::Result<std::process::Command> {
    let prefix = match SELF_COMMAND.get() {
        Some(p) if !p.is_empty() => p.clone(),
        _ => vec![std::env::current_exe()
            .map_err(|e| anyhow::anyhow!("cannot find the esrl executable: {e}"))?
            .into_os_string()],
    };
    let mut c = std::process::Command::new(&prefix[0]);
    c.args(&prefix[1..]);
    Ok(c)
}

/// The program and leading arguments of [`self_command`], for job scripts.
pub fn self_command_words() -> anyhow::Result<Vec<String>> {
    let c = self_command()?;
    Ok(std::iter::once(c.get_program()).chain(c.get_args()).map(|s| s.to_string_lossy().into_owned()).collect())
}
