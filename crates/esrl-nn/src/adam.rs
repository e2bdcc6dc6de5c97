//! Adam (Kingma and Ba) over a flat parameter vector, in PyTorch's formulation.

use crate::kernels::{adam_update, adam_update_tracking, adam_update_tracking_ranges, AdamStep};

/// Moments below this are set to zero (far below any value that moves a parameter).
const TINY: f32 = 1e-30;

/// Adam's state and hyperparameters.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    /// Learning rate.
    pub lr: f32,
    /// First-moment decay (0.9).
    pub beta1: f32,
    /// Second-moment decay (0.999).
    pub beta2: f32,
    /// Denominator offset (1e-8).
    pub eps: f32,
    /// Steps taken.
    pub t: u64,
    /// First moments.
    pub m: Vec<f32>,
    /// Second moments.
    pub v: Vec<f32>,
}

impl Adam {
    /// Fresh state for `n` parameters.
    pub fn new(n: usize, lr: f32) -> Self {
        Adam { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, t: 0, m: vec![0.0; n], v: vec![0.0; n] }
    }

    /// One update: `p -= lr · m̂ / (√v̂ + eps)` with bias-corrected moments.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) {
        let c = self.next_step(params, grads);
        adam_update(params, grads, &mut self.m, &mut self.v, c);
    }

    /// [`Adam::step`], then the soft update `target ← τ·params + (1 − τ)·target` in the same
    /// pass over the parameters (the bits of the two one after the other).
    pub fn step_tracking(&mut self, params: &mut [f32], grads: &[f32], target: &mut [f32], tau: f32) {
        assert_eq!(target.len(), params.len());
        let c = self.next_step(params, grads);
        adam_update_tracking(params, grads, &mut self.m, &mut self.v, c, target, tau);
    }

    /// [`Adam::step_tracking`] on the ranges `live` only (increasing, not overlapping): the
    /// other elements stay as they are. Where those are exactly +0 with +0 gradients (the
    /// weights between two dueling streams), the full step would leave them +0 too, so this
    /// gives the bits of [`Adam::step_tracking`] with less work.
    pub fn step_tracking_ranges(
        &mut self,
        params: &mut [f32],
        grads: &[f32],
        target: &mut [f32],
        tau: f32,
        live: &[(usize, usize)],
    ) {
        assert_eq!(target.len(), params.len());
        assert!(live.windows(2).all(|w| w[0].1 <= w[1].0) && live.iter().all(|&(a, b)| a <= b && b <= params.len()));
        let c = self.next_step(params, grads);
        adam_update_tracking_ranges(params, grads, &mut self.m, &mut self.v, c, target, tau, live);
    }

    /// Counts the step and gives its constants.
    fn next_step(&mut self, params: &[f32], grads: &[f32]) -> AdamStep {
        assert_eq!(params.len(), self.m.len());
        assert_eq!(grads.len(), self.m.len());
        self.t += 1;
        let bc1 = 1.0 - (self.beta1 as f64).powi(self.t.min(i32::MAX as u64) as i32);
        let bc2 = 1.0 - (self.beta2 as f64).powi(self.t.min(i32::MAX as u64) as i32);
        let step = (self.lr as f64 / bc1) as f32;
        let inv_sqrt_bc2 = (1.0 / bc2.sqrt()) as f32;
        // Moments that decay into the subnormal range (dead units) are flushed to zero:
        // subnormal arithmetic is ~100x slower on x86 and would slow training over time.
        AdamStep { step, inv_sqrt_bc2, b1: self.beta1, b2: self.beta2, eps: self.eps, tiny: TINY }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_each_parameter_by_lr_against_the_gradient_sign() {
        // After one step m̂ = g and v̂ = g², so the update is lr·g/(|g| + eps) ≈ lr·sign(g).
        let mut a = Adam::new(3, 0.01);
        let mut p = vec![1.0, 1.0, 1.0];
        a.step(&mut p, &[0.5, -2.0, 0.0]);
        assert!((p[0] - 0.99).abs() < 1e-6);
        assert!((p[1] - 1.01).abs() < 1e-6);
        assert_eq!(p[2], 1.0);
    }

    #[test]
    fn a_step_over_the_live_ranges_gives_the_bits_of_a_full_step_when_the_rest_is_zero() {
        // Elements 2..5 and 9..10 are +0 with +0 gradients, as the weights between two dueling
        // streams: skipping them changes no bit of parameters, target or moments.
        let n = 12;
        let (mut a, mut b) = (Adam::new(n, 0.01), Adam::new(n, 0.01));
        let dead = |i: usize| (2..5).contains(&i) || i == 9;
        let init: Vec<f32> = (0..n).map(|i| if dead(i) { 0.0 } else { i as f32 * 0.3 - 1.0 }).collect();
        let (mut p, mut q, mut tp, mut tq) = (init.clone(), init.clone(), init.clone(), init);
        let live = [(0, 2), (5, 9), (10, 12)];
        for step in 0..20 {
            let g: Vec<f32> = (0..n).map(|i| if dead(i) { 0.0 } else { ((i * 7 + step) % 5) as f32 - 2.0 }).collect();
            a.step_tracking(&mut p, &g, &mut tp, 0.1);
            b.step_tracking_ranges(&mut q, &g, &mut tq, 0.1, &live);
        }
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&p), bits(&q));
        assert_eq!(bits(&tp), bits(&tq));
        assert_eq!((bits(&a.m), bits(&a.v)), (bits(&b.m), bits(&b.v)));
        assert!(p.iter().enumerate().all(|(i, &x)| dead(i) == (x.to_bits() == 0)));
    }

    #[test]
    fn a_tracking_step_is_a_step_then_a_soft_update() {
        let (mut a, mut b) = (Adam::new(4, 0.01), Adam::new(4, 0.01));
        let (mut p, mut q) = (vec![1.0f32, -0.5, 0.25, 2.0], vec![1.0f32, -0.5, 0.25, 2.0]);
        let (mut t, mut u) = (vec![0.3f32, 0.1, -0.7, 1.5], vec![0.3f32, 0.1, -0.7, 1.5]);
        for k in 0..5 {
            let g: Vec<f32> = (0..4).map(|i| ((i + k) as f32 - 1.5) * 0.3).collect();
            a.step_tracking(&mut p, &g, &mut t, 0.05);
            b.step(&mut q, &g);
            crate::kernels::soft_update(&mut u, &q, 0.05);
        }
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!((bits(&p), bits(&t)), (bits(&q), bits(&u)));
        assert_eq!((bits(&a.m), bits(&a.v)), (bits(&b.m), bits(&b.v)));
        // The target moved towards the parameters by 5 % of the gap each step.
        assert!((t[3] - 1.5).abs() > 1e-3);
    }

    #[test]
    fn minimises_a_quadratic() {
        let mut a = Adam::new(2, 0.05);
        let mut p = vec![3.0f32, -2.0];
        for _ in 0..2000 {
            let g = vec![2.0 * (p[0] - 1.0), 2.0 * (p[1] + 0.5)];
            a.step(&mut p, &g);
        }
        assert!((p[0] - 1.0).abs() < 1e-2 && (p[1] + 0.5).abs() < 1e-2, "{p:?}");
    }
}
