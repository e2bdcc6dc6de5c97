//! The vector loops of the networks (the dense matrix product, the sparse first layer, the
//! one-hot head backward, Adam, soft update), each compiled for AVX-512, AVX2 with FMA and the
//! baseline, the widest one the CPU has chosen at run time.
//!
//! Every kernel is elementwise or accumulates in a fixed order, and Rust never fuses a
//! multiply and an add on its own (the matrix product and the one-hot head backward fuse
//! every one, explicitly, in all versions), so all three versions give bit-identical
//! results: the choice changes speed only.

#[cfg(target_arch = "x86_64")]
use std::sync::atomic::{AtomicU8, Ordering};

/// 0 = not yet detected, 1 = baseline, 2 = AVX2 with FMA, 3 = AVX-512F.
#[cfg(target_arch = "x86_64")]
static LEVEL: AtomicU8 = AtomicU8::new(0);

/// The environment variable that caps the instruction set the kernels dispatch to (`avx512`,
/// `avx2` or `plain`), for measuring the narrower paths on a wider CPU. Every path gives the
/// same bits; only the speed changes.
pub const ISA_VARIABLE: &str = "ESRL_ISA";

/// The widest vector extension of this CPU, capped by [`ISA_VARIABLE`] (detected once).
#[cfg(target_arch = "x86_64")]
#[inline]
fn level() -> u8 {
    match LEVEL.load(Ordering::Relaxed) {
        0 => {
            let detected = detected_level();
            let l = match requested_level() {
                Ok(Some(r)) if r <= detected => r,
                _ => detected,
            };
            LEVEL.store(l, Ordering::Relaxed);
            l
        }
        l => l,
    }
}

/// What this CPU has: 1 = baseline, 2 = AVX2 with FMA, 3 = AVX-512F.
#[cfg(target_arch = "x86_64")]
fn detected_level() -> u8 {
    if std::arch::is_x86_feature_detected!("avx512f") {
        3
    } else if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        2
    } else {
        1
    }
}

/// The level [`ISA_VARIABLE`] asks for (None when unset or empty).
fn requested_level() -> Result<Option<u8>, String> {
    match std::env::var(ISA_VARIABLE) {
        Err(std::env::VarError::NotPresent) => Ok(None),
        Err(std::env::VarError::NotUnicode(_)) => Err(format!("{ISA_VARIABLE} is not valid text")),
        Ok(v) => match v.trim() {
            "" => Ok(None),
            "plain" => Ok(Some(1)),
            "avx2" => Ok(Some(2)),
            "avx512" => Ok(Some(3)),
            other => Err(format!(
                "{ISA_VARIABLE}={other}: use avx512, avx2 or plain (or leave it unset for the widest this CPU has)"
            )),
        },
    }
}

/// Checks [`ISA_VARIABLE`]: an unknown value, or an instruction set this CPU lacks, is an
/// error (front ends call this before any work; the kernels themselves fall back to what
/// the CPU has).
pub fn check_isa_request() -> Result<(), String> {
    let requested = requested_level()?;
    #[cfg(target_arch = "x86_64")]
    if let Some(r) = requested {
        if r > detected_level() {
            return Err(format!(
                "{ISA_VARIABLE} asks for {}, which this CPU does not have (it has {}); unset it or ask for less",
                level_name(r),
                level_name(detected_level())
            ));
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    if requested.is_some_and(|r| r > 1) {
        return Err(format!("{ISA_VARIABLE}: only plain exists on this processor architecture"));
    }
    Ok(())
}

#[cfg(target_arch = "x86_64")]
fn level_name(l: u8) -> &'static str {
    match l {
        3 => "avx512",
        2 => "avx2",
        _ => "plain",
    }
}

/// The instruction set the kernels dispatch to in this process: `avx512`, `avx2` (with FMA)
/// or `plain` (the compiler's baseline).
pub fn isa() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    return level_name(level());
    #[cfg(not(target_arch = "x86_64"))]
    "plain"
}

/// Defines a public function whose body is compiled three times (AVX-512F, AVX2 with FMA,
/// baseline) and dispatched on [`level`].
macro_rules! multiversioned {
    ($(#[$meta:meta])* pub fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        multiversioned! { $(#[$meta])* pub fn $name($($arg: $ty),*) -> () $body }
    };
    ($(#[$meta:meta])* pub fn $name:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty $body:block) => {
        $(#[$meta])*
        pub fn $name($($arg: $ty),*) -> $ret {
            #[inline(always)]
            fn generic($($arg: $ty),*) -> $ret $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn wide512($($arg: $ty),*) -> $ret {
                    generic($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                fn wide256($($arg: $ty),*) -> $ret {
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
    /// The first layer of a sparse batch: `y_base` (prefilled with the bias) gets
    /// bias + Σ_j x0_j w[j], then every row b of `y` (`batch × n`) y_base + Σ val_k w[idx_k]
    /// over the entries `start[b]..start[b + 1]`.
    pub fn sparse_forward(
        y: &mut [f32],
        y_base: &mut [f32],
        w: &[f32],
        x0: &[f32],
        start: &[usize],
        idx: &[u32],
        val: &[f32],
    ) {
        let n = y_base.len();
        for (j, &v) in x0.iter().enumerate() {
            if v != 0.0 {
                axpy(y_base, v, &w[j * n..(j + 1) * n]);
            }
        }
        for (b, yb) in y.chunks_exact_mut(n).enumerate() {
            yb.copy_from_slice(y_base);
            let r = start[b]..start[b + 1];
            for (&j, &d) in idx[r.clone()].iter().zip(&val[r]) {
                let j = j as usize;
                axpy(yb, d, &w[j * n..(j + 1) * n]);
            }
        }
    }
}

multiversioned! {
    /// The input-major weight gradient of a sparse batch:
    /// `gw[j] = x0_j · Σ_b dy_b + Σ_b Σ_k val_k dy_b` over the entries `start[b]..start[b + 1]`
    /// of row b (rows of length `n = dy_sum.len()`).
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
        for (b, dyb) in dy.chunks_exact(n).enumerate() {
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
            soft_one(t, o, tau);
        }
    }
}

multiversioned! {
    /// The head's backward pass for a gradient with one entry per row (`value[b]` at output
    /// `index[b]`): the bias gradient `gb`, the weight gradient `gw` (`[out × in]`, row `o`
    /// the fused sum of `value[b]·x[b]` over the rows with `index[b] = o`, in order) and the
    /// input gradient `dx[b] = value[b]·w[index[b]]` through the ReLU of the layer below
    /// (0 where `x[b]` is not positive), as the products' chains less their zero terms.
    #[allow(clippy::too_many_arguments)] // three outputs, the gradient's two parts, x and w
    pub fn one_hot_backward(
        gw: &mut [f32],
        gb: &mut [f32],
        dx: &mut [f32],
        index: &[usize],
        value: &[f32],
        x: &[f32],
        w: &[f32],
    ) {
        let n_in = gw.len() / gb.len();
        debug_assert!(gw.len() == gb.len() * n_in && w.len() == gw.len(), "one_hot_backward: head shape");
        debug_assert!(x.len() == index.len() * n_in && dx.len() == x.len(), "one_hot_backward: batch shape");
        gw.fill(0.0);
        gb.fill(0.0);
        for (b, (&o, &v)) in index.iter().zip(value).enumerate() {
            gb[o] += v;
            let xb = &x[b * n_in..(b + 1) * n_in];
            for (g, &xv) in gw[o * n_in..(o + 1) * n_in].iter_mut().zip(xb) {
                *g = v.mul_add(xv, *g);
            }
            let wo = &w[o * n_in..(o + 1) * n_in];
            for ((d, &wv), &xv) in dx[b * n_in..(b + 1) * n_in].iter_mut().zip(wo).zip(xb) {
                *d = if xv > 0.0 { v.mul_add(wv, 0.0) } else { 0.0 };
            }
        }
    }
}

multiversioned! {
    /// No infinity and no NaN in `v` (one branch-free pass).
    pub fn all_finite(v: &[f32]) -> bool {
        v.iter().fold(0u32, |top, x| top.max(x.to_bits() & 0x7fff_ffff)) < 0x7f80_0000
    }
}

multiversioned! {
    /// `sum[j] = Σ_r rows[r][j]` over the rows (length `sum.len()`) of `rows`, in order.
    pub fn sum_rows(sum: &mut [f32], rows: &[f32]) {
        sum.fill(0.0);
        for row in rows.chunks_exact(sum.len()) {
            for (s, &v) in sum.iter_mut().zip(row) {
                *s += v;
            }
        }
    }
}

/// Dot product with eight interleaved partial sums (lane `j` takes the elements `j` mod 8),
/// combined pairwise, then the tail in order: the same bits at every vector width.
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0f32; 8];
    for (x, y) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for j in 0..8 {
            acc[j] += x[j] * y[j];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for i in n / 8 * 8..n {
        s += a[i] * b[i];
    }
    s
}

multiversioned! {
    /// One input through a dense layer of `[out × in]` weights `w` whose rows start `rs`
    /// apart: `y[o] = bias[o] + dot(w[o·rs..o·rs + x.len()], x)` (eight partial sums, see
    /// [`dot`]), then the ReLU when `relu`.
    pub fn layer_one(y: &mut [f32], w: &[f32], rs: usize, x: &[f32], bias: &[f32], relu: bool) {
        for (o, (y, &b)) in y.iter_mut().zip(bias).enumerate() {
            let v = b + dot(&w[o * rs..o * rs + x.len()], x);
            *y = if relu { v.max(0.0) } else { v };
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

/// One target parameter's soft update towards `o`.
#[inline(always)]
fn soft_one(t: &mut f32, o: f32, tau: f32) {
    *t = tau * o + (1.0 - tau) * *t;
}

/// One parameter's Adam update (see `adam.rs`).
#[inline(always)]
fn adam_one(p: &mut f32, g: f32, m: &mut f32, v: &mut f32, c: AdamStep) {
    let m1 = c.b1 * *m + (1.0 - c.b1) * g;
    let v1 = c.b2 * *v + (1.0 - c.b2) * g * g;
    *m = if m1.abs() < c.tiny { 0.0 } else { m1 };
    *v = if v1 < c.tiny { 0.0 } else { v1 };
    *p -= c.step * *m / (v.sqrt() * c.inv_sqrt_bc2 + c.eps);
}

multiversioned! {
    /// The part of Adam the divider and the square root bound: `x ← s / (√x·c + e)` for
    /// every element, nothing else (a benchmark's floor for [`adam_update`]).
    pub fn sqrt_div(x: &mut [f32], s: f32, c: f32, e: f32) {
        for x in x.iter_mut() {
            *x = s / (x.sqrt() * c + e);
        }
    }
}

multiversioned! {
    /// One Adam update of every parameter (see `adam.rs`).
    pub fn adam_update(params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32], c: AdamStep) {
        for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(m.iter_mut()).zip(v.iter_mut()) {
            adam_one(p, g, m, v, c);
        }
    }
}

multiversioned! {
    /// [`adam_update`], then [`soft_update`] of `target` towards the new parameters, in one
    /// pass: the bits of the two passes one after the other.
    #[allow(clippy::too_many_arguments)] // Adam's operands, the target and its rate
    pub fn adam_update_tracking(
        params: &mut [f32],
        grads: &[f32],
        m: &mut [f32],
        v: &mut [f32],
        c: AdamStep,
        target: &mut [f32],
        tau: f32,
    ) {
        adam_tracking_slice(params, grads, m, v, c, target, tau);
    }
}

/// Adam then the soft update, element by element, over equal-length slices.
#[inline(always)]
fn adam_tracking_slice(
    params: &mut [f32],
    grads: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    c: AdamStep,
    target: &mut [f32],
    tau: f32,
) {
    let moments = m.iter_mut().zip(v.iter_mut());
    for (((p, &g), (m, v)), t) in params.iter_mut().zip(grads).zip(moments).zip(target.iter_mut()) {
        adam_one(p, g, m, v, c);
        soft_one(t, *p, tau);
    }
}

multiversioned! {
    /// [`adam_update_tracking`] over the ranges `live` of the vectors only (increasing, not
    /// overlapping); the elements outside them are left as they are.
    #[allow(clippy::too_many_arguments)] // Adam's operands, the target, its rate, the ranges
    pub fn adam_update_tracking_ranges(
        params: &mut [f32],
        grads: &[f32],
        m: &mut [f32],
        v: &mut [f32],
        c: AdamStep,
        target: &mut [f32],
        tau: f32,
        live: &[(usize, usize)],
    ) {
        for &(a, b) in live {
            adam_tracking_slice(&mut params[a..b], &grads[a..b], &mut m[a..b], &mut v[a..b], c, &mut target[a..b], tau);
        }
    }
}

/// Where the elements of a product start before its multiply-adds.
#[derive(Clone, Copy, Debug)]
pub enum Start<'a> {
    /// At zero.
    Zero,
    /// At `row[j]` in every row `i` (a layer's bias; `row` has `n` elements).
    Row(&'a [f32]),
}

/// What happens to the elements of a product after their multiply-adds.
#[derive(Clone, Copy, Debug)]
pub enum End<'a> {
    /// Nothing: the sums are the result.
    Plain,
    /// `max(·, 0)`, the ReLU of a layer (NaN becomes 0, as `if c > 0 { c } else { 0 }`).
    Relu,
    /// Through a ReLU backwards: element `(i, j)` becomes 0 unless `gate[i·rsc + j] > 0`
    /// (`gate`, the layer's output, laid out as `C`; NaN counts as not positive).
    Gate(&'a [f32]),
}

/// `C[m×n] = start + A[m×k]·B[k×n]`, then `end`, every element as one chain
/// of fused multiply-adds over `p = 0..k` in order: `c ← a[i,p]·b[p,j] + c`. `A` has any
/// strides, `B` rows of `n` contiguous elements `rsb` apart, `C` rows `rsc` apart. The
/// AVX-512 and AVX2 register tiles compute exactly that chain per element (one lane each), so
/// every version gives the same bits; only the tiling differs. Panics if a slice is too short.
#[allow(clippy::too_many_arguments)] // shape, three operands with their strides, the mode
pub fn gemm_fma(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    rsa: usize,
    csa: usize,
    b: &[f32],
    rsb: usize,
    c: &mut [f32],
    rsc: usize,
    start: Start,
    end: End,
) {
    if m == 0 || n == 0 {
        return;
    }
    let last = |rows: usize, cols: usize, rs: usize, cs: usize| (rows - 1) * rs + (cols - 1) * cs;
    assert!(k == 0 || last(m, k, rsa, csa) < a.len(), "gemm_fma: A too short");
    assert!(k == 0 || last(k, n, rsb, 1) < b.len(), "gemm_fma: B too short");
    assert!(last(m, n, rsc, 1) < c.len(), "gemm_fma: C too short");
    if let Start::Row(row) = start {
        assert!(row.len() >= n, "gemm_fma: start row too short");
    }
    if let End::Gate(gate) = end {
        assert!(last(m, n, rsc, 1) < gate.len(), "gemm_fma: gate too short");
    }
    #[cfg(target_arch = "x86_64")]
    {
        let (a, blen, b, c) = (a.as_ptr(), b.len(), b.as_ptr(), c.as_mut_ptr());
        let mode = tiles::Mode {
            row: if let Start::Row(row) = start { row.as_ptr() } else { std::ptr::null() },
            relu: matches!(end, End::Relu),
            gate: if let End::Gate(gate) = end { gate.as_ptr() } else { std::ptr::null() },
        };
        match level() {
            // SAFETY: the asserts above keep every element the tiles touch inside its slice
            // (the tiles read and write only (i, p), (p, j), (i, j) with i < m, p < k,
            // j < n, and read (i, j) of the start row and the gate; masked lanes are not
            // accessed, except that a row of B may be read whole up to a vector past `n`
            // where that stays inside `b`'s `blen` elements); `c` is an exclusive borrow. The
            // instruction set was detected on this CPU by `level`.
            #[allow(unsafe_code)]
            3 => return unsafe { tiles::gemm512(m, k, n, a, rsa, csa, b, rsb, blen, c, rsc, mode) },
            #[allow(unsafe_code)]
            2 => return unsafe { tiles::gemm256(m, k, n, a, rsa, csa, b, rsb, blen, c, rsc, mode) },
            _ => {}
        }
    }
    gemm_fma_plain(m, k, n, a, rsa, csa, b, rsb, c, rsc, start, end);
}

/// The processor's own fused multiply-add peak on the dispatched instruction set: `iters`
/// rounds of 12 independent vector FMA chains (as wide as [`isa`]'s vectors), nothing else.
/// Returns the multiply-adds done and a value that depends on all of them (so the loop is
/// not optimised away). Timing it gives the ceiling any matrix product here can reach.
pub fn fma_peak(iters: usize) -> (u64, f32) {
    #[cfg(target_arch = "x86_64")]
    match level() {
        // SAFETY: the instruction set was detected on this CPU by `level`.
        #[allow(unsafe_code)]
        3 => return (iters as u64 * 12 * 16, unsafe { tiles::fma_peak512(iters) }),
        #[allow(unsafe_code)]
        2 => return (iters as u64 * 12 * 8, unsafe { tiles::fma_peak256(iters) }),
        _ => {}
    }
    let mut acc = [0.5f32; 12];
    let (a, b) = (std::hint::black_box(0.999_f32), std::hint::black_box(1e-3_f32));
    for _ in 0..iters {
        for x in acc.iter_mut() {
            *x = x.mul_add(a, b);
        }
    }
    (iters as u64 * 12, acc.iter().sum())
}

/// `dst[c][r] = src[r][c]` for the `rows × cols` matrix `src` (row stride `rs`): `dst` gets
/// `cols` rows of `rows` contiguous elements. Blocks of 8 rows go through AVX2 registers, 8
/// columns at a time (the last block masked); the rows left over element by element. Panics
/// if a slice is too short.
pub fn transpose(dst: &mut [f32], src: &[f32], rows: usize, cols: usize, rs: usize) {
    if rows == 0 || cols == 0 {
        return;
    }
    assert!((rows - 1) * rs + cols <= src.len(), "transpose: source too short");
    assert!(rows * cols <= dst.len(), "transpose: destination too short");
    #[cfg(not(target_arch = "x86_64"))]
    let done = 0;
    #[cfg(target_arch = "x86_64")]
    let done = if level() >= 2 { rows / 8 * 8 } else { 0 };
    #[cfg(target_arch = "x86_64")]
    {
        for r0 in (0..done).step_by(8) {
            for c0 in (0..cols).step_by(8) {
                // SAFETY: rows r0..r0+8 ≤ rows and columns c0..c0+cw ≤ cols are inside
                // `src` by the first assert (the block reads no other column), their
                // transposes inside `dst` by the second; AVX2 was detected by `level`.
                #[allow(unsafe_code)]
                unsafe {
                    let (from, to) = (src.as_ptr().add(r0 * rs + c0), dst.as_mut_ptr().add(c0 * rows + r0));
                    tiles::transpose8(from, rs, to, rows, (cols - c0).min(8))
                };
            }
        }
    }
    for r in done..rows {
        for c in 0..cols {
            dst[c * rows + r] = src[r * rs + c];
        }
    }
}

/// [`gemm_fma`] as plain loops: what every version computes.
#[allow(clippy::too_many_arguments)]
fn gemm_fma_plain(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    rsa: usize,
    csa: usize,
    b: &[f32],
    rsb: usize,
    c: &mut [f32],
    rsc: usize,
    start: Start,
    end: End,
) {
    for i in 0..m {
        for j in 0..n {
            let mut s = match start {
                Start::Zero => 0.0,
                Start::Row(row) => row[j],
            };
            for p in 0..k {
                s = a[i * rsa + p * csa].mul_add(b[p * rsb + j], s);
            }
            match end {
                End::Plain => {}
                End::Relu => s = if s > 0.0 { s } else { 0.0 },
                End::Gate(gate) => s = if gate[i * rsc + j] > 0.0 { s } else { 0.0 },
            }
            c[i * rsc + j] = s;
        }
    }
}

/// The register tiles of [`gemm_fma`]: a block of `MR` rows of `C` by `NV` vectors of
/// columns stays in registers while `p` runs over `k`; the last vector of a row is masked
/// when `n` is not a multiple of the vector width.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod tiles {
    use std::arch::x86_64::*;

    /// How a tile starts (from a row vector when `row` is not null, else zero) and ends
    /// (with a ReLU when `relu`; gated by the elements `gate` points at, laid out as C, when
    /// not null).
    #[derive(Clone, Copy)]
    pub struct Mode {
        pub row: *const f32,
        pub relu: bool,
        pub gate: *const f32,
    }

    /// The vector operations a tile needs, with one signature for both instruction sets.
    macro_rules! vector_ops {
        ($name:ident, $feature:literal, $v:ty, $m:ty, $lanes:literal,
         mask: |$n:ident| $mask:expr, load: |$lm:ident, $lp:ident| $load:expr,
         store: |$sp:ident, $sm:ident, $sn:ident, $sx:ident| $store:expr, loadu: $loadu:ident,
         storeu: $storeu:ident, splat: $splat:ident,
         fma: $fma:ident, max: $max:ident, zero: $zero:ident,
         gate: |$gx:ident, $gg:ident| $gate:expr) => {
            pub mod $name {
                use std::arch::x86_64::*;
                pub type V = $v;
                pub type M = $m;
                pub const LANES: usize = $lanes;
                /// The mask of the first `n ≤ LANES` lanes.
                #[target_feature(enable = $feature)]
                #[inline]
                pub fn mask($n: usize) -> M {
                    $mask
                }
                #[target_feature(enable = $feature)]
                #[inline]
                pub unsafe fn load($lm: M, $lp: *const f32) -> V {
                    $load
                }
                /// The first `n` lanes of `x` (the mask `m` of [`mask`]`(n)`) to `p`.
                #[target_feature(enable = $feature)]
                #[inline]
                pub unsafe fn store($sp: *mut f32, $sm: M, $sn: usize, $sx: V) {
                    $store
                }
                /// `LANES` contiguous elements, unmasked.
                #[target_feature(enable = $feature)]
                #[inline]
                pub unsafe fn load_full(p: *const f32) -> V {
                    $loadu(p)
                }
                /// `LANES` contiguous elements, unmasked.
                #[target_feature(enable = $feature)]
                #[inline]
                pub unsafe fn store_full(p: *mut f32, x: V) {
                    $storeu(p, x)
                }
                #[target_feature(enable = $feature)]
                #[inline]
                pub fn splat(x: f32) -> V {
                    $splat(x)
                }
                #[target_feature(enable = $feature)]
                #[inline]
                pub fn fma(a: V, b: V, c: V) -> V {
                    $fma(a, b, c)
                }
                /// `max(x, 0)`: 0 for NaN, as the plain loop's `if x > 0`.
                #[target_feature(enable = $feature)]
                #[inline]
                pub fn relu(x: V) -> V {
                    $max(x, $zero())
                }
                #[target_feature(enable = $feature)]
                #[inline]
                pub fn zero() -> V {
                    $zero()
                }
                /// `x` where `g > 0`, else 0 (NaN in `g` gives 0), as the plain loop's
                /// `if g > 0 { x } else { 0 }`.
                #[target_feature(enable = $feature)]
                #[inline]
                pub fn gate($gx: V, $gg: V) -> V {
                    $gate
                }
            }
        };
    }

    vector_ops!(v512, "avx512f", __m512, u16, 16,
        mask: |n| if n >= 16 { u16::MAX } else { (1u16 << n) - 1 },
        load: |m, p| _mm512_maskz_loadu_ps(m, p),
        store: |p, m, _n, x| _mm512_mask_storeu_ps(p, m, x), loadu: _mm512_loadu_ps, storeu: _mm512_storeu_ps,
        splat: _mm512_set1_ps, fma: _mm512_fmadd_ps, max: _mm512_max_ps, zero: _mm512_setzero_ps,
        gate: |x, g| _mm512_maskz_mov_ps(_mm512_cmp_ps_mask::<_CMP_GT_OQ>(g, _mm512_setzero_ps()), x));
    vector_ops!(v256, "avx2,fma", __m256, __m256i, 8,
        mask: |n| _mm256_cmpgt_epi32(_mm256_set1_epi32(n as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7)),
        load: |m, p| _mm256_maskload_ps(p, m),
        // A masked store is slow on AMD cores (microcoded): through the stack instead.
        store: |p, _m, n, x| {
            let mut lanes = [0f32; 8];
            _mm256_storeu_ps(lanes.as_mut_ptr(), x);
            std::ptr::copy_nonoverlapping(lanes.as_ptr(), p, n)
        }, loadu: _mm256_loadu_ps, storeu: _mm256_storeu_ps,
        splat: _mm256_set1_ps, fma: _mm256_fmadd_ps, max: _mm256_max_ps, zero: _mm256_setzero_ps,
        gate: |x, g| _mm256_and_ps(x, _mm256_cmp_ps::<_CMP_GT_OQ>(g, _mm256_setzero_ps())));

    /// Rows of C a tile of `nv` vectors takes: its accumulators, `nv` vectors of B and a
    /// broadcast fit the registers (32 with AVX-512, 16 with AVX2), and narrow tiles take more
    /// rows so that enough independent chains hide the FMA latency.
    const fn rows512(nv: usize) -> usize {
        match nv {
            1 | 2 => 12,
            3 => 8,
            _ => 6,
        }
    }
    /// AVX2: 16 registers hold 12 accumulators, the vectors of B and a broadcast (the 6×16
    /// tile; 12×8 for a single vector), enough independent chains to keep two FMA pipes of
    /// latency 4–5 busy on Zen and Intel cores alike.
    const fn rows256(nv: usize) -> usize {
        match nv {
            1 => 12,
            _ => 6,
        }
    }

    /// Calls `$tile::<MR, NV>` for the runtime `mr` and `nv`, each one of the listed values.
    macro_rules! dispatch {
        ($tile:ident, $mr:expr, $nv:expr, [$($r:literal),*], [$($v:literal),*], $args:tt) => {
            dispatch!(@rows $tile, $mr, $nv, [$($r),*], [$($v),*], $args)
        };
        (@rows $tile:ident, $mr:expr, $nv:expr, [$($r:literal),*], $vs:tt, $args:tt) => {
            match $mr {
                $($r => dispatch!(@cols $tile, $r, $nv, $vs, $args),)*
                _ => unreachable!(),
            }
        };
        (@cols $tile:ident, $r:literal, $nv:expr, [$($v:literal),*], $args:tt) => {
            match $nv {
                $($v => $tile::<$r, $v> $args,)*
                _ => unreachable!(),
            }
        };
    }

    /// Defines the driver `$gemm` of [`super::gemm_fma`] for one instruction set (vector
    /// operations `$v`, at most `$nv` vectors of columns per tile) and its tile `$tile`.
    macro_rules! tiled_gemm {
        ($feature:literal, $v:ident, $gemm:ident, $tile:ident, $nv:literal, $rows:ident,
         [$($r:literal),*], [$($vv:literal),*]) => {
            /// [`super::gemm_fma`] in registers. Safety: the caller checked the bounds and the
            /// CPU.
            #[target_feature(enable = $feature)]
            #[allow(clippy::too_many_arguments)]
            pub unsafe fn $gemm(
                m: usize,
                k: usize,
                n: usize,
                a: *const f32,
                rsa: usize,
                csa: usize,
                b: *const f32,
                rsb: usize,
                blen: usize,
                c: *mut f32,
                rsc: usize,
                mode: Mode,
            ) {
                let lanes = $v::LANES;
                let mut j0 = 0;
                while j0 < n {
                    let w = (n - j0).min(lanes * $nv);
                    let nv = w.div_ceil(lanes);
                    let mut masks = [$v::mask(0); $nv];
                    for (v, mask) in masks.iter_mut().enumerate().take(nv) {
                        *mask = $v::mask((w - lanes * v).min(lanes));
                    }
                    let mut i0 = 0;
                    while i0 < m {
                        let mr = (m - i0).min($rows(nv));
                        let (ap, bp, cp) = (a.add(i0 * rsa), b.add(j0), c.add(i0 * rsc + j0));
                        let mode = Mode {
                            row: if mode.row.is_null() { mode.row } else { mode.row.add(j0) },
                            gate: if mode.gate.is_null() { mode.gate } else { mode.gate.add(i0 * rsc + j0) },
                            ..mode
                        };
                        let full = w == lanes * nv;
                        // Rows of B whose last vector may be loaded whole: the lanes past `n`
                        // then read elements of B's slice beyond the row (the next row, or
                        // packing room), which only lanes that are never stored take in.
                        let reach = j0 + lanes * nv;
                        let b_whole = if full {
                            k
                        } else if reach > blen {
                            0
                        } else if rsb == 0 {
                            k
                        } else {
                            k.min((blen - reach) / rsb + 1)
                        };
                        dispatch!($tile, mr, nv, [$($r),*], [$($vv),*], (k, ap, rsa, csa, bp, rsb, cp, rsc, masks, w - lanes * (nv - 1), full, b_whole, mode));
                        i0 += mr;
                    }
                    j0 += lanes * $nv;
                }
            }

            /// `MR` rows by `NV` vectors of C in registers while `p` runs over `k`.
            #[target_feature(enable = $feature)]
            #[allow(clippy::too_many_arguments)]
            #[inline]
            unsafe fn $tile<const MR: usize, const NV: usize>(
                k: usize,
                a: *const f32,
                rsa: usize,
                csa: usize,
                b: *const f32,
                rsb: usize,
                c: *mut f32,
                rsc: usize,
                masks: [$v::M; $nv],
                tail: usize,
                full: bool,
                b_whole: usize,
                mode: Mode,
            ) {
                let lanes = $v::LANES;
                // Vectors before the last are always whole; the last one is whole unless the
                // columns end inside it (masked loads and stores are slow on some cores).
                let whole = full;
                let load = |v: usize, p: *const f32| {
                    if v + 1 < NV || whole { $v::load_full(p) } else { $v::load(masks[v], p) }
                };
                let mut acc = [[$v::zero(); NV]; MR];
                if !mode.row.is_null() {
                    for row in acc.iter_mut() {
                        for (v, x) in row.iter_mut().enumerate() {
                            *x = load(v, mode.row.add(lanes * v));
                        }
                    }
                }
                // Rows `0..b_whole` of B load every vector whole, the rest mask the last.
                let mut step = |p: usize, whole_b: bool| {
                    let brow = b.add(p * rsb);
                    let mut bv = [$v::zero(); NV];
                    for (v, x) in bv.iter_mut().enumerate() {
                        *x = if whole_b { $v::load_full(brow.add(lanes * v)) } else { load(v, brow.add(lanes * v)) };
                    }
                    for (r, row) in acc.iter_mut().enumerate() {
                        let av = $v::splat(*a.add(r * rsa + p * csa));
                        for (x, &bx) in row.iter_mut().zip(&bv) {
                            *x = $v::fma(av, bx, *x);
                        }
                    }
                };
                for p in 0..b_whole {
                    step(p, true);
                }
                for p in b_whole..k {
                    step(p, false);
                }
                for (r, row) in acc.iter().enumerate() {
                    for (v, &x) in row.iter().enumerate() {
                        let x = if mode.relu { $v::relu(x) } else { x };
                        let x = if mode.gate.is_null() {
                            x
                        } else {
                            $v::gate(x, load(v, mode.gate.add(r * rsc + lanes * v)))
                        };
                        let at = c.add(r * rsc + lanes * v);
                        if v + 1 < NV || whole {
                            $v::store_full(at, x)
                        } else {
                            $v::store(at, masks[v], tail, x)
                        }
                    }
                }
            }
        };
    }

    tiled_gemm!("avx512f", v512, gemm512, tile512, 4, rows512, [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12], [1, 2, 3, 4]);
    tiled_gemm!("avx2,fma", v256, gemm256, tile256, 2, rows256, [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12], [1, 2]);

    /// Defines the FMA-peak loop `$name` for one instruction set: 12 independent chains.
    macro_rules! fma_peak {
        ($name:ident, $feature:literal, $v:ident) => {
            /// Safety: the instruction set is present.
            #[target_feature(enable = $feature)]
            pub unsafe fn $name(iters: usize) -> f32 {
                let (a, b) = ($v::splat(std::hint::black_box(0.999)), $v::splat(std::hint::black_box(1e-3)));
                let mut acc = [$v::splat(0.5); 12];
                for _ in 0..iters {
                    for x in acc.iter_mut() {
                        *x = $v::fma(*x, a, b);
                    }
                }
                let mut out = [0f32; 16];
                let mut total = 0.0;
                for x in acc {
                    $v::store_full(out.as_mut_ptr(), x);
                    total += out[..$v::LANES].iter().sum::<f32>();
                }
                total
            }
        };
    }
    fma_peak!(fma_peak512, "avx512f", v512);
    fma_peak!(fma_peak256, "avx2,fma", v256);

    /// One block of 8 rows and `cw ≤ 8` columns: `dst[c·rsd + r] = src[r·rss + c]`, reading
    /// and writing nothing else. Safety: both blocks in bounds, AVX2 present.
    #[target_feature(enable = "avx2")]
    pub unsafe fn transpose8(src: *const f32, rss: usize, dst: *mut f32, rsd: usize, cw: usize) {
        let mask = _mm256_cmpgt_epi32(_mm256_set1_epi32(cw as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
        let r: [__m256; 8] = std::array::from_fn(|i| _mm256_maskload_ps(src.add(i * rss), mask));
        let t0 = _mm256_unpacklo_ps(r[0], r[1]);
        let t1 = _mm256_unpackhi_ps(r[0], r[1]);
        let t2 = _mm256_unpacklo_ps(r[2], r[3]);
        let t3 = _mm256_unpackhi_ps(r[2], r[3]);
        let t4 = _mm256_unpacklo_ps(r[4], r[5]);
        let t5 = _mm256_unpackhi_ps(r[4], r[5]);
        let t6 = _mm256_unpacklo_ps(r[6], r[7]);
        let t7 = _mm256_unpackhi_ps(r[6], r[7]);
        let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
        let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
        let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
        let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
        let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
        let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
        let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
        let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
        let out = [
            _mm256_permute2f128_ps::<0x20>(u0, u4),
            _mm256_permute2f128_ps::<0x20>(u1, u5),
            _mm256_permute2f128_ps::<0x20>(u2, u6),
            _mm256_permute2f128_ps::<0x20>(u3, u7),
            _mm256_permute2f128_ps::<0x31>(u0, u4),
            _mm256_permute2f128_ps::<0x31>(u1, u5),
            _mm256_permute2f128_ps::<0x31>(u2, u6),
            _mm256_permute2f128_ps::<0x31>(u3, u7),
        ];
        for (c, v) in out.into_iter().enumerate().take(cw) {
            _mm256_storeu_ps(dst.add(c * rsd), v);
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
    fn the_one_hot_backward_gives_the_bits_of_the_dense_products() {
        // The head of a batch of 13 rows, 21 inputs (post-ReLU, some exactly zero), 9
        // outputs, one gradient entry per row (one of them an exact zero), against the
        // plain chains of the dense products and row sums.
        let (batch, n_in, n_out) = (13, 21, 9);
        let x: Vec<f32> = data(batch * n_in, 7919).iter().map(|v| v.max(0.0)).collect();
        let w = data(n_out * n_in, 104_729);
        let index: Vec<usize> = (0..batch).map(|b| (b * 5) % n_out).collect();
        let value: Vec<f32> = (0..batch).map(|b| if b == 3 { 0.0 } else { (b as f32 - 6.5) * 0.037 }).collect();
        let mut dy = vec![0.0f32; batch * n_out];
        for b in 0..batch {
            dy[b * n_out + index[b]] = value[b];
        }
        let (mut gw, mut gb, mut dx) =
            (vec![f32::NAN; n_out * n_in], vec![f32::NAN; n_out], vec![f32::NAN; batch * n_in]);
        one_hot_backward(&mut gw, &mut gb, &mut dx, &index, &value, &x, &w);
        let (mut gw_ref, mut gb_ref, mut dx_ref) = (vec![0.0; n_out * n_in], vec![0.0; n_out], vec![0.0; batch * n_in]);
        // dW = dyᵀ·x (A = dyᵀ: row stride 1, column stride n_out), db = Σ rows, dX = dy·w gated.
        gemm_fma_plain(n_out, batch, n_in, &dy, 1, n_out, &x, n_in, &mut gw_ref, n_in, Start::Zero, End::Plain);
        sum_rows(&mut gb_ref, &dy);
        gemm_fma_plain(batch, n_out, n_in, &dy, n_out, 1, &w, n_in, &mut dx_ref, n_in, Start::Zero, End::Gate(&x));
        assert_eq!(bits(&gw), bits(&gw_ref));
        assert_eq!(bits(&gb), bits(&gb_ref));
        assert_eq!(bits(&dx), bits(&dx_ref));
        assert!(gw.iter().any(|&v| v != 0.0) && dx.iter().any(|&v| v != 0.0) && x.contains(&0.0));
        // Finiteness, as the backward pass decides its path.
        assert!(all_finite(&w));
        for bad in [f32::INFINITY, f32::NEG_INFINITY, f32::NAN] {
            let mut v = w.clone();
            v[100] = bad;
            assert!(!all_finite(&v), "{bad}");
        }
    }

    #[test]
    fn dot_layer_and_row_sums_match_their_definitions() {
        let (a, b) = (data(37, 7919), data(37, 31));
        let mut acc = [0f32; 8];
        for i in 0..32 {
            acc[i % 8] += a[i] * b[i];
        }
        let mut want = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
        for i in 32..37 {
            want += a[i] * b[i];
        }
        assert_eq!(dot(&a, &b).to_bits(), want.to_bits());
        // A layer of two rows: bias + dot, the ReLU cutting the negative one.
        let w: Vec<f32> = a.iter().chain(a.iter().map(|v| -v).collect::<Vec<_>>().iter()).copied().collect();
        let mut y = [f32::NAN; 2];
        layer_one(&mut y, &w, a.len(), &a, &[0.5, -0.25], true);
        assert_eq!(y[0].to_bits(), (0.5 + dot(&a, &a)).to_bits());
        assert_eq!(y[1], 0.0);
        layer_one(&mut y, &w, a.len(), &a, &[0.5, -0.25], false);
        assert_eq!(y[1].to_bits(), (-0.25 + dot(&w[37..], &a)).to_bits());
        assert!(y[1] < 0.0);
        // Layers of several shapes: every row bias + dot, bit for bit.
        for (n_in, n_out) in [(15, 64), (64, 9), (37, 6), (8, 3)] {
            let (w, x, bias) = (data(n_in * n_out, 7919), data(n_in, 31), data(n_out, 13));
            let mut y = vec![f32::NAN; n_out];
            layer_one(&mut y, &w, x.len(), &x, &bias, false);
            for o in 0..n_out {
                let want = bias[o] + dot(&w[o * n_in..(o + 1) * n_in], &x);
                assert_eq!(y[o].to_bits(), want.to_bits(), "{n_in}x{n_out}, row {o}");
            }
        }
        for n in [19, 64, 150] {
            let rows = data(5 * n, 13);
            let mut sum = vec![f32::NAN; n];
            sum_rows(&mut sum, &rows);
            for j in 0..n {
                let want = (0..5).fold(0.0f32, |s, r| s + rows[r * n + j]);
                assert_eq!(sum[j].to_bits(), want.to_bits(), "{n} columns, column {j}");
            }
        }
    }

    #[test]
    fn the_matrix_product_tiles_match_the_plain_chain_bit_for_bit() {
        // Shapes around the tile edges (6, 8, 12 and 4 rows, 16 and 64 columns, masked
        // tails) and the network's own (64 × 15, 64 × 64, 9 × 64), A read both ways, C with a
        // wider row stride, starting from zero and from a bias row, with and without the
        // ReLU.
        for &(m, k, n) in &[
            (1, 1, 1),
            (5, 3, 7),
            (6, 15, 64),
            (7, 64, 9),
            (13, 9, 17),
            (64, 15, 64),
            (9, 64, 64),
            (64, 64, 15),
            (3, 0, 5),
            (11, 70, 130),
        ] {
            // B tight (its last row ends the slice, so the tiles must mask it) or with three
            // NaN columns of room after each row (loaded whole, into lanes never stored).
            for (a_row_major, pad) in [(true, 3), (false, 3), (true, 0), (false, 0)] {
                for (mode, e) in [(0, 0), (1, 0), (1, 1), (0, 1), (0, 2), (1, 2)] {
                    let a = data(m * k, 7 + m);
                    let (rsa, csa) = if a_row_major { (k, 1) } else { (1, m) };
                    let rsb = n + pad;
                    let mut b = data(k * rsb, 13 + n);
                    for (i, x) in b.iter_mut().enumerate() {
                        if i % rsb >= n {
                            *x = f32::NAN;
                        }
                    }
                    let rsc = n + 2;
                    let c0 = data(m * rsc, 29);
                    let bias = data(n, 41);
                    let start = [Start::Zero, Start::Row(&bias)][mode];
                    // A gate with positive, zero, negative and NaN elements.
                    let gate: Vec<f32> =
                        (0..m * rsc).map(|i| [1.0, 0.0, -2.0, f32::NAN, 0.5, 3.0][(i * 7 + i / 5) % 6]).collect();
                    let end = [End::Plain, End::Relu, End::Gate(&gate)][e];
                    let mut c = c0.clone();
                    gemm_fma(m, k, n, &a, rsa, csa, &b, rsb, &mut c, rsc, start, end);
                    let mut r = c0.clone();
                    gemm_fma_plain(m, k, n, &a, rsa, csa, &b, rsb, &mut r, rsc, start, end);
                    assert_eq!(bits(&c), bits(&r), "m {m} k {k} n {n} row-major A {a_row_major} {start:?} {end:?}");
                    // The AVX2 tiles too, which an AVX-512 CPU would not dispatch to.
                    #[cfg(target_arch = "x86_64")]
                    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                        let mut c2 = c0.clone();
                        let row = if let Start::Row(row) = start { row.as_ptr() } else { std::ptr::null() };
                        let gate = if let End::Gate(g) = end { g.as_ptr() } else { std::ptr::null() };
                        let relu = matches!(end, End::Relu);
                        let (ap, bp, cp) = (a.as_ptr(), b.as_ptr(), c2.as_mut_ptr());
                        // SAFETY: the shapes fit the slices (as gemm_fma asserts); AVX2 and
                        // FMA were detected.
                        #[allow(unsafe_code)]
                        unsafe {
                            tiles::gemm256(
                                m,
                                k,
                                n,
                                ap,
                                rsa,
                                csa,
                                bp,
                                rsb,
                                b.len(),
                                cp,
                                rsc,
                                tiles::Mode { row, relu, gate },
                            )
                        };
                        assert_eq!(bits(&c2), bits(&r), "AVX2: m {m} k {k} n {n} {start:?} {end:?}");
                    }
                    // The plain chain is the product: against f64 sums, and padding untouched.
                    for i in 0..m {
                        for j in 0..rsc {
                            if j >= n {
                                assert_eq!(c[i * rsc + j].to_bits(), c0[i * rsc + j].to_bits());
                                continue;
                            }
                            let mut want = [0.0, bias[j] as f64][mode];
                            for p in 0..k {
                                want += a[i * rsa + p * csa] as f64 * b[p * rsb + j] as f64;
                            }
                            match end {
                                End::Plain => {}
                                End::Relu => want = want.max(0.0),
                                End::Gate(g) => want = if g[i * rsc + j] > 0.0 { want } else { 0.0 },
                            }
                            assert!((c[i * rsc + j] as f64 - want).abs() < 1e-4 * (1.0 + want.abs()), "({i},{j})");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn transposes_match_the_definition() {
        for &(rows, cols, rs) in
            &[(1, 1, 1), (8, 8, 8), (8, 3, 3), (9, 64, 64), (64, 15, 15), (64, 64, 70), (17, 23, 30)]
        {
            let src = data(rows * rs, 37);
            let mut dst = vec![f32::NAN; rows * cols];
            transpose(&mut dst, &src, rows, cols, rs);
            for r in 0..rows {
                for c in 0..cols {
                    assert_eq!(dst[c * rows + r].to_bits(), src[r * rs + c].to_bits(), "{rows}x{cols} at ({r},{c})");
                }
            }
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
