//! Lockstep simulation of the policy-induced chain: many runs advance together so that the
//! network evaluates whole batches of states. Slots are refilled as runs end (continuous
//! batching). Every run draws from its own stream `(seed, region, run index)`, so outcomes
//! do not depend on batch size, thread count or order.

use crate::Controller;
use esrl_env::{Environment, Purpose, Rng, Status};
use esrl_nn::Workspace;

/// The outcome of one simulated run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunOutcome {
    /// Reached a goal within the step limit.
    pub goal: bool,
    /// Discounted return.
    pub ret: f64,
    /// Steps taken.
    pub steps: u32,
}

/// Reusable buffers of a simulator (one per thread), and the flag that stops it.
#[derive(Default)]
pub struct SimBuffers {
    ws: Workspace,
    obs: Vec<f32>,
    u: Vec<f64>,
    actions: Vec<usize>,
    stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

impl SimBuffers {
    /// Buffers of a simulation that ends early, its outcomes incomplete, once `stop` is set
    /// (looked at every lockstep step: well under a millisecond).
    pub fn stopped_by(stop: std::sync::Arc<std::sync::atomic::AtomicBool>) -> SimBuffers {
        SimBuffers { stop: Some(stop), ..SimBuffers::default() }
    }

    /// Whether the stop flag is set.
    pub fn stopped(&self) -> bool {
        self.stop.as_ref().is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed))
    }
}

struct Slot<S> {
    run: u64,
    state: S,
    rng: Rng,
    disc: f64,
    ret: f64,
    steps: u32,
}

/// Largest number of runs advanced together.
pub const LOCKSTEP: usize = 1024;

/// Simulates runs `first..last` of `region`, writing run `first + i` to `out[i]`.
#[allow(clippy::too_many_arguments)] // the run's full specification
pub fn simulate<E: Environment, P: Controller + ?Sized>(
    env: &E,
    policy: &P,
    region: usize,
    seed: u64,
    horizon: usize,
    gamma: f64,
    first: u64,
    last: u64,
    buf: &mut SimBuffers,
    out: &mut Vec<RunOutcome>,
) {
    out.clear();
    out.resize((last - first) as usize, RunOutcome { goal: false, ret: 0.0, steps: 0 });
    let n_in = env.obs_len();
    let start = |run: u64| {
        let mut rng = Rng::stream(seed, Purpose::Evaluation, region as u64, run);
        let state = env.sample_initial(region, &mut rng);
        Slot { run, state, rng, disc: 1.0, ret: 0.0, steps: 0 }
    };
    let mut next = first;
    let mut slots: Vec<Slot<E::State>> = Vec::with_capacity(LOCKSTEP);
    while slots.len() < LOCKSTEP && next < last {
        slots.push(start(next));
        next += 1;
    }
    while !slots.is_empty() {
        if buf.stopped() {
            return;
        }
        let b = slots.len();
        buf.obs.resize(b * n_in, 0.0);
        buf.u.clear();
        for (i, s) in slots.iter_mut().enumerate() {
            env.observe(&s.state, &mut buf.obs[i * n_in..(i + 1) * n_in]);
            if policy.samples() {
                buf.u.push(s.rng.uniform());
            }
        }
        policy.act_batch(&buf.obs, b, &mut buf.ws, &buf.u, &mut buf.actions);
        let mut i = 0;
        while i < slots.len() {
            let s = &mut slots[i];
            let tr = env.step(&s.state, buf.actions[i], &mut s.rng);
            s.ret += s.disc * tr.reward as f64;
            s.disc *= gamma;
            s.steps += 1;
            s.state = tr.state;
            let done = tr.status.is_terminal() || s.steps as usize >= horizon;
            if done {
                out[(s.run - first) as usize] =
                    RunOutcome { goal: tr.status == Status::Goal, ret: s.ret, steps: s.steps };
                if next < last {
                    slots[i] = start(next);
                    next += 1;
                    // The refilled slot acts at the next lockstep step: its action for this
                    // step was computed for the finished run, so skip it now.
                    i += 1;
                } else {
                    slots.swap_remove(i);
                    buf.actions.swap_remove(i);
                }
            } else {
                i += 1;
            }
        }
    }
}
