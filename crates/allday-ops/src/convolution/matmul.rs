//! The one door to the `gemm` crate: a strided matrix product on slices, bounds-checked.
//!
//! The fused convolution calls the GEMM directly, on cache-sized tiles and in the operand
//! layouts that measure fastest here, instead of going through candle's `matmul` (which
//! wants contiguous, batched operands and a full-size patch matrix).
#![allow(unsafe_code)]

use crate::cpu::SharedMut;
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

    /// Rows `first..first + n` (a view).
    pub fn row_block(self, first: usize, n: usize) -> Self {
        Mat { data: &self.data[(first * self.rs).min(self.data.len())..], rows: n, ..self }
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

/// A writable `rows x cols` matrix: element (r, c) at `r * rs + c * cs` from `ptr`.
///
/// Built from an exclusive slice ([`MatMut::rows`]) or from a [`SharedMut`] buffer that
/// several threads write in element-disjoint, possibly interleaved parts
/// ([`MatMut::shared`], e.g. each thread a block of columns of one weight gradient).
pub(crate) struct MatMut<'a, T> {
    ptr: *mut T,
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
    _borrow: std::marker::PhantomData<&'a mut T>,
}

impl<'a, T> MatMut<'a, T> {
    fn checked(ptr: *mut T, len: usize, rows: usize, cols: usize, rs: usize, cs: usize) -> Result<Self> {
        // Distinct elements must be distinct memory: one stride must step over a whole
        // row or column of the other.
        let injective = rows <= 1 || cols <= 1 || rs >= cols * cs || cs >= rows * rs;
        if extent(rows, cols, rs, cs) > len || !injective {
            bail!("gemm: destination {rows}x{cols} with strides ({rs}, {cs}) does not fit a buffer of {len}")
        }
        Ok(MatMut { ptr, rows, cols, rs, cs, _borrow: std::marker::PhantomData })
    }

    /// Row-major `rows x cols` with row stride `rs` in `data`.
    pub fn rows(data: &'a mut [T], rows: usize, cols: usize, rs: usize) -> Result<Self> {
        Self::checked(data.as_mut_ptr(), data.len(), rows, cols, rs, 1)
    }

    /// `rows x cols` with strides `(rs, cs)` from element `start` of `shared`.
    ///
    /// # Safety
    /// No element of this matrix may be read or written through anything else while it
    /// is alive.
    pub unsafe fn shared(
        shared: &SharedMut<'a, T>,
        start: usize,
        rows: usize,
        cols: usize,
        rs: usize,
        cs: usize,
    ) -> Result<Self> {
        let (ptr, len) = shared.raw_from(start)?;
        Self::checked(ptr, len, rows, cols, rs, cs)
    }
}

/// `dst = a · b` (or `dst += a · b` when `accumulate`), single-threaded: callers split
/// the work across threads themselves (the `gemm` crate's own threading measured slower
/// on the convolution's shapes).
///
/// Errors (never reads or writes out of bounds) when a stride or a slice is too short.
pub(crate) fn gemm<T: Real>(dst: MatMut<'_, T>, a: Mat<'_, T>, b: Mat<'_, T>, accumulate: bool) -> Result<()> {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if b.rows != k || dst.rows != m || dst.cols != n {
        bail!("gemm: shapes {}x{} = {m}x{k} by {}x{n} do not agree", dst.rows, dst.cols, b.rows)
    }
    if extent(m, k, a.rs, a.cs) > a.data.len() || extent(k, n, b.rs, b.cs) > b.data.len() {
        bail!("gemm: an operand's strides exceed its slice ({m}x{k} by {k}x{n})")
    }
    if m == 0 || n == 0 {
        return Ok(());
    }
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                for c in 0..n {
                    // SAFETY: (r, c) is inside the destination's checked extent.
                    unsafe { *dst.ptr.add(r * dst.rs + c * dst.cs) = T::zero() };
                }
            }
        }
        return Ok(());
    }
    // SAFETY: the checks above keep every element the product reads inside `a` and `b`'s
    // slices and every element it writes inside the destination's checked extent, whose
    // elements are distinct memory and exclusively ours (`MatMut`'s contract). The element
    // type is f32 or f64, both of which `gemm` supports.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.ptr,
            dst.cs as isize,
            dst.rs as isize,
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
            gemm::Parallelism::None,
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
            let mut dst = vec![1.0; 5 * 6];
            gemm(MatMut::rows(&mut dst, 5, 4, 6).unwrap(), am, bm, true).unwrap();
            let want = naive(am, bm);
            for r in 0..5 {
                for c in 0..4 {
                    assert!((dst[r * 6 + c] - 1.0 - want[r * 4 + c]).abs() < 1e-12);
                }
                assert_eq!(&dst[r * 6 + 4..r * 6 + 6], &[1.0, 1.0], "padding columns untouched");
            }
            gemm(MatMut::rows(&mut dst, 5, 4, 6).unwrap(), am, bm, false).unwrap();
            assert!((dst[6 + 2] - want[4 + 2]).abs() < 1e-12);
            // A column-major destination, written through a shared buffer.
            let mut cm = vec![0.0; 4 * 5];
            let shared = SharedMut::new(&mut cm);
            // SAFETY: the only view of `cm` while it lives.
            gemm(unsafe { MatMut::shared(&shared, 0, 5, 4, 1, 5) }.unwrap(), am, bm, false).unwrap();
            for r in 0..5 {
                for c in 0..4 {
                    assert!((cm[c * 5 + r] - want[r * 4 + c]).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn short_slices_are_refused() {
        let a = vec![0.0f32; 6];
        let mut dst = vec![0.0f32; 3];
        assert!(MatMut::rows(&mut dst, 2, 2, 2).is_err(), "destination too short");
        let mut dst = vec![0.0f32; 4];
        assert!(MatMut::rows(&mut dst, 2, 2, 1).is_err(), "overlapping rows");
        let d = MatMut::rows(&mut dst, 2, 2, 2).unwrap();
        assert!(gemm(d, Mat::rows(&a, 2, 3, 3), Mat::rows(&a, 2, 2, 2), false).is_err(), "inner dims");
        let d = MatMut::rows(&mut dst, 2, 2, 2).unwrap();
        assert!(gemm(d, Mat::rows(&a, 2, 3, 3), Mat::rows(&a, 3, 2, 3), false).is_err(), "short b");
    }
}
