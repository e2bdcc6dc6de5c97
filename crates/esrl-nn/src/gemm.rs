//! The one place that calls the GEMM kernel (`matrixmultiply::sgemm`), behind a safe,
//! bounds-checked wrapper.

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

fn last_index(rows: usize, cols: usize, rs: usize, cs: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (rows - 1) * rs + (cols - 1) * cs
    }
}

impl<'a> Mat<'a> {
    /// The same elements seen transposed (strides swapped).
    pub fn t(self) -> Mat<'a> {
        Mat { data: self.data, rs: self.cs, cs: self.rs }
    }
}

/// `C[m×n] = A[m×k]·B[k×n] + beta·C`, `C` with row stride `rsc` and column stride `csc`
/// (`csc = 1`: row-major). Panics if a slice is too short for its shape and strides.
#[allow(clippy::too_many_arguments)] // the BLAS signature: shape, operands, output
pub fn gemm(m: usize, k: usize, n: usize, a: Mat, b: Mat, beta: f32, c: &mut [f32], rsc: usize, csc: usize) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(k == 0 || last_index(m, k, a.rs, a.cs) < a.data.len(), "gemm: A too short");
    assert!(k == 0 || last_index(k, n, b.rs, b.cs) < b.data.len(), "gemm: B too short");
    assert!(last_index(m, n, rsc, csc) < c.len(), "gemm: C too short");
    // SAFETY: the asserts above guarantee that every element the kernel reads or writes,
    // (i·rs + j·cs) for i < rows, j < cols, lies inside the corresponding slice; `c` is an
    // exclusive borrow, so it does not alias `a` or `b`.
    #[allow(unsafe_code)]
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.data.as_ptr(),
            a.rs as isize,
            a.cs as isize,
            b.data.as_ptr(),
            b.rs as isize,
            b.cs as isize,
            beta,
            c.as_mut_ptr(),
            rsc as isize,
            csc as isize,
        );
    }
}

/// Dot product with eight independent accumulators (vectorises well; used for batch 1).
#[inline]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0f32; 8];
    let chunks = n / 8;
    for c in 0..chunks {
        let (x, y) = (&a[c * 8..c * 8 + 8], &b[c * 8..c * 8 + 8]);
        for j in 0..8 {
            acc[j] += x[j] * y[j];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for i in chunks * 8..n {
        s += a[i] * b[i];
    }
    s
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
        gemm(2, 3, 4, Mat { data: &a, rs: 3, cs: 1 }, Mat { data: &bt, rs: 1, cs: 3 }, 1.0, &mut c, 4, 1);
        for i in 0..2 {
            for j in 0..4 {
                let want: f32 = 1.0 + (0..3).map(|k| a[i * 3 + k] * bt[j * 3 + k]).sum::<f32>();
                assert_eq!(c[i * 4 + j], want);
            }
        }
        // The same product written column-major (row stride 1, column stride 2).
        let mut ct = vec![1.0f32; 8];
        gemm(2, 3, 4, Mat { data: &a, rs: 3, cs: 1 }, Mat { data: &bt, rs: 1, cs: 3 }, 1.0, &mut ct, 1, 2);
        for i in 0..2 {
            for j in 0..4 {
                assert_eq!(ct[j * 2 + i], c[i * 4 + j]);
            }
        }
    }

    #[test]
    fn dot_matches_naive() {
        let a: Vec<f32> = (0..19).map(|v| v as f32).collect();
        let b: Vec<f32> = (0..19).map(|v| (v % 3) as f32).collect();
        assert_eq!(dot(&a, &b), a.iter().zip(&b).map(|(x, y)| x * y).sum::<f32>());
    }
}
