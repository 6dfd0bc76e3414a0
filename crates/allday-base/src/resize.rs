//! Bilinear resizing of one image plane on the host (PyTorch's `F.interpolate(mode =
//! "bilinear", align_corners = False)` without antialiasing): the taps of each axis and
//! the kernel, which `allday_ops::resize_bilinear` also runs inside its tensor op.

use crate::error::{BaseError, Result};
use crate::float::Float;

/// One output index of a bilinear resize along one axis: the two source indices and
/// their weights (PyTorch's `align_corners = false` rule, source index clamped at 0).
#[derive(Clone, Copy, Debug)]
pub struct Tap {
    /// Lower source index.
    pub i0: usize,
    /// Upper source index (`i0 + 1`, or `i0` at the last row / column).
    pub i1: usize,
    /// Weight of `i0`.
    pub w0: f64,
    /// Weight of `i1`.
    pub w1: f64,
}

/// The interpolation taps resizing an axis of length `n_in` (positive) to `n_out`:
/// `src = (dst + 0.5) n_in / n_out - 0.5`, clamped to `>= 0`.
pub fn bilinear_taps(n_in: usize, n_out: usize) -> Vec<Tap> {
    let scale = n_in as f64 / n_out as f64;
    (0..n_out)
        .map(|o| {
            let src = ((o as f64 + 0.5) * scale - 0.5).max(0.0);
            let i0 = (src.floor() as usize).min(n_in.saturating_sub(1));
            let i1 = (i0 + 1).min(n_in.saturating_sub(1));
            let w1 = src - i0 as f64;
            Tap { i0, i1, w0: 1.0 - w1, w1 }
        })
        .collect()
}

/// Writes the resize of `src` (rows of `w` values, as many as `rows` reads) into `dst`
/// (`rows.len() x cols.len()`); the taps come from [`bilinear_taps`] for these sizes.
pub fn resize_plane_with_taps<T: Float>(src: &[T], w: usize, dst: &mut [T], rows: &[Tap], cols: &[Tap]) {
    let wo = cols.len();
    let cols: Vec<(usize, usize, T, T)> = cols.iter().map(|t| (t.i0, t.i1, T::of_f64(t.w0), T::of_f64(t.w1))).collect();
    for (r, d) in rows.iter().zip(dst.chunks_exact_mut(wo)) {
        let (wy0, wy1) = (T::of_f64(r.w0), T::of_f64(r.w1));
        let (s0, s1) = (&src[r.i0 * w..][..w], &src[r.i1 * w..][..w]);
        for (&(c0, c1, wx0, wx1), dv) in cols.iter().zip(d.iter_mut()) {
            *dv = wy0 * (wx0 * s0[c0] + wx1 * s0[c1]) + wy1 * (wx0 * s1[c0] + wx1 * s1[c1]);
        }
    }
}

/// Bilinear resize of one row-major `h x w` plane to `ho x wo`; used where data already
/// lives in a `Vec`, e.g. upsampling a prediction to the ground truth's size for
/// evaluation.
///
/// ```
/// let up = allday_base::resize_bilinear_plane(&[0f32, 1.], 1, 2, 1, 4)?;
/// assert_eq!(up, [0., 0.25, 0.75, 1.]);
/// # Ok::<(), allday_base::BaseError>(())
/// ```
pub fn resize_bilinear_plane<T: Float>(src: &[T], h: usize, w: usize, ho: usize, wo: usize) -> Result<Vec<T>> {
    if h == 0 || w == 0 || ho == 0 || wo == 0 || src.len() != h * w {
        return Err(BaseError::invalid(
            "src",
            format!("plane of {} values cannot be {h}x{w} resized to {ho}x{wo}", src.len()),
        ));
    }
    let mut dst = vec![T::zero(); ho * wo];
    resize_plane_with_taps(src, w, &mut dst, &bilinear_taps(h, ho), &bilinear_taps(w, wo));
    Ok(dst)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halving_averages_pairs_and_bad_sizes_are_named() {
        // 4 -> 2 along x: src = 2 dst + 0.5, so each output averages two inputs.
        let out = resize_bilinear_plane(&[0f64, 2., 4., 6.], 1, 4, 1, 2).unwrap();
        assert_eq!(out, [1., 5.]);
        match resize_bilinear_plane(&[0f32; 5], 2, 3, 1, 1) {
            Err(BaseError::Invalid { arg, .. }) => assert_eq!(arg, "src"),
            other => panic!("expected an invalid `src`, got {other:?}"),
        }
        assert!(resize_bilinear_plane(&[0f32; 4], 2, 2, 0, 1).is_err());
    }
}
