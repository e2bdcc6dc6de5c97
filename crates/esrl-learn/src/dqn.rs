//! Deep Q-learning with soft target updates: DQN, DQNPR and dueling DQN (the paper's
//! Algorithm 1 and sections 2.2 and 2.4). EID and EPR plug in through the start distribution
//! (the trainer) and [`Dqn::set_region_priorities`].
//!
//! Differences from the printed paper (see `docs/decisions.md`): the soft update is
//! θ' ← τ·θ + (1−τ)·θ' (#soft-target-update); the DQNPR priority is Schaul's (|δ| + ε_p)^α
//! with the target network on the bootstrap side (#dqnpr-priority); dueling DQN has two
//! separate streams V and A as in eq. 13 (#dueling-streams) and subtracts the mean advantage
//! by default (#dueling-aggregation). Choices where the paper is silent: Adam
//! (#optimiser-and-loss), batch 64 and one learning step per environment step once the buffer
//! holds a batch (#batch-size-and-learning-start), ε decayed once per episode
//! (#exploration-schedule).

use crate::codec::{CheckpointError, Reader, Writer};
use crate::config::{DqnConfig, Loss, ReplayKind};
use crate::episode::{EpisodeAcc, EpisodeStats};
use crate::learner::{EpisodeInput, Learner, Streams};
use crate::replay::{Prioritized, RegionPriorities, ReplayBuffer, Stored};
use esrl_env::{Environment, Rng, StateCodec};
use esrl_nn::{ActionRule, Adam, Head, Mlp, MlpSpec, Policy, Scratch, SparseBatch, Workspace};

/// A DQN-family agent: online and target networks, optimiser, replay, ε.
#[derive(Clone, Debug)]
pub struct Dqn<S> {
    cfg: DqnConfig,
    gamma: f32,
    /// The online network Q_θ.
    pub online: Mlp,
    /// The target network Q_θ'.
    pub target: Mlp,
    adam: Adam,
    /// The parameter ranges that learn, where some are fixed at zero (two dueling streams).
    live: Option<Vec<(usize, usize)>>,
    /// The replay buffer D.
    pub buffer: ReplayBuffer<S>,
    per: Option<Prioritized>,
    regions: RegionPriorities,
    /// Current exploration rate ε.
    pub epsilon: f64,
    /// Importance-sampling exponent β (DQNPR: `per_beta0`, or annealed linearly from it to 1
    /// over the run).
    pub beta: f64,
    /// Learning steps taken.
    pub learn_steps: u64,
    env_steps: u64,
    /// Per grid cell: how many sampled learning transitions started on it.
    pub used_per_cell: Vec<u64>,
    /// Per start region: replay draws of its transitions so far (all learning steps).
    pub replay_draws: Vec<u64>,
    /// Per start region: the draws EPR's priorities made expected so far (count × priority
    /// over the total, at the moment of each draw); stays 0 before the first stage.
    pub replay_expected: Vec<f64>,
    ws_online: Workspace,
    ws_target: Workspace,
    scratch: Scratch,
    grads: Vec<f32>,
    obs: Vec<f32>,
    obs_s: Vec<f32>,
    obs_s2: Vec<f32>,
    /// The batch's observations as changes from the environment's base observation, when
    /// it has one (MiniGrid).
    sparse_s: SparseBatch,
    sparse_s2: SparseBatch,
    slots: Vec<usize>,
    weights: Vec<f32>,
    /// The sampled actions, and ∂L/∂Q at each (the loss's only nonzero gradient entries).
    actions: Vec<usize>,
    d_out: Vec<f32>,
    td: Vec<f64>,
    y: Vec<f32>,
}

impl<S: Copy + StateCodec> Dqn<S> {
    /// A fresh agent for `env` with hidden layers `hidden`, discount `gamma`; the networks are
    /// initialised from `init` (the target starts as a copy of the online network).
    pub fn new<E: Environment<State = S>>(
        env: &E,
        cfg: &DqnConfig,
        hidden: &[usize],
        gamma: f64,
        init: &mut Rng,
    ) -> Self {
        let head = if cfg.dueling {
            Head::Dueling {
                mean_subtract: cfg.dueling_mean,
                separate: cfg.dueling_streams == crate::config::DuelingStreams::Separate,
            }
        } else {
            Head::Linear
        };
        let spec = MlpSpec { input: env.obs_len(), hidden: hidden.to_vec(), output: env.n_actions(), head };
        let online = Mlp::new(spec, init);
        let n = online.params.len();
        let live = online.live_ranges();
        Dqn {
            cfg: cfg.clone(),
            gamma: gamma as f32,
            target: online.clone(),
            online,
            adam: Adam::new(n, cfg.lr as f32),
            live,
            buffer: ReplayBuffer::new(cfg.buffer_capacity, env.n_regions()),
            per: (cfg.replay == ReplayKind::Prioritized).then(|| Prioritized::new(cfg.per_alpha, cfg.per_eps)),
            regions: RegionPriorities::default(),
            epsilon: cfg.eps_start,
            beta: cfg.per_beta0,
            learn_steps: 0,
            env_steps: 0,
            used_per_cell: vec![0; env.layout().cells.len()],
            replay_draws: vec![0; env.n_regions()],
            replay_expected: vec![0.0; env.n_regions()],
            ws_online: Workspace::default(),
            ws_target: Workspace::default(),
            scratch: Scratch::default(),
            grads: vec![0.0; n],
            obs: vec![0.0; env.obs_len()],
            obs_s: Vec::new(),
            obs_s2: Vec::new(),
            sparse_s: SparseBatch::default(),
            sparse_s2: SparseBatch::default(),
            slots: Vec::new(),
            weights: Vec::new(),
            actions: Vec::new(),
            d_out: Vec::new(),
            td: Vec::new(),
            y: Vec::new(),
        }
    }

    /// The greedy policy of the online network.
    pub fn policy(&self) -> Policy {
        Policy { net: self.online.clone(), rule: ActionRule::Greedy }
    }

    /// EPR (eq. 16): every transition of region `i` gets priority `w[i]` from now on.
    pub fn set_region_priorities(&mut self, w: Vec<f64>) {
        self.regions.set_weights(&self.buffer, w);
    }

    /// Runs one episode from `input.start`, learning after every step.
    pub fn run_episode<E: Environment<State = S>>(
        &mut self,
        env: &E,
        input: EpisodeInput<S>,
        rngs: Streams,
    ) -> EpisodeStats {
        // DQNPR's β, when annealed, goes linearly from β0 to 1 over the run.
        if self.cfg.per_beta_anneal {
            let progress = input.episode as f64 / input.episodes.max(1) as f64;
            self.beta = self.cfg.per_beta0 + (1.0 - self.cfg.per_beta0) * progress.min(1.0);
        }
        let region = input.region;
        let mut acc = EpisodeAcc::new(self.gamma as f64);
        let mut s = input.start;
        for _t in 0..input.horizon {
            // ε-greedy action selection.
            let a = if rngs.explore.uniform() < self.epsilon {
                rngs.explore.index(env.n_actions())
            } else {
                env.observe(&s, &mut self.obs);
                self.online.argmax_one(&self.obs, &mut self.scratch)
            };
            let tr = env.step(&s, a, rngs.env);
            acc.step(tr.reward, tr.status);
            // Store (s, a, r, s') with the region of the episode's start state.
            let stored =
                Stored { s, s2: tr.state, reward: tr.reward, region, action: a as u8, status: tr.status.code() };
            let (slot, evicted) = self.buffer.push(stored);
            if let Some(p) = &mut self.per {
                p.on_push(slot);
            }
            self.regions.on_push(&self.buffer, slot, evicted);
            self.env_steps += 1;
            if self.buffer.len() >= self.cfg.learn_start.max(self.cfg.batch)
                && self.env_steps.is_multiple_of(self.cfg.train_every as u64)
            {
                let loss = self.learn(env, rngs.replay);
                acc.loss(loss);
            }
            if tr.status.is_terminal() {
                break;
            }
            s = tr.state;
        }
        // ε decays once per episode down to its floor.
        self.epsilon = (self.epsilon * self.cfg.eps_decay).max(self.cfg.eps_end);
        acc.finish()
    }

    /// One learning step on a sampled batch; returns the mean squared TD error (unweighted:
    /// DQNPR's importance weights scale the loss it descends, not this measure).
    pub fn learn<E: Environment<State = S>>(&mut self, env: &E, replay: &mut Rng) -> f64 {
        let b = self.cfg.batch;
        let (n_in, n_act) = (env.obs_len(), env.n_actions());
        // Sample the batch: uniform (or EPR's region priorities), or by TD priority (DQNPR).
        self.slots.clear();
        match &self.per {
            Some(p) => p.sample_batch(replay, b, &mut self.slots),
            None => {
                for _ in 0..b {
                    let slot = self.regions.sample(&self.buffer, replay);
                    self.slots.push(slot);
                }
            }
        }
        if self.per.is_none() {
            self.regions.add_expected(b, &mut self.replay_expected);
        }
        match &self.per {
            Some(p) => p.weights(&self.slots, self.buffer.len(), self.beta, &mut self.weights),
            None => {
                self.weights.clear();
                self.weights.resize(b, 1.0);
            }
        }
        // The observations: dense rows, or the few entries where each differs from the
        // environment's base observation (MiniGrid's static grid).
        let base = env.obs_base();
        if base.is_some() {
            self.sparse_s.clear();
            self.sparse_s2.clear();
        } else {
            self.obs_s.resize(b * n_in, 0.0);
            self.obs_s2.resize(b * n_in, 0.0);
        }
        for (k, &slot) in self.slots.iter().enumerate() {
            let t = self.buffer.get(slot);
            self.used_per_cell[env.cell_index(&t.s)] += 1;
            self.replay_draws[t.region as usize] += 1;
            // A terminal successor is never bootstrapped from (and may lie off the grid).
            let s2 = if t.terminal() { &t.s } else { &t.s2 };
            if base.is_some() {
                env.observe_changes(&t.s, &mut self.sparse_s.idx, &mut self.sparse_s.val);
                self.sparse_s.end_row();
                env.observe_changes(s2, &mut self.sparse_s2.idx, &mut self.sparse_s2.val);
                self.sparse_s2.end_row();
            } else {
                env.observe(&t.s, &mut self.obs_s[k * n_in..(k + 1) * n_in]);
                env.observe(s2, &mut self.obs_s2[k * n_in..(k + 1) * n_in]);
            }
        }
        // Targets y = r + γ·max_a' Q_θ'(s', a') (eq. 6), no bootstrap at terminal states;
        // truncation is not terminal, so it bootstraps.
        let q_next = match base {
            Some(base) => self.target.infer_sparse(base, &self.sparse_s2, &mut self.ws_target),
            None => self.target.infer(&self.obs_s2, b, &mut self.ws_target),
        };
        self.y.clear();
        for (k, &slot) in self.slots.iter().enumerate() {
            let t = self.buffer.get(slot);
            let row = &q_next[k * n_act..(k + 1) * n_act];
            let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            self.y.push(t.reward + if t.terminal() { 0.0 } else { self.gamma * max });
        }
        // TD loss L = mean_k w_k·ℓ(y_k − Q_θ(s_k, a_k)) and its gradient: squared (eq. 5/6,
        // ℓ(δ) = δ², ℓ' = 2δ) or Huber (ℓ(δ) = δ²/2 for |δ| ≤ 1, |δ| − 1/2 beyond; ℓ' = clip(δ)).
        let q = match base {
            Some(base) => self.online.forward_sparse(base, &self.sparse_s, &mut self.ws_online),
            None => self.online.forward(&self.obs_s, b, &mut self.ws_online),
        };
        self.actions.clear();
        self.d_out.clear();
        self.td.clear();
        let mut loss = 0.0f64;
        for (k, &slot) in self.slots.iter().enumerate() {
            let a = self.buffer.get(slot).action as usize;
            let delta = self.y[k] - q[k * n_act + a];
            self.td.push(delta as f64);
            loss += (delta * delta) as f64;
            // ∂L/∂Q(s_k, a_k); the loss reaches no other output.
            self.actions.push(a);
            let slope = match self.cfg.loss {
                Loss::Mse => 2.0 * delta,
                Loss::Huber => delta.clamp(-1.0, 1.0),
            };
            self.d_out.push(-self.weights[k] * slope / b as f32);
        }
        self.online.backward_one_hot(&mut self.ws_online, &self.actions, &self.d_out, &mut self.grads);
        // Adam, then the soft target update, after every learning step (one pass; with two
        // dueling streams over the weights that learn only: the others stay +0 either way).
        let tau = self.cfg.tau as f32;
        match &self.live {
            Some(live) => {
                self.adam.step_tracking_ranges(&mut self.online.params, &self.grads, &mut self.target.params, tau, live)
            }
            None => self.adam.step_tracking(&mut self.online.params, &self.grads, &mut self.target.params, tau),
        }
        // DQNPR: refresh the priorities of the sampled batch (eq. 7, Schaul's form).
        if let Some(p) = &mut self.per {
            p.update_batch(&self.slots, &self.td);
        }
        self.learn_steps += 1;
        loss / b as f64
    }

    /// Appends the agent's full state to a checkpoint.
    pub fn write(&self, w: &mut Writer) {
        w.f32s(&self.online.params);
        w.f32s(&self.target.params);
        w.u64(self.adam.t);
        w.f32s(&self.adam.m);
        w.f32s(&self.adam.v);
        self.buffer.write(w);
        match &self.per {
            Some(p) => {
                w.u8(1);
                p.write(w);
            }
            None => w.u8(0),
        }
        self.regions.write(w);
        w.f64(self.epsilon);
        w.f64(self.beta);
        w.u64(self.learn_steps);
        w.u64(self.env_steps);
        w.u64s(&self.used_per_cell);
        w.u64s(&self.replay_draws);
        w.f64s(&self.replay_expected);
    }

    /// Restores the state written by [`Dqn::write`] into an agent built from the same
    /// configuration.
    pub fn read(&mut self, r: &mut Reader) -> Result<(), CheckpointError> {
        let params = |what: &'static str, r: &mut Reader, n: usize| -> Result<Vec<f32>, CheckpointError> {
            let v = r.f32s(what)?;
            if v.len() != n {
                return Err(CheckpointError::Mismatch(format!("{what} has {} values, the network {n}", v.len())));
            }
            Ok(v)
        };
        let n = self.online.params.len();
        self.online.params = params("online network", r, n)?;
        self.target.params = params("target network", r, n)?;
        self.adam.t = r.u64("adam steps")?;
        self.adam.m = params("adam first moments", r, n)?;
        self.adam.v = params("adam second moments", r, n)?;
        self.buffer = ReplayBuffer::read(r)?;
        self.per = match (r.u8("prioritized flag")?, self.cfg.replay) {
            (1, ReplayKind::Prioritized) => Some(Prioritized::read(r, self.cfg.per_alpha, self.cfg.per_eps)?),
            (0, ReplayKind::Uniform) => None,
            _ => return Err(CheckpointError::Mismatch("the checkpoint's replay sampling is not the run's".into())),
        };
        self.regions = RegionPriorities::read(r)?;
        self.epsilon = r.f64("epsilon")?;
        self.beta = r.f64("beta")?;
        self.learn_steps = r.u64("learning steps")?;
        self.env_steps = r.u64("environment steps")?;
        self.used_per_cell = r.u64s("cell use counts")?;
        if r.version() >= 3 {
            self.replay_draws = r.u64s("replay draws per region")?;
            self.replay_expected = r.f64s("expected replay draws per region")?;
        }
        Ok(())
    }

    /// Checks the state restored by [`Dqn::read`] against the environment: every index and
    /// state in range, so a damaged checkpoint is refused instead of panicking later.
    pub fn validate<E: Environment<State = S>>(&self, env: &E) -> Result<(), CheckpointError> {
        self.buffer.validate(self.cfg.buffer_capacity, env.n_regions(), env.n_actions(), |s| env.is_state(s))?;
        if let Some(p) = &self.per {
            p.validate(self.buffer.len())?;
        }
        self.regions.validate(&self.buffer, env.n_regions())?;
        if self.used_per_cell.len() != env.layout().cells.len() {
            return Err(CheckpointError::Corrupt("cell use counts do not match the grid".into()));
        }
        if self.replay_draws.len() != env.n_regions()
            || self.replay_expected.len() != env.n_regions()
            || self.replay_expected.iter().any(|v| !(v.is_finite() && *v >= 0.0))
        {
            return Err(CheckpointError::Corrupt("replay draw counts do not match the regions".into()));
        }
        if !(0.0..=1.0).contains(&self.epsilon) || !(0.0..=1.0).contains(&self.beta) {
            return Err(CheckpointError::Corrupt(format!("ε = {} or β = {} out of range", self.epsilon, self.beta)));
        }
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        if !finite(&self.online.params)
            || !finite(&self.target.params)
            || !finite(&self.adam.m)
            || !finite(&self.adam.v)
        {
            return Err(CheckpointError::Corrupt("a network or optimiser value is not finite".into()));
        }
        if self.adam.v.iter().any(|&v| v < 0.0) || self.adam.t != self.learn_steps {
            return Err(CheckpointError::Corrupt("the optimiser state does not fit the learning steps".into()));
        }
        // Two dueling streams: the weights between them, and their optimiser moments, are zero.
        // Exactly +0: the learning step skips these entries, which is only the full step's
        // bits when they are +0.
        let crossed =
            |v: &[f32]| self.online.fixed_zero().iter().any(|&(a, b)| v[a..b].iter().any(|&x| x.to_bits() != 0));
        if crossed(&self.online.params)
            || crossed(&self.target.params)
            || crossed(&self.adam.m)
            || crossed(&self.adam.v)
        {
            return Err(CheckpointError::Corrupt("a weight between the two dueling streams is not zero".into()));
        }
        Ok(())
    }
}

impl<E: Environment> Learner<E> for Dqn<E::State> {
    fn run_episode(&mut self, env: &E, input: EpisodeInput<E::State>, rngs: Streams) -> EpisodeStats {
        Dqn::run_episode(self, env, input, rngs)
    }
    fn policy(&self) -> Policy {
        Dqn::policy(self)
    }
    fn exploration(&self) -> f64 {
        self.epsilon
    }
    fn set_region_priorities(&mut self, w: Vec<f64>) -> Result<(), String> {
        Dqn::set_region_priorities(self, w);
        Ok(())
    }
    fn replay_region_counts(&self) -> Option<Vec<u64>> {
        Some(self.buffer.region_counts().to_vec())
    }
    fn replay_draws(&self) -> Option<(Vec<u64>, Vec<f64>)> {
        Some((self.replay_draws.clone(), self.replay_expected.clone()))
    }
    fn used_per_cell(&self) -> &[u64] {
        &self.used_per_cell
    }
    fn checkpoint_tag(&self) -> u8 {
        0
    }
    fn write(&self, w: &mut Writer) {
        Dqn::write(self, w)
    }
    fn read(&mut self, r: &mut Reader) -> Result<(), CheckpointError> {
        Dqn::read(self, r)
    }
    fn validate(&self, env: &E) -> Result<(), CheckpointError> {
        Dqn::validate(self, env)
    }
}
