//! Max pooling with padding (PyTorch's `max_pool2d`, e.g. the ResNet stem's 3x3 / 2 / 1).

use crate::check;
use crate::error::{OpsError, Result};
use crate::plane::{self, PlaneKernel};
use crate::real::Real;
use candle_core::Tensor;

/// Pooling window: square `kernel`, `stride`, implicit `-inf` padding (`ceil_mode = false`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MaxPool2d {
    /// Window side.
    pub kernel: usize,
    /// Step between windows.
    pub stride: usize,
    /// Implicit padding on every side, at most `kernel / 2`.
    pub padding: usize,
}

impl MaxPool2d {
    /// The ResNet stem's pool: 3x3 window, stride 2, padding 1.
    pub const RESNET_STEM: MaxPool2d = MaxPool2d { kernel: 3, stride: 2, padding: 1 };

    fn out_len(&self, n: usize) -> usize {
        (n + 2 * self.padding - self.kernel) / self.stride + 1
    }

    /// Window rows (or columns) `[start, end)` of output index `o` in an axis of length `n`.
    fn window(&self, o: usize, n: usize) -> (usize, usize) {
        let start = (o * self.stride) as isize - self.padding as isize;
        let end = (start + self.kernel as isize).min(n as isize);
        (start.max(0) as usize, end as usize)
    }

    /// Flat index of the maximum of output `(oi, oj)`, PyTorch's rule: the first maximum
    /// in row-major order wins, and a NaN wins over everything.
    fn argmax<T: Real>(&self, src: &[T], h: usize, w: usize, oi: usize, oj: usize) -> usize {
        let (r0, r1) = self.window(oi, h);
        let (c0, c1) = self.window(oj, w);
        let mut best = r0 * w + c0;
        let mut best_v = T::neg_infinity();
        for r in r0..r1 {
            for c in c0..c1 {
                let v = src[r * w + c];
                if v > best_v || v.is_nan() {
                    best_v = v;
                    best = r * w + c;
                    if v.is_nan() {
                        return best;
                    }
                }
            }
        }
        best
    }
}

/// The larger of `a` and `b`, NaN if either is (PyTorch's max pooling propagates NaN).
/// The first maximum of the 3x3 window at `base` (row stride `w`), as
/// [`MaxPool2d::argmax`] finds it, or `None` when the window holds a NaN (whose first
/// occurrence the general scan returns).
#[inline(always)]
fn argmax3<T: Real>(src: &[T], w: usize, base: usize) -> Option<usize> {
    let window = &src[base..=base + 2 * w + 2];
    // `b` replaces `a` only when strictly larger: the earlier of equal maxima wins, in any
    // grouping that keeps the order, so rows reduce independently (a short dependency
    // chain) and then combine.
    let pick = |a: (usize, T), b: (usize, T)| if b.1 > a.1 { b } else { a };
    let row = |o: usize| pick(pick((o, window[o]), (o + 1, window[o + 1])), (o + 2, window[o + 2]));
    let (best, _) = pick(pick(row(0), row(w)), row(2 * w));
    // A NaN anywhere makes the sum NaN (so may infinities of both signs: the general scan
    // then decides, which is only slower).
    let row_sum = |o: usize| window[o] + window[o + 1] + window[o + 2];
    let sum = row_sum(0) + row_sum(w) + row_sum(2 * w);
    (!sum.is_nan()).then_some(base + best)
}

#[inline(always)]
fn nan_max<T: Real>(a: T, b: T) -> T {
    if a > b || a.is_nan() { a } else { b }
}

#[inline(always)]
fn max_into_impl<T: Real>(acc: &mut [T], row: &[T]) {
    for (a, &v) in acc.iter_mut().zip(row) {
        *a = nan_max(*a, v);
    }
}

crate::cpu::simd_dispatch!(
    /// `acc[c] = max(acc[c], row[c])`, NaN-propagating.
    fn max_into<T>(acc: &mut [T], row: &[T]) => max_into_impl
);

impl PlaneKernel for MaxPool2d {
    const NAME: &'static str = "max-pool2d";
    const BWD_NAME: &'static str = "max-pool2d-bwd";

    fn out_hw(&self, h: usize, w: usize) -> (usize, usize) {
        (self.out_len(h), self.out_len(w))
    }

    /// Separably: each output row's window rows are reduced to one row of column maxima
    /// (a vectorised pass), then each output takes the maximum of its columns. The argmax
    /// scan the backward needs was 2 % of DepthNet inference's samples as the forward.
    fn forward<T: Real>(&self, src: &[T], h: usize, w: usize, dst: &mut [T]) {
        let wo = self.out_len(w);
        let mut columns = vec![T::zero(); w];
        for (oi, row) in dst.chunks_exact_mut(wo).enumerate() {
            let (r0, r1) = self.window(oi, h);
            columns.copy_from_slice(&src[r0 * w..][..w]);
            for r in r0 + 1..r1 {
                max_into(&mut columns, &src[r * w..][..w]);
            }
            for (oj, d) in row.iter_mut().enumerate() {
                let (c0, c1) = self.window(oj, w);
                *d = columns[c0 + 1..c1].iter().fold(columns[c0], |m, &v| nan_max(m, v));
            }
        }
    }

    /// Windows of 3x3 inside the plane (nearly all of the stem's) take an unrolled scan
    /// ([`argmax3`]); the others, and any window holding a NaN, the general one.
    fn backward<T: Real>(&self, src: &[T], h: usize, w: usize, grad_dst: &[T], grad_src: &mut [T]) {
        let wo = self.out_len(w);
        for (oi, row) in grad_dst.chunks_exact(wo).enumerate() {
            let (r0, r1) = self.window(oi, h);
            let full_rows = self.kernel == 3 && r1 - r0 == 3;
            for (oj, &g) in row.iter().enumerate() {
                let (c0, c1) = self.window(oj, w);
                let fast = if full_rows && c1 - c0 == 3 { argmax3(src, w, r0 * w + c0) } else { None };
                grad_src[fast.unwrap_or_else(|| self.argmax(src, h, w, oi, oj))] += g;
            }
        }
    }
}

fn validate(x: &Tensor, p: MaxPool2d) -> Result<()> {
    let d = check::tensor(x, "x", 4, "[B,C,H,W]")?;
    if p.kernel == 0 || p.stride == 0 {
        return Err(OpsError::invalid("pool", format!("kernel and stride must be positive, got {p:?}")));
    }
    if 2 * p.padding > p.kernel {
        return Err(OpsError::invalid("pool", format!("padding must be at most kernel / 2, got {p:?}")));
    }
    if d[2] + 2 * p.padding < p.kernel || d[3] + 2 * p.padding < p.kernel {
        return Err(OpsError::invalid("x", format!("{d:?} is smaller than the pooling window {p:?}")));
    }
    Ok(())
}

/// Max pooling of `x` `[B,C,H,W]` as PyTorch's `max_pool2d(kernel, stride, padding)`;
/// the gradient goes to the first maximum of each window. Fused on CPU,
/// [`max_pool2d_composed`] elsewhere.
///
/// ```
/// use allday_ops::{max_pool2d, MaxPool2d};
/// use candle_core::{Device, Tensor};
/// let x = Tensor::arange(0f32, 16., &Device::Cpu)?.reshape((1, 1, 4, 4))?;
/// let y = max_pool2d(&x, MaxPool2d::RESNET_STEM)?;
/// assert_eq!(y.flatten_all()?.to_vec1::<f32>()?, [5., 7., 13., 15.]);
/// # Ok::<(), allday_ops::OpsError>(())
/// ```
pub fn max_pool2d(x: &Tensor, pool: MaxPool2d) -> Result<Tensor> {
    validate(x, pool)?;
    if crate::use_fused_kernels(x.device()) { Ok(plane::apply(x, pool)?) } else { max_pool2d_composed(x, pool) }
}

/// Reference max pooling composed from candle primitives (any device): pad with `-inf`,
/// then the element-wise maximum of the `kernel^2` strided views (`index_select`).
/// Ties between views split the gradient, unlike the fused op; inputs without ties agree.
pub fn max_pool2d_composed(x: &Tensor, pool: MaxPool2d) -> Result<Tensor> {
    validate(x, pool)?;
    let (b, c, h, w) = x.dims4()?;
    let p = pool.padding;
    let (ho, wo) = pool.out_hw(h, w);
    let mut padded = x.clone();
    if p > 0 {
        let neg = |shape: (usize, usize, usize, usize)| {
            Tensor::full(f64::NEG_INFINITY, shape, x.device())?.to_dtype(x.dtype())
        };
        padded = Tensor::cat(&[neg((b, c, h, p))?, padded, neg((b, c, h, p))?], 3)?;
        padded = Tensor::cat(&[neg((b, c, p, w + 2 * p))?, padded, neg((b, c, p, w + 2 * p))?], 2)?;
    }
    let strided = |start: usize, n: usize| -> Result<Tensor> {
        let idx: Vec<u32> = (0..n).map(|o| (start + o * pool.stride) as u32).collect();
        Ok(Tensor::new(idx, x.device())?)
    };
    let mut out: Option<Tensor> = None;
    for a in 0..pool.kernel {
        let rows = padded.index_select(&strided(a, ho)?, 2)?;
        for bb in 0..pool.kernel {
            let view = rows.index_select(&strided(bb, wo)?, 3)?;
            out = Some(match out {
                None => view,
                Some(m) => m.maximum(&view)?,
            });
        }
    }
    out.ok_or_else(|| OpsError::invalid("pool", "empty window"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The separable forward equals, per output, the value at the backward's argmax: on
    /// odd sizes, with ties, infinities and NaNs (which must propagate).
    #[test]
    fn separable_forward_equals_the_argmax_value() {
        let (h, w) = (7, 9);
        let mut src: Vec<f32> = (0..h * w).map(|i| ((i * 37 % 11) as f32) - 5.0).collect();
        src[10] = f32::NAN;
        src[40] = f32::NEG_INFINITY;
        src[41] = f32::INFINITY;
        src[62] = f32::NAN;
        for pool in [
            MaxPool2d::RESNET_STEM,
            MaxPool2d { kernel: 2, stride: 2, padding: 1 },
            MaxPool2d { kernel: 3, stride: 1, padding: 0 },
        ] {
            let (ho, wo) = pool.out_hw(h, w);
            let mut dst = vec![0.0f32; ho * wo];
            pool.forward(&src, h, w, &mut dst);
            let mut nans = 0;
            for oi in 0..ho {
                for oj in 0..wo {
                    let want = src[pool.argmax(&src, h, w, oi, oj)];
                    let got = dst[oi * wo + oj];
                    nans += usize::from(want.is_nan());
                    assert!(got == want || (got.is_nan() && want.is_nan()), "{pool:?} ({oi},{oj}): {got} vs {want}");
                }
            }
            assert!(nans > 0, "the case must contain NaN windows");
        }
    }

    /// The unrolled 3x3 scan picks the general scan's window position on every window of
    /// values drawn from a set with ties, infinities and NaN.
    #[test]
    fn unrolled_scan_equals_the_general_one() {
        let values = [f32::NEG_INFINITY, -1.0, 0.0, 0.0, 2.0, 2.0, f32::INFINITY, f32::NAN];
        let pool = MaxPool2d::RESNET_STEM;
        // Output (1, 1) of a 4x5 plane reads the full window of rows 1..4, columns 1..4.
        let (h, w) = (4, 5);
        let mut state = 12345u64;
        let mut fast_cases = 0;
        for case in 0..20_000 {
            let src: Vec<f32> = (0..h * w)
                .map(|_| {
                    state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    values[(state >> 33) as usize % values.len()]
                })
                .collect();
            let window: Vec<f32> = (1..4).flat_map(|r| src[r * w + 1..r * w + 4].to_vec()).collect();
            match argmax3(&src, w, w + 1) {
                Some(fast) => {
                    fast_cases += 1;
                    assert_eq!(fast, pool.argmax(&src, h, w, 1, 1), "case {case}: {window:?}");
                }
                None => assert!(
                    window.iter().any(|v| v.is_nan())
                        || window.contains(&f32::INFINITY) && window.contains(&f32::NEG_INFINITY),
                    "case {case}: fell back without a NaN: {window:?}"
                ),
            }
        }
        assert!(fast_cases > 1000, "the unrolled scan decided only {fast_cases} windows");
    }
}
