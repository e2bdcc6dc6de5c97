//! The vector loops of training (sparse first layer, Adam, soft update), each compiled for
//! AVX-512, AVX2 and the baseline, the widest one the CPU has chosen at run time.
//!
//! Every kernel is elementwise or accumulates in a fixed order, and Rust never fuses a
//! multiply and an add on its own, so all three versions give bit-identical results: the
//! choice changes speed only.

#[cfg(target_arch = "x86_64")]
use std::sync::atomic::{AtomicU8, Ordering};

/// 0 = not yet detected, 1 = baseline, 2 = AVX2, 3 = AVX-512F.
#[cfg(target_arch = "x86_64")]
static LEVEL: AtomicU8 = AtomicU8::new(0);

/// The widest vector extension of this CPU (detected once).
#[cfg(target_arch = "x86_64")]
#[inline]
fn level() -> u8 {
    match LEVEL.load(Ordering::Relaxed) {
        0 => {
            let l = if std::arch::is_x86_feature_detected!("avx512f") {
                3
            } else if std::arch::is_x86_feature_detected!("avx2") {
                2
            } else {
                1
            };
            LEVEL.store(l, Ordering::Relaxed);
            l
        }
        l => l,
    }
}

/// Defines a public function whose body is compiled three times (AVX-512F, AVX2, baseline)
/// and dispatched on [`level`].
macro_rules! multiversioned {
    ($(#[$meta:meta])* pub fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$meta])*
        pub fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn generic($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn wide512($($arg: $ty),*) {
                    generic($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                fn wide256($($arg: $ty),*) {
                    generic($($arg),*)
                }
                match level() {
                    // SAFETY: the feature each version is compiled for was detected at run
                    // time on this CPU by `level`.
                    #[allow(unsafe_code)]
                    3 => return unsafe { wide512($($arg),*) },
                    #[allow(unsafe_code)]
                    2 => return unsafe { wide256($($arg),*) },
                    _ => {}
                }
            }
            generic($($arg),*)
        }
    };
}

/// `y += a · x`.
#[inline(always)]
fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

multiversioned! {
    /// `y += Σ_j x_j · w[j]` over the rows `w[j]` (length `y.len()`) of an input-major
    /// weight, skipping zero inputs.
    pub fn input_major_matvec(y: &mut [f32], w: &[f32], x: &[f32]) {
        let n = y.len();
        for (j, &v) in x.iter().enumerate() {
            if v != 0.0 {
                axpy(y, v, &w[j * n..(j + 1) * n]);
            }
        }
    }
}

multiversioned! {
    /// The first layer of a sparse batch: `y` (`batch × n`, its row 0 prefilled with the bias) gets
    /// row 0 = bias + Σ_j x0_j w[j] and row b = row 0 + Σ_k val_k w[idx_k] over the entries
    /// `start[b]..start[b + 1]`.
    pub fn sparse_forward(y: &mut [f32], w: &[f32], x0: &[f32], start: &[usize], idx: &[u32], val: &[f32]) {
        let n = y.len() / (start.len() - 1);
        let (y0, rows) = y.split_at_mut(n);
        for (j, &v) in x0.iter().enumerate() {
            if v != 0.0 {
                axpy(y0, v, &w[j * n..(j + 1) * n]);
            }
        }
        for (b, yb) in rows.chunks_exact_mut(n).enumerate() {
            yb.copy_from_slice(y0);
            let r = start[b + 1]..start[b + 2];
            for (&j, &d) in idx[r.clone()].iter().zip(&val[r]) {
                let j = j as usize;
                axpy(yb, d, &w[j * n..(j + 1) * n]);
            }
        }
    }
}

multiversioned! {
    /// The input-major weight gradient of a sparse batch:
    /// `gw[j] = x0_j · Σ_b dy_b + Σ_b Σ_k val_k dy_b` (rows of length `n = dy_sum.len()`).
    pub fn sparse_weight_grad(
        gw: &mut [f32],
        dy_sum: &[f32],
        dy: &[f32],
        x0: &[f32],
        start: &[usize],
        idx: &[u32],
        val: &[f32],
    ) {
        let n = dy_sum.len();
        for (g, &v) in gw.chunks_exact_mut(n).zip(x0) {
            if v == 0.0 {
                g.fill(0.0);
            } else {
                for (g, &d) in g.iter_mut().zip(dy_sum) {
                    *g = v * d;
                }
            }
        }
        for (b, dyb) in dy.chunks_exact(n).enumerate().skip(1) {
            let r = start[b]..start[b + 1];
            for (&j, &d) in idx[r.clone()].iter().zip(&val[r]) {
                let j = j as usize;
                axpy(&mut gw[j * n..(j + 1) * n], d, dyb);
            }
        }
    }
}

multiversioned! {
    /// `t ← tau · o + (1 − tau) · t`.
    pub fn soft_update(t: &mut [f32], o: &[f32], tau: f32) {
        for (t, &o) in t.iter_mut().zip(o) {
            *t = tau * o + (1.0 - tau) * *t;
        }
    }
}

multiversioned! {
    /// Through a ReLU backwards: `d = 0` where the layer's output `a` was not positive.
    pub fn relu_backward(d: &mut [f32], a: &[f32]) {
        for (d, &a) in d.iter_mut().zip(a) {
            *d = if a > 0.0 { *d } else { 0.0 };
        }
    }
}

/// Entries compared at once when looking for differences.
const CHUNK: usize = 16;

multiversioned! {
    /// Every row `b ≥ 1` of `x` (`batch × n_in`) as its (index, difference) entries from
    /// row 0: row `b` is `start[b]..start[b + 1]` of `idx`/`val` (row 0 has none). Sets `ok`
    /// to `false` as soon as more than `budget` entries differ (the buffers are then
    /// incomplete), else to `true`.
    #[allow(clippy::too_many_arguments)] // three output buffers and the verdict
    pub fn diff_from_first_row(
        x: &[f32],
        n_in: usize,
        batch: usize,
        budget: usize,
        start: &mut Vec<usize>,
        idx: &mut Vec<u32>,
        val: &mut Vec<f32>,
        ok: &mut bool,
    ) {
        start.clear();
        idx.clear();
        val.clear();
        let r = &x[..n_in];
        start.push(0);
        start.push(0);
        *ok = false;
        for row in x.chunks_exact(n_in).skip(1).take(batch - 1) {
            // A bit mask of the entries that differ bit for bit (one vector compare per
            // chunk), then one push per set bit.
            for (c, (rc, r0)) in row.chunks(CHUNK).zip(r.chunks(CHUNK)).enumerate() {
                // Equal chunks (most of a grid) cost one OR-reduction of XORs.
                if rc.iter().zip(r0).fold(0u32, |acc, (a, b)| acc | (a.to_bits() ^ b.to_bits())) == 0 {
                    continue;
                }
                let mut mask = 0u32;
                for (k, (a, b)) in rc.iter().zip(r0).enumerate() {
                    mask |= ((a.to_bits() != b.to_bits()) as u32) << k;
                }
                while mask != 0 {
                    let k = mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    idx.push((c * CHUNK + k) as u32);
                    val.push(rc[k] - r0[k]);
                }
            }
            if idx.len() > budget {
                return;
            }
            start.push(idx.len());
        }
        *ok = true;
    }
}

/// Adam's per-step constants.
#[derive(Clone, Copy, Debug)]
pub struct AdamStep {
    /// lr / (1 − β₁ᵗ).
    pub step: f32,
    /// 1 / √(1 − β₂ᵗ).
    pub inv_sqrt_bc2: f32,
    /// β₁.
    pub b1: f32,
    /// β₂.
    pub b2: f32,
    /// ε.
    pub eps: f32,
    /// Moments below this are flushed to zero.
    pub tiny: f32,
}

multiversioned! {
    /// One Adam update of every parameter (see `adam.rs`).
    pub fn adam_update(params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32], c: AdamStep) {
        for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(m.iter_mut()).zip(v.iter_mut()) {
            let m1 = c.b1 * *m + (1.0 - c.b1) * g;
            let v1 = c.b2 * *v + (1.0 - c.b2) * g * g;
            *m = if m1.abs() < c.tiny { 0.0 } else { m1 };
            *v = if v1 < c.tiny { 0.0 } else { v1 };
            *p -= c.step * *m / (v.sqrt() * c.inv_sqrt_bc2 + c.eps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|v| v.to_bits()).collect()
    }

    fn data(n: usize, k: usize) -> Vec<f32> {
        (0..n).map(|i| ((i * k) % 997) as f32 / 331.0 - 1.5).collect()
    }

    #[test]
    fn dispatched_kernels_match_plain_loops_bit_for_bit() {
        // On this CPU the dispatched version is the widest one; the plain loops below are
        // what the baseline computes. They must agree exactly, not approximately.
        let (x, w) = (data(37, 7919), data(37 * 19, 104_729));
        let mut y = [0.25f32; 19];
        input_major_matvec(&mut y, &w, &x);
        let mut r = [0.25f32; 19];
        for (j, &v) in x.iter().enumerate() {
            for (r, &w) in r.iter_mut().zip(&w[j * 19..(j + 1) * 19]) {
                *r += v * w;
            }
        }
        assert_eq!(bits(&y), bits(&r));

        let n = 1000;
        let (g, p0, m0) = (data(n, 31), data(n, 17), data(n, 13));
        let v0: Vec<f32> = data(n, 11).iter().map(|v| v * v).collect();
        let c = AdamStep { step: 1e-3, inv_sqrt_bc2: 1.3, b1: 0.9, b2: 0.999, eps: 1e-8, tiny: 1e-30 };
        let (mut p, mut m, mut v) = (p0.clone(), m0.clone(), v0.clone());
        adam_update(&mut p, &g, &mut m, &mut v, c);
        for i in 0..n {
            let m1 = c.b1 * m0[i] + (1.0 - c.b1) * g[i];
            let v1 = c.b2 * v0[i] + (1.0 - c.b2) * g[i] * g[i];
            let p1 = p0[i] - c.step * m1 / (v1.sqrt() * c.inv_sqrt_bc2 + c.eps);
            assert_eq!((p[i].to_bits(), m[i].to_bits(), v[i].to_bits()), (p1.to_bits(), m1.to_bits(), v1.to_bits()));
        }
    }

    #[test]
    fn differences_from_the_first_row() {
        // Rows of 20 (two chunks): row 1 differs at 3 and 17, row 2 nowhere, row 3 at 0.
        let row = data(20, 3);
        let mut x = [row.clone(), row.clone(), row.clone(), row].concat();
        x[20 + 3] += 1.0;
        x[20 + 17] -= 2.0;
        x[60] += 0.5;
        let (mut start, mut idx, mut val, mut ok) = (vec![], vec![], vec![], false);
        diff_from_first_row(&x, 20, 4, 10, &mut start, &mut idx, &mut val, &mut ok);
        assert!(ok);
        assert_eq!(start, vec![0, 0, 2, 2, 3]);
        assert_eq!(idx, vec![3, 17, 0]);
        assert_eq!(val, vec![x[23] - x[3], x[37] - x[17], x[60] - x[0]]);
        diff_from_first_row(&x, 20, 4, 2, &mut start, &mut idx, &mut val, &mut ok);
        assert!(!ok, "3 entries differ, budget 2");
    }
}
