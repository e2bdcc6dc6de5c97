//! The matrix product of the networks behind a safe, bounds-checked wrapper over the
//! register-tiled kernel [`kernels::gemm_fma`]: operands with any strides, `B` packed into
//! rows first when its columns are not contiguous.

use crate::kernels::{self, End, Start};
use std::cell::RefCell;

/// A matrix operand: a slice with row and column strides.
#[derive(Clone, Copy)]
pub struct Mat<'a> {
    /// The elements.
    pub data: &'a [f32],
    /// Row stride.
    pub rs: usize,
    /// Column stride.
    pub cs: usize,
}

impl<'a> Mat<'a> {
    /// The same elements seen transposed (strides swapped).
    pub fn t(self) -> Mat<'a> {
        Mat { data: self.data, rs: self.cs, cs: self.rs }
    }
}

thread_local! {
    /// `B` copied into contiguous rows (reused between products on this thread).
    static PACKED: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// `C[m×n] = A[m×k]·B[k×n]`, `C` with row stride `rsc` and column stride `csc` (one of them
/// 1). Each element is one fused multiply-add chain over `k` in order, so the result does not
/// depend on the CPU's vector width. Panics if a slice is too short for its shape and strides.
#[allow(clippy::too_many_arguments)] // the BLAS signature: shape, operands, output
pub fn gemm(m: usize, k: usize, n: usize, a: Mat, b: Mat, c: &mut [f32], rsc: usize, csc: usize) {
    if csc != 1 {
        // Column-major C: compute Cᵀ = Bᵀ·Aᵀ into rows instead.
        assert!(rsc == 1, "gemm: C needs one unit stride");
        return product(n, k, m, b.t(), a.t(), Start::Zero, End::Plain, c, csc);
    }
    product(m, k, n, a, b, Start::Zero, End::Plain, c, rsc)
}

/// The input gradient of a layer below a ReLU: `C[m×n] = A[m×k]·B[k×n]` (`C` row-major with
/// row stride `rsc`), then 0 wherever the layer's output `gate` (laid out as `C`) was not
/// positive; the mask rides on the product's registers.
#[allow(clippy::too_many_arguments)] // shape, operands, gate, output
pub fn gemm_gated(m: usize, k: usize, n: usize, a: Mat, b: Mat, gate: &[f32], c: &mut [f32], rsc: usize) {
    product(m, k, n, a, b, Start::Zero, End::Gate(gate), c, rsc)
}

/// A dense layer: `Y[m×n] = bias + X[m×k]·W[k×n]` row by row (`Y` row-major with row stride
/// `rsy`), then the ReLU when `relu`; the bias and the ReLU ride on the product's registers.
#[allow(clippy::too_many_arguments)] // shape, operands, bias, output
pub fn layer(m: usize, k: usize, n: usize, x: Mat, w: Mat, bias: &[f32], relu: bool, y: &mut [f32], rsy: usize) {
    product(m, k, n, x, w, Start::Row(bias), if relu { End::Relu } else { End::Plain }, y, rsy)
}

/// [`kernels::gemm_fma`] on any `B`: packed into contiguous rows first unless they are.
#[allow(clippy::too_many_arguments)]
fn product(m: usize, k: usize, n: usize, a: Mat, b: Mat, start: Start, end: End, c: &mut [f32], rsc: usize) {
    if m == 0 || n == 0 {
        return;
    }
    // B's rows are already contiguous (a single column, or no rows, counts as such).
    if b.cs == 1 || n == 1 || k == 0 {
        kernels::gemm_fma(m, k, n, a.data, a.rs, a.cs, b.data, b.rs, c, rsc, start, end);
        return;
    }
    PACKED.with(|buf| {
        let mut buf = buf.borrow_mut();
        // Grown once to the largest operand, never shrunk (refilling it for every
        // layer cost a memset per product).
        if buf.len() < k * n {
            buf.resize(k * n, 0.0);
        }
        let buf = &mut buf[..k * n];
        if b.rs == 1 {
            // Column-major B (a weight seen transposed): its columns are the rows we need.
            kernels::transpose(buf, b.data, n, k, b.cs);
        } else {
            assert!((k - 1) * b.rs + (n - 1) * b.cs < b.data.len(), "gemm: B too short");
            for p in 0..k {
                for j in 0..n {
                    buf[p * n + j] = b.data[p * b.rs + j * b.cs];
                }
            }
        }
        kernels::gemm_fma(m, k, n, a.data, a.rs, a.cs, buf, n, c, rsc, start, end);
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gemm_with_transposed_operand_matches_naive() {
        // A 2x3, B^T given as 4x3 row-major (so B is 3x4).
        let a = [1., 2., 3., 4., 5., 6.];
        let bt: Vec<f32> = (0..12).map(|v| v as f32 * 0.5).collect();
        let mut c = vec![1.0f32; 8];
        gemm(2, 3, 4, Mat { data: &a, rs: 3, cs: 1 }, Mat { data: &bt, rs: 1, cs: 3 }, &mut c, 4, 1);
        for i in 0..2 {
            for j in 0..4 {
                let want: f32 = (0..3).map(|k| a[i * 3 + k] * bt[j * 3 + k]).sum::<f32>();
                assert_eq!(c[i * 4 + j], want);
            }
        }
        // The same product written column-major (row stride 1, column stride 2).
        let mut ct = vec![1.0f32; 8];
        gemm(2, 3, 4, Mat { data: &a, rs: 3, cs: 1 }, Mat { data: &bt, rs: 1, cs: 3 }, &mut ct, 1, 2);
        for i in 0..2 {
            for j in 0..4 {
                assert_eq!(ct[j * 2 + i], c[i * 4 + j]);
            }
        }
        // As a layer: bias added, negative sums cut to zero by the ReLU.
        let bias = [-20.0f32, 0.5, -3.0, 1.0];
        let mut y = vec![f32::NAN; 8];
        layer(2, 3, 4, Mat { data: &a, rs: 3, cs: 1 }, Mat { data: &bt, rs: 1, cs: 3 }, &bias, true, &mut y, 4);
        for i in 0..2 {
            for j in 0..4 {
                assert_eq!(y[i * 4 + j], (bias[j] + c[i * 4 + j]).max(0.0));
            }
        }
        assert!(y.contains(&0.0) && y.iter().any(|&v| v > 0.0));
    }
}
