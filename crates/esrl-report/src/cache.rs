//! Per-run cache of statistical check results (`RUN/compare-cache/KEY.json`), keyed by the
//! esrl version, the check task and the policy file's bytes, so a comparison re-run as more
//! seeds arrive checks only the new runs.

use crate::write_atomic;
use esrl_check::{CheckTask, RegionResult};
use esrl_env::Fnv;
use std::path::{Path, PathBuf};

/// A run's check results kept for later comparisons with the same task and policy.
#[derive(serde::Serialize, serde::Deserialize)]
struct CachedCheck {
    esrl_version: String,
    /// FNV-1a hash of the policy file's bytes.
    policy_hash: String,
    task: CheckTask,
    results: Vec<RegionResult>,
}

const VERSION: &str = env!("CARGO_PKG_VERSION");

fn key(policy: &[u8], task: &CheckTask) -> (String, PathBuf) {
    let policy_hash = format!("{:016x}", Fnv::hash(policy));
    let task_json = serde_json::to_string(task).expect("a task serialises");
    let mut h = Fnv::default();
    for part in [VERSION.as_bytes(), task_json.as_bytes(), policy_hash.as_bytes()] {
        h.write(part);
    }
    (policy_hash, PathBuf::from("compare-cache").join(format!("{:016x}.json", h.0)))
}

/// The cached results of `task` for the policy with bytes `policy` in run `dir`, if any.
pub fn lookup(dir: &Path, policy: &[u8], task: &CheckTask) -> Option<Vec<RegionResult>> {
    let (policy_hash, file) = key(policy, task);
    let text = std::fs::read_to_string(dir.join(file)).ok()?;
    let c: CachedCheck = serde_json::from_str(&text).ok()?;
    (c.esrl_version == VERSION && c.policy_hash == policy_hash && &c.task == task).then_some(c.results)
}

/// Stores results for [`lookup`].
pub fn store(dir: &Path, policy: &[u8], task: &CheckTask, results: &[RegionResult]) -> std::io::Result<()> {
    let (policy_hash, file) = key(policy, task);
    let c = CachedCheck { esrl_version: VERSION.into(), policy_hash, task: task.clone(), results: results.to_vec() };
    let path = dir.join(file);
    std::fs::create_dir_all(path.parent().expect("a parent")).map_err(|e| {
        std::io::Error::new(e.kind(), format!("cannot create {}: {e}", dir.join("compare-cache").display()))
    })?;
    write_atomic(&path, serde_json::to_string(&c).map_err(std::io::Error::other)?.as_bytes())
}
