//! A sweep's directory and the state of each of its runs.
//!
//! The run directory is the truth about training (its lock says whether a process is writing
//! it, its `config.toml` whether it has started); a small record per run in
//! `.sweep/state/NAME.json`, written when the run ends, says whether it ended done or failed
//! and how long it took. A record is written after the run's last file, so a run killed
//! between the two is simply resumed again (which finds it complete and only writes the
//! record).

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// How a run ended, as recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "state", rename_all = "lowercase")]
pub enum Record {
    /// Trained, final files and check written.
    Done {
        /// Wall seconds of the last attempt (the one that finished).
        seconds: f64,
        /// Unix time the last attempt started.
        started: f64,
        /// Unix time it finished.
        finished: f64,
        /// Episodes of the run.
        episodes: u64,
        /// The esrl version that finished it.
        esrl_version: String,
    },
    /// Stopped with an error.
    Failed {
        /// The error, as printed.
        error: String,
        /// Exit status, when a process ended (None: the error was reported by the task).
        exit: Option<i32>,
        /// Unix time it failed.
        finished: f64,
    },
}

/// A run's state.
#[derive(Debug, Clone, PartialEq)]
pub enum RunStatus {
    /// Complete.
    Done(Record),
    /// A process holds the run directory's lock.
    Running {
        /// Who holds it (process id).
        holder: String,
    },
    /// The last attempt failed; the record says why.
    Failed(Record),
    /// Started and stopped (killed, interrupted, at a deadline): resumes from its checkpoint.
    Stopped,
    /// Not started.
    Waiting,
}

impl RunStatus {
    /// One word for tables: done, running, failed, stopped, waiting.
    pub fn word(&self) -> &'static str {
        match self {
            RunStatus::Done(_) => "done",
            RunStatus::Running { .. } => "running",
            RunStatus::Failed(_) => "failed",
            RunStatus::Stopped => "stopped",
            RunStatus::Waiting => "waiting",
        }
    }
}

/// Seconds since the Unix epoch.
pub fn unix_now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// Largest state record read.
const MAX_RECORD_BYTES: u64 = 1 << 16;

/// The directory of a sweep.
#[derive(Debug, Clone)]
pub struct SweepDir {
    root: PathBuf,
}

impl SweepDir {
    /// The sweep directory at `root` (nothing is created).
    pub fn new(root: &Path) -> SweepDir {
        SweepDir { root: root.to_path_buf() }
    }

    /// Its root.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// A run's directory.
    pub fn run_dir(&self, name: &str) -> PathBuf {
        self.root.join("runs").join(name)
    }

    /// A run's log (every attempt appends).
    pub fn log(&self, name: &str) -> PathBuf {
        self.root.join("logs").join(format!("{name}.log"))
    }

    /// Where a run's record lives.
    pub fn record_file(&self, name: &str) -> PathBuf {
        self.root.join(".sweep").join("state").join(format!("{name}.json"))
    }

    /// The directory the executor's lock lives in (one `sweep run` per sweep directory).
    pub fn lock_dir(&self) -> PathBuf {
        self.root.join(".sweep")
    }

    /// Creates `runs/`, `logs/` and `.sweep/state/`.
    pub fn create(&self) -> std::io::Result<()> {
        for d in [self.root.join("runs"), self.root.join("logs"), self.root.join(".sweep").join("state")] {
            std::fs::create_dir_all(&d)
                .map_err(|e| std::io::Error::new(e.kind(), format!("cannot create {}: {e}", d.display())))?;
        }
        Ok(())
    }

    /// A run's record; a missing or unreadable one is None (the run directory then decides).
    pub fn record(&self, name: &str) -> Option<Record> {
        let text = esrl_io::files::read_text_limited(&self.record_file(name), MAX_RECORD_BYTES, "state record").ok()?;
        serde_json::from_str(&text).ok()
    }

    /// Writes a run's record (atomically).
    pub fn write_record(&self, name: &str, record: &Record) -> std::io::Result<()> {
        let path = self.record_file(name);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let text = serde_json::to_string_pretty(record).map_err(std::io::Error::other)? + "\n";
        esrl_io::write_atomic(&path, text.as_bytes())
    }

    /// Removes a run's record (a new attempt starts).
    pub fn clear_record(&self, name: &str) -> std::io::Result<()> {
        match std::fs::remove_file(self.record_file(name)) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
            _ => Ok(()),
        }
    }

    /// A run's state, from its directory and record. A done run stays done while another
    /// process (`esrl check`, `esrl compare`) holds its lock.
    pub fn status(&self, name: &str) -> RunStatus {
        let dir = self.run_dir(name);
        let started = dir.join("config.toml").exists();
        let record = self.record(name);
        if let Some(r @ Record::Done { .. }) = &record {
            // Done only with its final files in place: a run whose policy or results were
            // removed since is stopped, and resuming it writes them again.
            if esrl_io::rundir::missing_final_file(&dir).is_none() {
                return RunStatus::Done(r.clone());
            }
        }
        if let Some(holder) = esrl_io::rundir::writer(&dir) {
            return RunStatus::Running { holder };
        }
        match record {
            Some(r @ Record::Failed { .. }) => RunStatus::Failed(r),
            _ if started => RunStatus::Stopped,
            _ => RunStatus::Waiting,
        }
    }

    /// The process running `esrl sweep run` on this directory, if one is.
    pub fn executor(&self) -> Option<String> {
        esrl_io::rundir::writer(&self.lock_dir())
    }

    /// The last `n` lines of a run's log.
    pub fn log_tail(&self, name: &str, n: usize) -> String {
        let Ok(bytes) = std::fs::read(self.log(name)) else { return String::new() };
        let text = String::from_utf8_lossy(&bytes);
        // Progress bars redraw with carriage returns: keep what a terminal would show last.
        let lines: Vec<&str> =
            text.lines().map(|l| l.rsplit('\r').next().unwrap_or(l)).filter(|l| !l.trim().is_empty()).collect();
        lines[lines.len().saturating_sub(n)..].join("\n")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_follow_the_directory_and_the_record() {
        let root = std::env::temp_dir().join(format!("esrl-sweep-state-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let d = SweepDir::new(&root);
        d.create().unwrap();
        assert_eq!(d.status("a"), RunStatus::Waiting);
        std::fs::create_dir_all(d.run_dir("a")).unwrap();
        std::fs::write(d.run_dir("a").join("config.toml"), "seed = 1\n").unwrap();
        assert_eq!(d.status("a"), RunStatus::Stopped);
        let done = Record::Done { seconds: 1.5, started: 1.0, finished: 2.5, episodes: 10, esrl_version: "0".into() };
        d.write_record("a", &done).unwrap();
        // A done record alone is not enough: the final files must be there (those an archive
        // keeps: no metrics, no checkpoint).
        assert_eq!(d.status("a"), RunStatus::Stopped);
        for f in esrl_io::rundir::FINAL_FILES.into_iter().chain(["check/results.json"]) {
            let path = d.run_dir("a").join(f);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            if !path.exists() {
                std::fs::write(&path, "x").unwrap();
            }
        }
        assert_eq!(d.status("a"), RunStatus::Done(done.clone()));
        // A done run whose policy was deleted is stopped: resuming it writes it again.
        std::fs::rename(d.run_dir("a").join("policy.safetensors"), d.run_dir("a").join("kept")).unwrap();
        assert_eq!(d.status("a"), RunStatus::Stopped);
        std::fs::rename(d.run_dir("a").join("kept"), d.run_dir("a").join("policy.safetensors")).unwrap();
        assert_eq!(d.status("a"), RunStatus::Done(done.clone()));
        // Without the final check's results it is stopped, unless the check was skipped.
        std::fs::remove_file(d.run_dir("a").join("check/results.json")).unwrap();
        assert_eq!(d.status("a"), RunStatus::Stopped);
        std::fs::write(d.run_dir("a").join("check/skipped.txt"), "chain too large").unwrap();
        assert_eq!(d.status("a"), RunStatus::Done(done.clone()));
        {
            // A check of a done run holds its lock: still done.
            let _lock = esrl_io::rundir::RunLock::acquire(&d.run_dir("a")).unwrap();
            assert_eq!(d.status("a"), RunStatus::Done(done.clone()));
        }
        {
            std::fs::create_dir_all(d.run_dir("c")).unwrap();
            std::fs::write(d.run_dir("c").join("config.toml"), "seed = 1\n").unwrap();
            let _lock = esrl_io::rundir::RunLock::acquire(&d.run_dir("c")).unwrap();
            assert!(matches!(d.status("c"), RunStatus::Running { .. }));
        }
        // A done record without the run directory (the user deleted it) is not done.
        std::fs::remove_dir_all(d.run_dir("a")).unwrap();
        assert_eq!(d.status("a"), RunStatus::Waiting);
        // A damaged record is ignored.
        std::fs::write(d.record_file("a"), "{not json").unwrap();
        assert_eq!(d.record("a"), None);
        let failed = Record::Failed { error: "boom".into(), exit: Some(1), finished: 3.0 };
        d.write_record("b", &failed).unwrap();
        assert_eq!(d.status("b"), RunStatus::Failed(failed));
        d.clear_record("b").unwrap();
        d.clear_record("b").unwrap();
        assert_eq!(d.status("b"), RunStatus::Waiting);
        let _ = std::fs::remove_dir_all(&root);
    }
}
