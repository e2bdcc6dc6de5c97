//! Per-run cache of statistical check results (`RUN/compare-cache/KEY.json`), keyed by the
//! esrl version and the networks' arithmetic generation ([`esrl_nn::NUMERICS`]), the check task, the policy file's bytes and the environment (name, noise,
//! fingerprint), so a comparison re-run as more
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

/// The esrl version and the networks' arithmetic generation: a policy checked with other
/// arithmetic may act differently where two actions' values nearly tie.
fn version() -> String {
    format!("{}+numerics{}", env!("CARGO_PKG_VERSION"), esrl_nn::NUMERICS)
}

fn key(policy_hash: &str, task: &CheckTask, env: &str) -> (String, PathBuf) {
    let policy_hash = policy_hash.to_string();
    let task_json = serde_json::to_string(task).expect("a task serialises");
    let mut h = Fnv::default();
    for part in [version().as_bytes(), task_json.as_bytes(), policy_hash.as_bytes(), env.as_bytes()] {
        h.write(part);
    }
    (policy_hash, PathBuf::from("compare-cache").join(format!("{:016x}.json", h.0)))
}

/// A key part naming the environment a check ran on: its name, noise and fingerprint.
pub fn env_key<E: esrl_env::Environment>(env: &E, noise: Option<f64>) -> String {
    format!("{}|{noise:?}|{:016x}", env.name(), esrl_env::fingerprint(env))
}

/// The cached results of `task` on the environment `env` ([`env_key`]) for the policy whose
/// file hashes to `policy` ([`crate::results::policy_hash`]) in run `dir`, if any.
pub fn lookup(dir: &Path, policy: &str, task: &CheckTask, env: &str) -> Option<Vec<RegionResult>> {
    let (policy_hash, file) = key(policy, task, env);
    let text = esrl_env::files::read_text_limited(&dir.join(file), 1 << 30, "cache file").ok()?;
    let c: CachedCheck = serde_json::from_str(&text).ok()?;
    // A damaged cache file is a miss: the check is made again.
    let fits = c.esrl_version == version() && c.policy_hash == policy_hash && &c.task == task;
    (fits && task.accepts(&c.results).is_ok()).then_some(c.results)
}

/// Stores results for [`lookup`].
pub fn store(dir: &Path, policy: &str, task: &CheckTask, env: &str, results: &[RegionResult]) -> std::io::Result<()> {
    let (policy_hash, file) = key(policy, task, env);
    let c = CachedCheck { esrl_version: version(), policy_hash, task: task.clone(), results: results.to_vec() };
    let path = dir.join(file);
    std::fs::create_dir_all(path.parent().expect("a parent")).map_err(|e| {
        std::io::Error::new(e.kind(), format!("cannot create {}: {e}", dir.join("compare-cache").display()))
    })?;
    write_atomic(&path, serde_json::to_string(&c).map_err(std::io::Error::other)?.as_bytes())
}
