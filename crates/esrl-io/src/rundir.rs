//! Run directories: one writer at a time, and no stale temporary files.
//!
//! A process that writes a run directory (training, resuming, replacing) holds an exclusive
//! lock on `RUN/.lock` (an advisory `flock`, released by the operating system when the
//! process ends, also on `kill -9`); the file holds the holder's process id for the error
//! a second writer gets. `check` and `compare`, which write into a run directory too
//! (RUN/check, RUN/compare-cache), take the same lock; `Subject` readers ask whether a writer
//! is there. Clearing a run removes esrl's own files only.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The lock file's name inside a run directory.
pub const LOCK_FILE: &str = ".lock";

/// Why a run directory cannot be locked.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another process holds the lock.
    #[error(
        "run directory {dir} is in use by esrl process {pid}; wait for it to finish (or stop it) before writing to it"
    )]
    Held {
        /// The directory.
        dir: String,
        /// The holder's process id, as it wrote it (`unknown` if unreadable).
        pid: String,
    },
    /// The lock file cannot be created or locked.
    #[error("cannot lock run directory {dir}: {cause}")]
    Io {
        /// The directory.
        dir: String,
        /// The cause.
        cause: std::io::Error,
    },
}

/// An exclusive lock on a run directory, held until dropped.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
    path: PathBuf,
}

impl RunLock {
    /// Creates `dir` if needed and takes its lock, or says which process holds it.
    pub fn acquire(dir: &Path) -> Result<RunLock, LockError> {
        let io = |cause| LockError::Io { dir: dir.display().to_string(), cause };
        std::fs::create_dir_all(dir).map_err(io)?;
        let path = dir.join(LOCK_FILE);
        let mut file =
            OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                return Err(LockError::Held { dir: dir.display().to_string(), pid: read_pid(&mut file) })
            }
            Err(TryLockError::Error(e)) => return Err(io(e)),
        }
        file.set_len(0).map_err(io)?;
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        file.flush().map_err(io)?;
        Ok(RunLock { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The process id of the writer holding `dir`'s lock, if one does (never blocks; a
/// directory without a lock file, or one that cannot be opened, has no writer).
pub fn writer(dir: &Path) -> Option<String> {
    let mut file = File::open(dir.join(LOCK_FILE)).ok()?;
    match file.try_lock_shared() {
        Ok(()) => None,
        Err(TryLockError::WouldBlock) => Some(read_pid(&mut file)),
        Err(TryLockError::Error(_)) => None,
    }
}

/// The holder's pid as it wrote it; a holder that has just taken the lock writes it a moment
/// later, so an empty file is read again for up to 0.2 s.
fn read_pid(file: &mut File) -> String {
    for _ in 0..20 {
        let mut s = String::new();
        let _ = file.seek(SeekFrom::Start(0));
        let _ = file.read_to_string(&mut s);
        let pid = s.trim();
        if !pid.is_empty() {
            return pid.to_string();
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    "unknown".into()
}

/// Removes temporary files left by writes that were killed (`.NAME.PID.tmp`, see
/// [`crate::write_atomic`]) in `dir` and its subdirectories, two levels deep. Call it only
/// while holding the directory's lock. Returns how many were removed.
pub fn remove_stale_temporaries(dir: &Path) -> std::io::Result<usize> {
    fn walk(dir: &Path, depth: usize, removed: &mut usize) -> std::io::Result<()> {
        let Ok(entries) = std::fs::read_dir(dir) else { return Ok(()) };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let ty = e.file_type()?;
            if ty.is_dir() && depth > 0 {
                walk(&e.path(), depth - 1, removed)?;
            } else if ty.is_file() && name.starts_with('.') && name.ends_with(".tmp") {
                std::fs::remove_file(e.path())?;
                *removed += 1;
            }
        }
        Ok(())
    }
    let mut removed = 0;
    walk(dir, 2, &mut removed)?;
    Ok(removed)
}

/// The files every finished run directory holds (paths relative to it), written last by
/// training: what its results are read from, and what an archive of it keeps (a finished run
/// needs neither its metrics nor its checkpoint, and archives leave the checkpoint out). A
/// run missing any of them, or both of [`FINAL_CHECK`], is not finished, whatever its record
/// says; resuming it rewrites them from the checkpoint.
pub const FINAL_FILES: [&str; 3] = ["config.toml", "intensity.csv", "policy.safetensors"];

/// The final check's files: its results, or the note that it was skipped (a chain too large to
/// enumerate); a finished run holds one of them.
pub const FINAL_CHECK: [&str; 2] = ["check/results.json", "check/skipped.txt"];

/// The run's TensorBoard event file (training scalars, stage measures, the final check).
pub const EVENTS_FILE: &str = "events.out.tfevents.esrl";

/// The first file a finished run would hold and `dir` lacks, if there is one.
pub fn missing_final_file(dir: &Path) -> Option<&'static str> {
    FINAL_FILES
        .into_iter()
        .find(|f| !dir.join(f).is_file())
        .or_else(|| (!FINAL_CHECK.iter().any(|f| dir.join(f).is_file())).then_some(FINAL_CHECK[0]))
}

/// Whether `name` (a direct child of a run directory) is one of the files esrl writes there.
fn is_run_file(name: &str) -> bool {
    const FILES: [&str; 6] =
        ["config.toml", "metrics.csv", "checkpoint.bin", "policy.safetensors", "policy-best.safetensors", EVENTS_FILE];
    const DIRS: [&str; 4] = ["checkpoints", "stages", "check", "compare-cache"];
    FILES.contains(&name)
        || DIRS.contains(&name)
        || name.starts_with("check-")
        || (name.starts_with("intensity") && [".csv", ".png", ".svg"].iter().any(|e| name.ends_with(e)))
        || (name.starts_with('.') && name.ends_with(".tmp"))
}

/// Whether `dir` may be used as a run directory: it does not exist, holds a run (a
/// config.toml), or holds nothing but files esrl writes there (a run killed before its
/// config was written leaves its lock, perhaps `checkpoints/` and a temporary file).
pub fn is_run_dir_or_new(dir: &Path) -> bool {
    match std::fs::read_dir(dir) {
        Err(_) => !dir.exists(),
        Ok(entries) => {
            dir.join("config.toml").is_file()
                || entries.flatten().all(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    name == LOCK_FILE || is_run_file(&name)
                })
        }
    }
}

/// Removes the files esrl writes in a run directory (config, metrics, checkpoints, policy,
/// stage, check and intensity files, temporaries), keeping the lock and anything else a user
/// put there. For `--force` and restarting a run, while holding the lock.
///
/// `config.toml` is kept (the caller replaces it atomically), so a kill while clearing leaves
/// a run directory that `--resume` restarts.
pub fn clear_run_files(dir: &Path) -> std::io::Result<()> {
    for e in std::fs::read_dir(dir)?.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if !is_run_file(&name) || name == "config.toml" {
            continue;
        }
        if e.file_type()?.is_dir() {
            std::fs::remove_dir_all(e.path())?;
        } else {
            std::fs::remove_file(e.path())?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_writer_is_refused_with_the_holders_pid_and_the_lock_dies_with_its_holder() {
        let dir = std::env::temp_dir().join(format!("esrl-lock-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let first = RunLock::acquire(&dir).unwrap();
        assert_eq!(writer(&dir), Some(std::process::id().to_string()));
        let e = RunLock::acquire(&dir).unwrap_err().to_string();
        assert!(e.contains(&format!("in use by esrl process {}", std::process::id())), "{e}");
        drop(first);
        assert_eq!(writer(&dir), None);
        let again = RunLock::acquire(&dir).unwrap();
        assert!(again.path().ends_with(LOCK_FILE));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn stale_temporaries_are_removed_and_nothing_else() {
        let dir = std::env::temp_dir().join(format!("esrl-tmp-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("stages/stage-01")).unwrap();
        for f in
            [".metrics.csv.123.tmp", "stages/stage-01/.stage.json.9.tmp", "keep.tmp", ".lock", "policy.safetensors"]
        {
            std::fs::write(dir.join(f), b"x").unwrap();
        }
        assert_eq!(remove_stale_temporaries(&dir).unwrap(), 2);
        assert!(dir.join("keep.tmp").exists() && dir.join(".lock").exists() && dir.join("policy.safetensors").exists());
        assert!(!dir.join(".metrics.csv.123.tmp").exists());
        std::fs::create_dir_all(dir.join("checkpoints")).unwrap();
        std::fs::write(dir.join("intensity-used.png"), b"x").unwrap();
        std::fs::write(dir.join("notes.txt"), b"mine").unwrap();
        clear_run_files(&dir).unwrap();
        let mut left: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
        left.sort();
        let want: Vec<std::ffi::OsString> = vec![".lock".into(), "keep.tmp".into(), "notes.txt".into()];
        assert_eq!(left, want, "only esrl's own files go");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
