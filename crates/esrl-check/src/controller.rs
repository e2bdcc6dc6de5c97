//! What the checker needs of a policy: actions (or action distributions) for a batch of
//! observations. [`esrl_nn::Policy`] is one; a binding can supply another (a Python
//! callable, say) without the checker knowing.

use esrl_nn::{ActionRule, Policy, Workspace};

/// A policy as the checker sees it.
pub trait Controller: Sync {
    /// Observation length it takes.
    fn n_inputs(&self) -> usize;
    /// Actions it chooses among.
    fn n_actions(&self) -> usize;
    /// Whether it draws its action at random (then it consumes one uniform number per
    /// state, from the run's own stream, so results stay reproducible).
    fn samples(&self) -> bool;
    /// Actions for `batch` observations (row-major); `u[i]` is row i's uniform number when
    /// [`Controller::samples`].
    fn act_batch(&self, obs: &[f32], batch: usize, ws: &mut Workspace, u: &[f64], actions: &mut Vec<usize>);
    /// Action distributions for `batch` observations, row-major `batch × n_actions` into
    /// `probs` (a point mass for a deterministic controller).
    fn probs_batch(&self, obs: &[f32], batch: usize, ws: &mut Workspace, probs: &mut Vec<f32>);
}

impl Controller for Policy {
    fn n_inputs(&self) -> usize {
        self.net.n_in()
    }

    fn n_actions(&self) -> usize {
        self.net.n_out()
    }

    fn samples(&self) -> bool {
        self.rule == ActionRule::Sample
    }

    fn act_batch(&self, obs: &[f32], batch: usize, ws: &mut Workspace, u: &[f64], actions: &mut Vec<usize>) {
        Policy::act_batch(self, obs, batch, ws, u, actions)
    }

    fn probs_batch(&self, obs: &[f32], batch: usize, ws: &mut Workspace, probs: &mut Vec<f32>) {
        let n = self.net.n_out();
        let out = self.net.infer(obs, batch, ws);
        probs.clear();
        probs.resize(batch * n, 0.0);
        for (row, p) in out.chunks_exact(n).zip(probs.chunks_exact_mut(n)) {
            match self.rule {
                ActionRule::Greedy => p[esrl_nn::argmax(row)] = 1.0,
                ActionRule::Sample => esrl_nn::softmax(row, p),
            }
        }
    }
}
