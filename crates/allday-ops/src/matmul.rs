//! The one door to the `gemm` crate: a strided matrix product on slices, bounds-checked.
//!
//! The fused convolution calls the GEMM directly, on cache-sized tiles and in the operand
//! layouts that measure fastest here, instead of going through candle's `matmul` (which
//! wants contiguous, batched operands and a full-size patch matrix).
#![allow(unsafe_code)]

use crate::real::Real;
use candle_core::{Result, bail};

/// A read-only `rows x cols` matrix inside `data`: element (r, c) at `r * rs + c * cs`.
#[derive(Clone, Copy)]
pub(crate) struct Mat<'a, T> {
    pub data: &'a [T],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

impl<'a, T> Mat<'a, T> {
    /// Row-major `rows x cols` with row stride `rs`.
    pub fn rows(data: &'a [T], rows: usize, cols: usize, rs: usize) -> Self {
        Mat { data, rows, cols, rs, cs: 1 }
    }

    /// The transpose (a view: strides swapped).
    pub fn t(self) -> Self {
        Mat { data: self.data, rows: self.cols, cols: self.rows, rs: self.cs, cs: self.rs }
    }
}

/// One past the largest offset a strided `rows x cols` matrix touches (0 when empty).
fn extent(rows: usize, cols: usize, rs: usize, cs: usize) -> usize {
    if rows == 0 || cols == 0 { 0 } else { (rows - 1) * rs + (cols - 1) * cs + 1 }
}

/// How a product may use the threads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Threads {
    /// On the calling thread (the caller parallelises over tiles).
    One,
    /// On rayon's pool, split inside the product.
    All,
}

/// `dst = a · b` (or `dst += a · b` when `accumulate`), `dst` an `a.rows x b.cols` matrix in
/// `dst_data` with row stride `dst_rs` and column stride 1.
///
/// Errors (never reads or writes out of bounds) when a stride or a slice is too short.
pub(crate) fn gemm<T: Real>(
    dst_data: &mut [T],
    dst_rs: usize,
    a: Mat<'_, T>,
    b: Mat<'_, T>,
    accumulate: bool,
    threads: Threads,
) -> Result<()> {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if b.rows != k {
        bail!("gemm: inner dimensions {k} and {} differ", b.rows)
    }
    if extent(m, n, dst_rs, 1) > dst_data.len()
        || extent(m, k, a.rs, a.cs) > a.data.len()
        || extent(k, n, b.rs, b.cs) > b.data.len()
        || (m > 1 && dst_rs < n)
    {
        bail!("gemm: an operand's strides exceed its slice ({m}x{k} by {k}x{n})")
    }
    if m == 0 || n == 0 {
        return Ok(());
    }
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                dst_data[r * dst_rs..][..n].fill(T::zero());
            }
        }
        return Ok(());
    }
    let parallelism = match threads {
        Threads::One => gemm::Parallelism::None,
        Threads::All => gemm::Parallelism::Rayon(crate::cpu::threads()),
    };
    // SAFETY: the checks above keep every element the product reads or writes inside the
    // three slices; `dst_data` is borrowed mutably, so nothing else aliases it, and the rows
    // of `dst` do not overlap (dst_rs >= n). The element type is f32 or f64, both of which
    // `gemm` supports.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst_data.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            T::one(),
            T::one(),
            false,
            false,
            false,
            parallelism,
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: Mat<'_, f64>, b: Mat<'_, f64>) -> Vec<f64> {
        let mut out = vec![0.0; a.rows * b.cols];
        for r in 0..a.rows {
            for c in 0..b.cols {
                out[r * b.cols + c] =
                    (0..a.cols).map(|t| a.data[r * a.rs + t * a.cs] * b.data[t * b.rs + c * b.cs]).sum();
            }
        }
        out
    }

    #[test]
    fn strided_products_equal_the_naive_sum() {
        let a: Vec<f64> = (0..35).map(|v| (v as f64 * 0.37).sin()).collect();
        let b: Vec<f64> = (0..40).map(|v| (v as f64 * 0.11).cos()).collect();
        for (am, bm) in
            [(Mat::rows(&a, 5, 7, 7), Mat::rows(&b, 7, 4, 5)), (Mat::rows(&a, 7, 5, 5).t(), Mat::rows(&b, 4, 7, 8).t())]
        {
            for threads in [Threads::One, Threads::All] {
                let mut dst = vec![1.0; 5 * 6];
                gemm(&mut dst, 6, am, bm, true, threads).unwrap();
                let want = naive(am, bm);
                for r in 0..5 {
                    for c in 0..4 {
                        assert!((dst[r * 6 + c] - 1.0 - want[r * 4 + c]).abs() < 1e-12);
                    }
                    assert_eq!(&dst[r * 6 + 4..r * 6 + 6], &[1.0, 1.0], "padding columns untouched");
                }
                gemm(&mut dst, 6, am, bm, false, threads).unwrap();
                assert!((dst[6 + 2] - want[4 + 2]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn short_slices_are_refused() {
        let a = vec![0.0f32; 6];
        let mut dst = vec![0.0f32; 3];
        assert!(gemm(&mut dst, 2, Mat::rows(&a, 2, 3, 3), Mat::rows(&a, 3, 2, 2), false, Threads::One).is_err());
        assert!(gemm(&mut dst, 2, Mat::rows(&a, 2, 3, 3), Mat::rows(&a, 2, 2, 2), false, Threads::One).is_err());
    }
}
