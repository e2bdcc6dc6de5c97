//! A policy: a network plus the rule that turns its outputs into an action.

use crate::mlp::{argmax, Mlp, Scratch, Workspace};

/// How outputs become actions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActionRule {
    /// The action with the largest output (Q-networks; ties to the lowest index).
    Greedy,
    /// Sample from the softmax of the outputs (actor networks).
    Sample,
}

impl ActionRule {
    /// `greedy` or `sample`.
    pub fn as_str(self) -> &'static str {
        match self {
            ActionRule::Greedy => "greedy",
            ActionRule::Sample => "sample",
        }
    }
}

/// The controller being checked or run: a network and its action rule.
#[derive(Clone, Debug, PartialEq)]
pub struct Policy {
    /// The network.
    pub net: Mlp,
    /// How its outputs pick actions.
    pub rule: ActionRule,
}

/// Softmax of `logits` into `probs` (numerically stable).
pub fn softmax(logits: &[f32], probs: &mut [f32]) {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for (p, &z) in probs.iter_mut().zip(logits) {
        *p = (z - max).exp();
        sum += *p;
    }
    for p in probs.iter_mut() {
        *p /= sum;
    }
}

/// Index drawn from `probs` with the uniform number `u` in [0, 1) (inverse CDF).
pub fn sample_index(probs: &[f32], u: f64) -> usize {
    let mut acc = 0.0f64;
    for (i, &p) in probs.iter().enumerate() {
        acc += p as f64;
        if u < acc {
            return i;
        }
    }
    // Rounding left u above the last partial sum: the last action with positive probability.
    probs.iter().rposition(|&p| p > 0.0).unwrap_or(probs.len() - 1)
}

impl Policy {
    /// The action for one observation; `u` is a uniform number in [0, 1) used only by
    /// [`ActionRule::Sample`].
    pub fn act_one(&self, obs: &[f32], scratch: &mut Scratch, u: f64) -> usize {
        match self.rule {
            ActionRule::Greedy => self.net.argmax_one(obs, scratch),
            ActionRule::Sample => {
                let logits = self.net.forward_one(obs, scratch).to_vec();
                let mut p = vec![0.0; logits.len()];
                softmax(&logits, &mut p);
                sample_index(&p, u)
            }
        }
    }

    /// Actions for `batch` observations (row-major); `u[i]` as in [`Policy::act_one`].
    pub fn act_batch(&self, obs: &[f32], batch: usize, ws: &mut Workspace, u: &[f64], actions: &mut Vec<usize>) {
        let out = self.net.infer(obs, batch, ws);
        let n = self.net.n_out();
        actions.clear();
        // Softmax scratch on the stack for the usual action counts (no allocation per call).
        let mut stack = [0f32; 16];
        let mut heap = Vec::new();
        let p: &mut [f32] = if n <= stack.len() {
            &mut stack[..n]
        } else {
            heap.resize(n, 0.0);
            &mut heap
        };
        for (b, row) in out.chunks_exact(n).enumerate() {
            actions.push(match self.rule {
                ActionRule::Greedy => argmax(row),
                ActionRule::Sample => {
                    softmax(row, p);
                    sample_index(p, u[b])
                }
            });
        }
    }

    /// The action distribution for one observation (a point mass for greedy policies).
    pub fn action_probs(&self, obs: &[f32], scratch: &mut Scratch) -> Vec<f32> {
        let out = self.net.forward_one(obs, scratch).to_vec();
        let mut p = vec![0.0; out.len()];
        match self.rule {
            ActionRule::Greedy => p[argmax(&out)] = 1.0,
            ActionRule::Sample => softmax(&out, &mut p),
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_and_inverse_cdf_sampling() {
        let mut p = [0.0; 3];
        softmax(&[0.0, (2.0f32).ln(), 0.0], &mut p);
        assert!((p[0] - 0.25).abs() < 1e-6 && (p[1] - 0.5).abs() < 1e-6);
        assert_eq!(sample_index(&p, 0.1), 0);
        assert_eq!(sample_index(&p, 0.3), 1);
        assert_eq!(sample_index(&p, 0.76), 2);
        assert_eq!(sample_index(&[0.5, 0.5, 0.0], 0.999_999_999), 1);
    }
}
