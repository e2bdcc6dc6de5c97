//! Advantage actor-critic, single environment (the paper's Algorithm 2, section 2.3):
//! separate actor π_θ (softmax over logits) and critic V_φ networks with their own Adam
//! optimisers, generalised advantage estimation (eq. 11, λ = 0.9), entropy regularisation,
//! one update at the end of each episode.
//!
//! Choices where the paper is silent: the critic regresses on the discounted return G_t
//! (eq. 10) with the critic's bootstrap V(s_T) added when the episode was truncated; losses
//! are means over the episode's steps; advantages are not normalised.

use crate::codec::{CheckpointError, Reader, Writer};
use crate::config::A2cConfig;
use crate::episode::{EpisodeAcc, EpisodeStats};
use crate::learner::{EpisodeInput, Learner, Streams};
use esrl_env::{Environment, Rng};
use esrl_nn::policy::sample_index;
use esrl_nn::{softmax, ActionRule, Adam, Head, Mlp, MlpSpec, Policy, Scratch, Workspace};

/// An A2C agent.
#[derive(Clone, Debug)]
pub struct A2c {
    cfg: A2cConfig,
    gamma: f64,
    /// The actor π_θ (logits).
    pub actor: Mlp,
    /// The critic V_φ.
    pub critic: Mlp,
    adam_actor: Adam,
    adam_critic: Adam,
    /// Updates done.
    pub updates: u64,
    /// Per grid cell: how many states on it were used in updates.
    pub used_per_cell: Vec<u64>,
    ws: Workspace,
    scratch: Scratch,
    obs: Vec<f32>,
    actions: Vec<usize>,
    rewards: Vec<f32>,
    probs: Vec<f32>,
    grads_actor: Vec<f32>,
    grads_critic: Vec<f32>,
}

impl A2c {
    /// A fresh agent; both networks are initialised from `init` (actor first).
    pub fn new<E: Environment>(env: &E, cfg: &A2cConfig, hidden: &[usize], gamma: f64, init: &mut Rng) -> Self {
        let actor = Mlp::new(
            MlpSpec { input: env.obs_len(), hidden: hidden.to_vec(), output: env.n_actions(), head: Head::Linear },
            init,
        );
        let mut actor = actor;
        // The policy head starts near zero, so the initial policy is near uniform (as in the
        // usual A2C/PPO initialisation with gain 0.01 on the policy layer).
        let head = *actor.slots().last().expect("a head layer");
        for p in &mut actor.params[head.w..head.b + head.n_out] {
            *p *= 0.01;
        }
        let critic =
            Mlp::new(MlpSpec { input: env.obs_len(), hidden: hidden.to_vec(), output: 1, head: Head::Linear }, init);
        A2c {
            cfg: cfg.clone(),
            gamma,
            adam_actor: Adam::new(actor.params.len(), cfg.actor_lr as f32),
            adam_critic: Adam::new(critic.params.len(), cfg.critic_lr as f32),
            grads_actor: vec![0.0; actor.params.len()],
            grads_critic: vec![0.0; critic.params.len()],
            actor,
            critic,
            updates: 0,
            used_per_cell: vec![0; env.layout().cells.len()],
            ws: Workspace::default(),
            scratch: Scratch::default(),
            obs: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            probs: vec![0.0; env.n_actions()],
        }
    }

    /// The stochastic policy of the actor.
    pub fn policy(&self) -> Policy {
        Policy { net: self.actor.clone(), rule: ActionRule::Sample }
    }

    /// Runs one episode from `input.start`, sampling actions from π_θ with the exploration
    /// stream, then updates actor and critic once.
    pub fn run_episode<E: Environment>(
        &mut self,
        env: &E,
        input: EpisodeInput<E::State>,
        rngs: Streams,
    ) -> EpisodeStats {
        let (start, horizon, env_rng, explore) = (input.start, input.horizon, rngs.env, rngs.explore);
        let n_in = env.obs_len();
        let mut acc = EpisodeAcc::new(self.gamma);
        self.obs.clear();
        self.actions.clear();
        self.rewards.clear();
        let mut s = start;
        let mut last = None;
        let mut terminal = false;
        for _t in 0..horizon {
            let k = self.obs.len();
            self.obs.resize(k + n_in, 0.0);
            env.observe(&s, &mut self.obs[k..]);
            self.used_per_cell[env.cell_index(&s)] += 1;
            let logits = self.actor.forward_one(&self.obs[k..], &mut self.scratch);
            softmax(logits, &mut self.probs);
            let a = sample_index(&self.probs, explore.uniform());
            let tr = env.step(&s, a, env_rng);
            acc.step(tr.reward, tr.status);
            self.actions.push(a);
            self.rewards.push(tr.reward);
            if tr.status.is_terminal() {
                terminal = true;
                break;
            }
            s = tr.state;
            last = Some(s);
        }
        // Truncated: the critic's value of the state reached bootstraps the tail.
        let bootstrap = match (terminal, last) {
            (false, Some(s_t)) => {
                let mut o = vec![0.0; n_in];
                env.observe(&s_t, &mut o);
                self.critic.forward_one(&o, &mut self.scratch)[0] as f64
            }
            _ => 0.0,
        };
        let loss = self.update(n_in, bootstrap);
        let mut stats = acc.finish();
        stats.mean_loss = loss;
        stats
    }

    /// One actor and one critic update on the stored episode; returns the critic loss.
    fn update(&mut self, n_in: usize, bootstrap: f64) -> f64 {
        let t_len = self.actions.len();
        let n_act = self.actor.n_out();
        let (g, lambda) = (self.gamma, self.cfg.gae_lambda);
        // Critic values V_φ(S_t) for t < T, and V(S_T) = bootstrap.
        let values: Vec<f64> = self.critic.forward(&self.obs, t_len, &mut self.ws).iter().map(|&v| v as f64).collect();
        let v_next = |t: usize| if t + 1 < t_len { values[t + 1] } else { bootstrap };
        // GAE (eq. 11): A_t = Σ_k (γλ)^(k−t) δ_k, δ_k = R_{k+1} + γ V(S_{k+1}) − V(S_k).
        let mut adv = vec![0.0; t_len];
        let mut running = 0.0;
        for t in (0..t_len).rev() {
            let delta = self.rewards[t] as f64 + g * v_next(t) - values[t];
            running = delta + g * lambda * running;
            adv[t] = running;
        }
        // Returns G_t (with the bootstrap at truncation) for the critic (eq. 10).
        let mut ret = vec![0.0; t_len];
        let mut acc = bootstrap;
        for t in (0..t_len).rev() {
            acc = self.rewards[t] as f64 + g * acc;
            ret[t] = acc;
        }
        // Critic: L = (1/T) Σ (V(S_t) − G_t)².
        let mut d_v = vec![0.0f32; t_len];
        let mut critic_loss = 0.0;
        for t in 0..t_len {
            let e = values[t] - ret[t];
            critic_loss += e * e / t_len as f64;
            d_v[t] = (2.0 * e / t_len as f64) as f32;
        }
        self.critic.backward(&mut self.ws, &d_v, &mut self.grads_critic);
        self.adam_critic.step(&mut self.critic.params, &self.grads_critic);
        // Actor (eq. 9): L = −(1/T) Σ [log π(A_t|S_t)·A_t + β·H(π(·|S_t))]; gradient with
        // respect to the logits z: −(1/T)[A_t(1[j=A_t] − π_j) − β·π_j(log π_j + H)].
        let logits = self.actor.forward(&self.obs, t_len, &mut self.ws).to_vec();
        let mut d_logits = vec![0.0f32; t_len * n_act];
        let beta = self.cfg.entropy;
        for t in 0..t_len {
            softmax(&logits[t * n_act..(t + 1) * n_act], &mut self.probs);
            let h: f64 = self.probs.iter().map(|&p| if p > 0.0 { -(p as f64) * (p as f64).ln() } else { 0.0 }).sum();
            for j in 0..n_act {
                let p = self.probs[j] as f64;
                let ind = if j == self.actions[t] { 1.0 } else { 0.0 };
                let logp = if p > 0.0 { p.ln() } else { 0.0 };
                let grad = -(adv[t] * (ind - p) - beta * p * (logp + h)) / t_len as f64;
                d_logits[t * n_act + j] = grad as f32;
            }
        }
        self.actor.backward(&mut self.ws, &d_logits, &mut self.grads_actor);
        self.adam_actor.step(&mut self.actor.params, &self.grads_actor);
        let _ = n_in;
        self.updates += 1;
        critic_loss
    }

    /// Appends the agent's full state to a checkpoint.
    pub fn write(&self, w: &mut Writer) {
        for (net, adam) in [(&self.actor, &self.adam_actor), (&self.critic, &self.adam_critic)] {
            w.f32s(&net.params);
            w.u64(adam.t);
            w.f32s(&adam.m);
            w.f32s(&adam.v);
        }
        w.u64(self.updates);
        w.u64s(&self.used_per_cell);
    }

    /// Restores the state written by [`A2c::write`].
    pub fn read(&mut self, r: &mut Reader) -> Result<(), CheckpointError> {
        for (net, adam) in [(&mut self.actor, &mut self.adam_actor), (&mut self.critic, &mut self.adam_critic)] {
            let n = net.params.len();
            let p = r.f32s("a2c network")?;
            if p.len() != n {
                return Err(CheckpointError::Mismatch(format!("a2c network has {} values, expected {n}", p.len())));
            }
            net.params = p;
            adam.t = r.u64("a2c adam steps")?;
            adam.m = r.f32s("a2c adam moments")?;
            adam.v = r.f32s("a2c adam moments")?;
            if adam.m.len() != n || adam.v.len() != n {
                return Err(CheckpointError::Mismatch("a2c optimiser state has the wrong size".into()));
            }
        }
        self.updates = r.u64("a2c updates")?;
        self.used_per_cell = r.u64s("cell use counts")?;
        Ok(())
    }

    /// Checks the state restored by [`A2c::read`] against a grid of `cells` cells.
    pub fn validate(&self, cells: usize) -> Result<(), CheckpointError> {
        if self.used_per_cell.len() != cells {
            return Err(CheckpointError::Corrupt("cell use counts do not match the grid".into()));
        }
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        for (net, adam) in [(&self.actor, &self.adam_actor), (&self.critic, &self.adam_critic)] {
            if !finite(&net.params) || !finite(&adam.m) || !finite(&adam.v) {
                return Err(CheckpointError::Corrupt("a network or optimiser value is not finite".into()));
            }
        }
        Ok(())
    }
}

impl<E: Environment> Learner<E> for A2c {
    fn run_episode(&mut self, env: &E, input: EpisodeInput<E::State>, rngs: Streams) -> EpisodeStats {
        A2c::run_episode(self, env, input, rngs)
    }
    fn policy(&self) -> Policy {
        A2c::policy(self)
    }
    fn exploration(&self) -> f64 {
        f64::NAN
    }
    fn used_per_cell(&self) -> &[u64] {
        &self.used_per_cell
    }
    fn checkpoint_tag(&self) -> u8 {
        1
    }
    fn write(&self, w: &mut Writer) {
        A2c::write(self, w)
    }
    fn read(&mut self, r: &mut Reader) -> Result<(), CheckpointError> {
        A2c::read(self, r)
    }
    fn validate(&self, env: &E) -> Result<(), CheckpointError> {
        A2c::validate(self, env.layout().cells.len())
    }
}
