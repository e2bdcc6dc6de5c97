//! The training loop shared by all algorithms: start-state selection, episodes, metrics,
//! and checkpoints that resume bit-identically.
//!
//! Random streams (all derived from the run's seed, see `esrl_env::rng`): network init,
//! start states, environment noise, exploration, replay. Each is used for one purpose only,
//! so two algorithms with the same seed draw the same start regions, and a learner and its
//! evaluation-stage variants agree exactly until the first stage.

use crate::codec::{read_rng, write_rng, CheckpointError, Reader, Writer};
use crate::config::TrainConfig;
use crate::episode::{EpisodeEnd, EpisodeStats};
use crate::learner::{self, EpisodeInput, Learner, Streams};
use esrl_env::{Environment, Purpose, Rng};
use esrl_nn::Policy;
use std::fmt::Write as _;

/// The checkpoint's CRC-32: of the version and the payload from format 3 on (so a changed
/// version is noticed too), of the payload alone in format 2.
fn checksum(version: u32, payload: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    if version >= 3 {
        h.update(&version.to_le_bytes());
    }
    h.update(payload);
    h.finalize()
}

/// The environment fingerprint ([`esrl_env::fingerprint`]) a checkpoint file of format 2 or
/// later records, read from its first bytes only (header, stored config, fingerprint); None
/// for older or unreadable checkpoints.
pub fn checkpoint_environment_of(path: &std::path::Path) -> Option<u64> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).ok()?;
    let mut head = [0u8; 32];
    f.read_exact(&mut head).ok()?;
    // Header (24 bytes), then the config's length, its text (at most 1 MiB), the fingerprint.
    let config_len = u64::from_le_bytes(head[24..32].try_into().expect("8 bytes")).min(1 << 24);
    let mut prefix = head.to_vec();
    f.take(config_len + 8).read_to_end(&mut prefix).ok()?;
    checkpoint_environment(&prefix)
}

/// [`checkpoint_environment_of`] from the file's first bytes.
fn checkpoint_environment(prefix: &[u8]) -> Option<u64> {
    let mut r = Reader::new(prefix);
    let v = if r.take(8, "magic").ok()? == MAGIC { r.u32("version").ok()? } else { 0 };
    if !(2..=VERSION).contains(&v) {
        return None;
    }
    r.take(12, "header").ok()?;
    r.str("config").ok()?;
    r.u64("environment fingerprint").ok()
}

/// One row of `metrics.csv`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeRecord {
    /// Episode index (0-based).
    pub episode: u64,
    /// Start region.
    pub region: u32,
    /// The learner's statistics.
    pub stats: EpisodeStats,
    /// ε during the episode (NaN for A2C).
    pub epsilon: f64,
    /// Wall-clock seconds since the run started (resumed runs continue the count).
    pub elapsed: f64,
}

/// Episodes in the training window that picks [`BestPolicy`]: the mean undiscounted return
/// of the last this many training episodes, as the paper's authors' later code keeps its
/// `_best` network (see docs/decisions.md#best-window-policy).
pub const BEST_WINDOW: usize = 100;

/// The network whose last [`BEST_WINDOW`] training episodes had the highest mean return so
/// far (the first such, on ties), kept beside the final one.
#[derive(Clone, Debug, PartialEq)]
pub struct BestPolicy {
    /// The mean training return of the window that ended with it.
    pub score: f64,
    /// Episodes completed when it was taken.
    pub episode: u64,
    /// Its parameters (the shape is the learner's policy network's).
    pub params: Vec<f32>,
}

/// The mean return of the last [`BEST_WINDOW`] of `records` (at least that many), summed in
/// episode order.
fn window_mean(records: &[EpisodeRecord]) -> f64 {
    records[records.len() - BEST_WINDOW..].iter().map(|r| r.stats.ret).sum::<f64>() / BEST_WINDOW as f64
}

/// A training run in progress.
pub struct Trainer<'e, E: Environment> {
    env: &'e E,
    cfg: TrainConfig,
    /// The agent (which algorithm, the trainer never asks).
    learner: Box<dyn Learner<E>>,
    starts: Rng,
    env_rng: Rng,
    explore: Rng,
    replay: Rng,
    /// Episodes completed.
    pub episode: u64,
    /// Every episode's record so far.
    pub records: Vec<EpisodeRecord>,
    /// EID: start-region weights (None: uniform).
    start_weights: Option<Vec<f64>>,
    /// Episodes started per region.
    pub start_counts: Vec<u64>,
    /// The best network by the training window so far (None before [`BEST_WINDOW`] episodes).
    pub best: Option<BestPolicy>,
    elapsed_before: f64,
    clock: std::time::Instant,
}

/// Checkpoint file layout (versions 2 to 4): `ESRLCKPT`, version (u32), payload length
/// (u64), CRC-32 of the payload (u32), payload. The payload starts with the resolved
/// configuration and the environment's [`esrl_env::fingerprint`]. Version 3 adds the DQN
/// family's replay draw counters, version 4 the best network by the training window;
/// version 1 files (no length, checksum or environment fingerprint) and versions 2 and 3
/// are still read (their counters start at zero, and the best network is tracked from the
/// resumed episode on).
const MAGIC: &[u8; 8] = b"ESRLCKPT";
const VERSION: u32 = 4;

impl<'e, E: Environment> Trainer<'e, E> {
    /// A fresh run of `cfg` (which must be validated, with [`TrainConfig::apply_algo`] applied).
    pub fn new(env: &'e E, cfg: &TrainConfig) -> Self {
        let seed = cfg.seed;
        let mut init = Rng::stream(seed, Purpose::NetworkInit, 0, 0);
        let learner = learner::build(env, cfg, &mut init);
        Trainer {
            env,
            cfg: cfg.clone(),
            learner,
            starts: Rng::stream(seed, Purpose::Starts, 0, 0),
            env_rng: Rng::stream(seed, Purpose::Environment, 0, 0),
            explore: Rng::stream(seed, Purpose::Exploration, 0, 0),
            replay: Rng::stream(seed, Purpose::Replay, 0, 0),
            episode: 0,
            records: Vec::new(),
            start_weights: None,
            start_counts: vec![0; env.n_regions()],
            best: None,
            elapsed_before: 0.0,
            clock: std::time::Instant::now(),
        }
    }

    /// The run's configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    /// The environment.
    pub fn env(&self) -> &'e E {
        self.env
    }

    /// The policy as it would be checked now (greedy Q-network, or the stochastic actor).
    pub fn policy(&self) -> Policy {
        self.learner.policy()
    }

    /// EID (eq. 15): draw start regions ∝ `w` from now on (`None`: uniform again).
    pub fn set_start_weights(&mut self, w: Option<Vec<f64>>) {
        self.start_weights = w;
    }

    /// EPR (eq. 16): replay priorities per region. Errors for A2C, which has no replay.
    pub fn set_region_priorities(&mut self, w: Vec<f64>) -> Result<(), String> {
        self.learner.set_region_priorities(w)
    }

    /// Transitions held per region in the replay buffer (None for learners without one).
    pub fn replay_region_counts(&self) -> Option<Vec<u64>> {
        self.learner.replay_region_counts()
    }

    /// Per start region: replay draws so far and the draws EPR's priorities made expected
    /// (None without a replay buffer).
    pub fn replay_draws(&self) -> Option<(Vec<u64>, Vec<f64>)> {
        self.learner.replay_draws()
    }

    /// Per grid cell: how many states on it were used for learning.
    pub fn used_per_cell(&self) -> &[u64] {
        self.learner.used_per_cell()
    }

    /// Draws the start region: uniform, or ∝ the EID weights.
    fn draw_region(&mut self) -> usize {
        match &self.start_weights {
            None => self.starts.index(self.env.n_regions()),
            Some(w) => {
                let total: f64 = w.iter().sum();
                let mut u = self.starts.uniform() * total;
                for (i, &p) in w.iter().enumerate() {
                    if u < p {
                        return i;
                    }
                    u -= p;
                }
                w.iter().rposition(|&p| p > 0.0).unwrap_or(0)
            }
        }
    }

    /// Runs the next episode and returns its record.
    pub fn run_episode(&mut self) -> EpisodeRecord {
        let region = self.draw_region();
        let start = self.env.sample_initial(region, &mut self.starts);
        self.start_counts[region] += 1;
        let input = EpisodeInput {
            start,
            region: region as u32,
            horizon: self.cfg.horizon,
            episode: self.episode,
            episodes: self.cfg.episodes,
        };
        let epsilon = self.learner.exploration();
        let rngs = Streams { env: &mut self.env_rng, explore: &mut self.explore, replay: &mut self.replay };
        let stats = self.learner.run_episode(self.env, input, rngs);
        let rec = EpisodeRecord {
            episode: self.episode,
            region: region as u32,
            stats,
            epsilon,
            elapsed: self.elapsed_before + self.clock.elapsed().as_secs_f64(),
        };
        self.records.push(rec);
        self.episode += 1;
        self.track_best();
        rec
    }

    /// Keeps the network if the last [`BEST_WINDOW`] training returns have the highest mean
    /// so far. The mean is summed afresh over the window (in episode order), so it does not
    /// depend on where a run was resumed.
    fn track_best(&mut self) {
        let n = self.records.len();
        if n < BEST_WINDOW {
            return;
        }
        let score = window_mean(&self.records);
        if self.best.as_ref().is_none_or(|b| score > b.score) {
            let params = self.learner.policy().net.params;
            self.best = Some(BestPolicy { score, episode: self.episode, params });
        }
    }

    /// The best policy by the training window ([`BestPolicy`]), with the network's shape
    /// and action rule.
    pub fn best_policy(&self) -> Option<(Policy, &BestPolicy)> {
        self.best.as_ref().map(|b| {
            let mut p = self.learner.policy();
            p.net.params.clone_from(&b.params);
            (p, b)
        })
    }

    /// `metrics.csv`: one row per episode.
    pub fn metrics_csv(&self) -> String {
        let mut s = String::with_capacity(self.records.len() * 64 + 128);
        s.push_str("episode,start_row,start_col,steps,return,discounted_return,outcome,epsilon,mean_loss,elapsed_s\n");
        let cells = self.env.region_cells();
        for r in &self.records {
            let (row, col) = cells[r.region as usize];
            let eps = if r.epsilon.is_nan() { String::new() } else { format!("{:.6}", r.epsilon) };
            let loss = if r.stats.mean_loss.is_nan() { String::new() } else { format!("{:.6}", r.stats.mean_loss) };
            let _ = writeln!(
                s,
                "{},{},{},{},{},{:.6},{},{},{},{:.3}",
                r.episode,
                row,
                col,
                r.stats.steps,
                r.stats.ret,
                r.stats.disc_ret,
                r.stats.end.as_str(),
                eps,
                loss,
                r.elapsed
            );
        }
        s
    }

    /// The complete state as checkpoint bytes; `config` (the resolved configuration) is
    /// stored and handed back to the matcher on resume, with the environment's fingerprint.
    pub fn checkpoint(&self, config: &str) -> Vec<u8> {
        let mut w = Writer::default();
        w.str(config);
        w.u64(esrl_env::fingerprint(self.env));
        w.u64(self.episode);
        for r in [&self.starts, &self.env_rng, &self.explore, &self.replay] {
            write_rng(&mut w, r);
        }
        match &self.start_weights {
            None => w.u8(0),
            Some(v) => {
                w.u8(1);
                w.f64s(v);
            }
        }
        w.u64s(&self.start_counts);
        w.f64(self.elapsed_before + self.clock.elapsed().as_secs_f64());
        w.u64(self.records.len() as u64);
        for r in &self.records {
            w.u64(r.episode);
            w.u32(r.region);
            w.u32(r.stats.steps);
            w.f64(r.stats.ret);
            w.f64(r.stats.disc_ret);
            w.u8(r.stats.end.code());
            w.f64(r.stats.mean_loss);
            w.f64(r.epsilon);
            w.f64(r.elapsed);
        }
        match &self.best {
            None => w.u8(0),
            Some(b) => {
                w.u8(1);
                w.f64(b.score);
                w.u64(b.episode);
                w.f32s(&b.params);
            }
        }
        w.u8(self.learner.checkpoint_tag());
        self.learner.write(&mut w);
        let mut out = Vec::with_capacity(w.buf.len() + 24);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&(w.buf.len() as u64).to_le_bytes());
        out.extend_from_slice(&checksum(VERSION, &w.buf).to_le_bytes());
        out.extend_from_slice(&w.buf);
        out
    }

    /// Restores a run from checkpoint bytes. `same_config` is given the configuration stored
    /// in the checkpoint and says whether it is the run's (compare values, not text); the
    /// environment must be the one the checkpoint was written with. Every value read is
    /// checked, so damaged bytes give an error, never a panic or a silently different run.
    pub fn resume(
        env: &'e E,
        cfg: &TrainConfig,
        same_config: &dyn Fn(&str) -> bool,
        bytes: &[u8],
    ) -> Result<Self, CheckpointError> {
        let mut t = Trainer::new(env, cfg);
        let mut r = Reader::new(bytes);
        if r.take(8, "magic")? != MAGIC {
            return Err(CheckpointError::Format("the file does not start with ESRLCKPT".into()));
        }
        let v = r.u32("version")?;
        if (2..=VERSION).contains(&v) {
            let len = r.u64("payload length")?;
            let crc = r.u32("checksum")?;
            let payload = r.take(r.remaining(), "payload")?;
            if (payload.len() as u64) < len {
                return Err(CheckpointError::Truncated("payload"));
            }
            if payload.len() as u64 > len {
                return Err(CheckpointError::Corrupt(format!(
                    "{} bytes follow the {len}-byte payload its header announces (something was appended to the file)",
                    payload.len() as u64 - len
                )));
            }
            if checksum(v, payload) != crc {
                return Err(CheckpointError::Corrupt(
                    "its checksum does not match (the file was changed or damaged after writing)".into(),
                ));
            }
            r = Reader::with_version(payload, v);
        } else if v == 1 {
            r = Reader::with_version(r.take(r.remaining(), "payload")?, 1);
        } else {
            return Err(CheckpointError::Format(format!("checkpoint version {v}, this esrl reads 1 to {VERSION}")));
        }
        if !same_config(&r.str("config")?) {
            return Err(CheckpointError::Mismatch(
                "the run's config.toml differs from the one the checkpoint was written with".into(),
            ));
        }
        if v >= 2 && r.u64("environment fingerprint")? != esrl_env::fingerprint(env) {
            return Err(CheckpointError::Mismatch(format!(
                "the environment {} is not the one the run was trained on (was the map or layout file edited?)",
                env.name()
            )));
        }
        t.episode = r.u64("episode")?;
        t.starts = read_rng(&mut r)?;
        t.env_rng = read_rng(&mut r)?;
        t.explore = read_rng(&mut r)?;
        t.replay = read_rng(&mut r)?;
        t.start_weights = match r.u8("start weights")? {
            1 => Some(r.f64s("start weights")?),
            _ => None,
        };
        t.start_counts = r.u64s("start counts")?;
        t.elapsed_before = r.f64("elapsed")?;
        let n = r.u64("records")? as usize;
        // 57 bytes a record: the count cannot reserve more than the file holds.
        t.records = Vec::with_capacity(n.min(r.remaining() / 57));
        for _ in 0..n {
            let episode = r.u64("record")?;
            let region = r.u32("record")?;
            let steps = r.u32("record")?;
            let ret = r.f64("record")?;
            let disc_ret = r.f64("record")?;
            let end =
                EpisodeEnd::from_code(r.u8("record")?).ok_or(CheckpointError::Format("bad outcome code".into()))?;
            let mean_loss = r.f64("record")?;
            let epsilon = r.f64("record")?;
            let elapsed = r.f64("record")?;
            t.records.push(EpisodeRecord {
                episode,
                region,
                stats: EpisodeStats { steps, ret, disc_ret, end, mean_loss },
                epsilon,
                elapsed,
            });
        }
        if v >= 4 {
            t.best = match r.u8("best policy")? {
                0 => None,
                1 => {
                    let score = r.f64("best policy score")?;
                    let episode = r.u64("best policy episode")?;
                    let params = r.f32s("best policy")?;
                    Some(BestPolicy { score, episode, params })
                }
                _ => return Err(CheckpointError::Format("bad best-policy flag".into())),
            };
        }
        if r.u8("learner")? != t.learner.checkpoint_tag() {
            return Err(CheckpointError::Mismatch("the checkpoint holds another algorithm".into()));
        }
        t.learner.read(&mut r)?;
        if !r.is_empty() {
            return Err(CheckpointError::Format("trailing bytes after the checkpoint".into()));
        }
        t.validate_loaded()?;
        t.clock = std::time::Instant::now();
        Ok(t)
    }

    /// Checks every count and index restored from a checkpoint against the environment.
    fn validate_loaded(&self) -> Result<(), CheckpointError> {
        let bad = |m: String| Err(CheckpointError::Corrupt(m));
        let n_regions = self.env.n_regions();
        if self.records.len() as u64 != self.episode || self.episode > self.cfg.episodes {
            return bad(format!(
                "{} episode records for episode {} of {}",
                self.records.len(),
                self.episode,
                self.cfg.episodes
            ));
        }
        if let Some(i) =
            self.records.iter().enumerate().position(|(i, r)| r.episode != i as u64 || r.region as usize >= n_regions)
        {
            return bad(format!("episode record {i} is out of order or names a region that does not exist"));
        }
        if self.start_counts.len() != n_regions {
            return bad(format!("{} start counts for {n_regions} regions", self.start_counts.len()));
        }
        if let Some(w) = &self.start_weights {
            if w.len() != n_regions || w.iter().any(|&v| !(v.is_finite() && v >= 0.0)) || w.iter().sum::<f64>() <= 0.0 {
                return bad("EID start weights are not one non-negative weight per region".into());
            }
        }
        if !(self.elapsed_before.is_finite() && self.elapsed_before >= 0.0) {
            return bad("elapsed time is not a non-negative number".into());
        }
        if let Some(b) = &self.best {
            let n = self.learner.policy().net.params.len();
            if b.params.len() != n
                || b.params.iter().any(|v| !v.is_finite())
                || !b.score.is_finite()
                || b.episode < BEST_WINDOW as u64
                || b.episode > self.episode
                || window_mean(&self.records[..b.episode as usize]) != b.score
            {
                return bad(format!(
                    "the best network by the training window ({} values, episode {}) does not fit the run",
                    b.params.len(),
                    b.episode
                ));
            }
        }
        self.learner.validate(self.env)
    }
}
