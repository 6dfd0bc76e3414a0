//! The fused SSIM loss kernel (Monodepth2's: reflection pad 1, 3x3 mean, C1 = 0.01^2,
//! C2 = 0.03^2, output `clamp((1 - SSIM) / 2, 0, 1)` per channel) with its hand-derived
//! backward.
//!
//! `allday-photometric::ssim_loss` validates its arguments and calls [`ssim_loss`]
//! on CPU; the composed reference path lives beside it there.
//!
//! With the five window moments `mx, my, exx, eyy, exy` (3x3 means of x, y, x^2, y^2, xy
//! over the reflection-padded planes), `sx = exx - mx^2`, `sy = eyy - my^2`,
//! `sxy = exy - mx my`, SSIM = `n1 n2 / (d1 d2)` with `n1 = 2 mx my + C1`,
//! `n2 = 2 sxy + C2`, `d1 = mx^2 + my^2 + C1`, `d2 = sx + sy + C2`. The backward takes
//! the derivative of SSIM w.r.t. each moment, spreads it back over the 3x3 windows
//! (the adjoint of the mean) and folds the padding back (the adjoint of the reflection).

use crate::cpu::{View4, simd_dispatch, slice, threads, with_real, zeroed};
use crate::real::{Real, clamp};
use candle_core::WithDType;
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Tensor, bail};
use rayon::prelude::*;

/// SSIM's stabilising constant for the means, `0.01^2`.
pub const SSIM_C1: f64 = 0.01 * 0.01;
/// SSIM's stabilising constant for the variances, `0.03^2`.
pub const SSIM_C2: f64 = 0.03 * 0.03;

/// Per-pixel SSIM loss of `x` and `y` (both `[B,C,H,W]`, H, W >= 2) with the fused CPU
/// kernel; differentiable w.r.t. both. Arguments must be validated and on the CPU.
pub fn ssim_loss(x: &Tensor, y: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op2(&y.contiguous()?, SsimForward)
}

/// The old name of [`ssim_loss`] (the kernels are named for what they compute; the unfused
/// version is `_composed` where one exists).
#[deprecated(since = "0.2.0", note = "renamed to `ssim_loss`")]
pub fn ssim_loss_fused(x: &Tensor, y: &Tensor) -> candle_core::Result<Tensor> {
    ssim_loss(x, y)
}

struct SsimForward;
struct SsimBackward;

/// Reflection index for padding 1 along an axis of length `n` (padded index `i`).
#[inline]
fn refl(i: usize, n: usize) -> usize {
    if i == 0 {
        1
    } else if i > n {
        n - 2
    } else {
        i - 1
    }
}

/// Horizontal 3-sums of one padded row for each output column, for the five moment
/// products (x, y, x^2, y^2, xy), structure-of-arrays.
struct RowSums<T> {
    s: [Vec<T>; 5],
}

impl<T: Real> RowSums<T> {
    fn new(w: usize) -> Self {
        RowSums { s: std::array::from_fn(|_| vec![T::zero(); w]) }
    }
}

/// Scratch rows reused across a band: the padded source rows and their products.
struct Scratch<T> {
    p: [Vec<T>; 5],
}

impl<T: Real> Scratch<T> {
    fn new(w: usize) -> Self {
        Scratch { p: std::array::from_fn(|_| vec![T::zero(); w + 2]) }
    }

    /// Fills `out` with the horizontal window sums of padded row `pr`.
    #[inline(always)]
    fn row_sums(&mut self, x: &[T], y: &[T], pr: usize, h: usize, w: usize, out: &mut RowSums<T>) {
        let r = refl(pr, h);
        row_sums(&x[r * w..][..w], &y[r * w..][..w], &mut self.p, &mut out.s);
    }
}

/// The padded rows of `xr`, `yr` and their products into `p`, then their horizontal
/// 3-sums into `sums`.
#[inline(always)]
fn row_sums<T: Real>(xr: &[T], yr: &[T], p: &mut [Vec<T>; 5], sums: &mut [Vec<T>; 5]) {
    let w = xr.len();
    let [px, py, pxx, pyy, pxy] = p;
    // The interior is a straight copy; the two padded columns reflect.
    px[1..=w].copy_from_slice(xr);
    py[1..=w].copy_from_slice(yr);
    (px[0], py[0], px[w + 1], py[w + 1]) = (xr[1], yr[1], xr[w - 2], yr[w - 2]);
    for (((xx, yy), xy), (&a, &b)) in
        pxx.iter_mut().zip(pyy.iter_mut()).zip(pxy.iter_mut()).zip(px.iter().zip(py.iter()))
    {
        *xx = a * a;
        *yy = b * b;
        *xy = a * b;
    }
    for (src, dst) in p.iter().zip(sums.iter_mut()) {
        for ((d, a), (b, c)) in dst.iter_mut().zip(&src[..w]).zip(src[1..].iter().zip(&src[2..])) {
            *d = *a + *b + *c;
        }
    }
}

/// The moments of output column `j` from the three row sums of its window.
#[inline]
fn window_moments<T: Real>(rows: [&RowSums<T>; 3], j: usize) -> [T; 5] {
    let ninth = T::from_f64(1.0 / 9.0);
    std::array::from_fn(|k| (rows[0].s[k][j] + rows[1].s[k][j] + rows[2].s[k][j]) * ninth)
}

/// SSIM and its derivatives w.r.t. the five moments at one pixel.
#[inline]
fn ssim_at<T: Real>(m: [T; 5]) -> (T, [T; 5]) {
    let [mx, my, exx, eyy, exy] = m;
    let (c1, c2, two) = (T::from_f64(SSIM_C1), T::from_f64(SSIM_C2), T::from_f64(2.0));
    let (sx, sy, sxy) = (exx - mx * mx, eyy - my * my, exy - mx * my);
    let (n1, n2) = (two * mx * my + c1, two * sxy + c2);
    let (d1, d2) = (mx * mx + my * my + c1, sx + sy + c2);
    // One division: 1/d1 = d2 inv and 1/d2 = d1 inv with inv = 1/(d1 d2).
    let inv = T::one() / (d1 * d2);
    let s = n1 * n2 * inv;
    let (ds_dn1, ds_dn2) = (n2 * inv, n1 * inv);
    let (ds_dd1, ds_dd2) = (-s * d2 * inv, -s * d1 * inv);
    let d_mx = two * (ds_dn1 * my + ds_dd1 * mx - ds_dn2 * my - ds_dd2 * mx);
    let d_my = two * (ds_dn1 * mx + ds_dd1 * my - ds_dn2 * mx - ds_dd2 * my);
    (s, [d_mx, d_my, ds_dd2, ds_dd2, two * ds_dn2])
}

fn loss_of<T: Real>(s: T) -> T {
    let half = T::from_f64(0.5);
    clamp((T::one() - s) * half, T::zero(), T::one())
}

/// The SSIM loss of one output row from the row sums of its window.
#[inline(always)]
fn loss_row<T: Real>(win: [&RowSums<T>; 3], out: &mut [T]) {
    for (j, o) in out.iter_mut().enumerate() {
        *o = loss_of(ssim_at(window_moments(win, j)).0);
    }
}

/// Forward of output rows `r0..r0 + rows` of one plane pair: hands each output row's loss
/// to `emit(row within the band, losses)` (written out by the SSIM op, blended with the
/// L1 term and summed over channels by the photometric error).
#[inline(always)]
fn forward_band_impl<T: Real>(
    x: &[T],
    y: &[T],
    h: usize,
    w: usize,
    band: (usize, usize),
    emit: &mut dyn FnMut(usize, &[T]),
) {
    let (r0, rows) = band;
    let mut scratch = Scratch::new(w);
    let mut ring = [RowSums::new(w), RowSums::new(w), RowSums::new(w)];
    let mut loss = vec![T::zero(); w];
    for pr in r0..r0 + rows + 2 {
        scratch.row_sums(x, y, pr, h, w, &mut ring[pr % 3]);
        if pr < r0 + 2 {
            continue;
        }
        let i = pr - 2;
        loss_row([&ring[i % 3], &ring[(i + 1) % 3], &ring[(i + 2) % 3]], &mut loss);
        emit(i - r0, &loss);
    }
}

simd_dispatch!(
    pub(crate) fn forward_band<T>(x: &[T], y: &[T], h: usize, w: usize, band: (usize, usize), emit: &mut dyn FnMut(usize, &[T]))
        => forward_band_impl
);

/// The gradients of one output row's loss w.r.t. the five window means of each pixel,
/// scaled by the upstream gradient `g_row` and the window's 1/9, into `gm`.
#[inline(always)]
fn moment_grads<T: Real>(win: [&RowSums<T>; 3], g_row: &[T], gm: &mut [Vec<T>; 5]) {
    let (half, ninth) = (T::from_f64(0.5), T::from_f64(1.0 / 9.0));
    let [g0, g1, g2, g3, g4] = gm;
    for (j, &g) in g_row.iter().enumerate() {
        let (s, d) = ssim_at(window_moments(win, j));
        let l = (T::one() - s) * half;
        // clamp's gradient passes on the closed interval, as PyTorch's.
        let k = if l >= T::zero() && l <= T::one() { -half * g * ninth } else { T::zero() };
        (g0[j], g1[j], g2[j], g3[j], g4[j]) = (d[0] * k, d[1] * k, d[2] * k, d[3] * k, d[4] * k);
    }
}

/// Backward for the padded rows `p0..p1` of one plane pair: accumulates their gradient,
/// folded through the reflection, into `gx`, `gy`, which hold source rows `s0..`.
/// `g_row(i, row)` fills `row` with the upstream gradient of the loss's output row `i`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn backward_band_impl<T: Real>(
    x: &[T],
    y: &[T],
    g_row_of: &dyn Fn(usize, &mut [T]),
    h: usize,
    w: usize,
    rows: (usize, usize, usize),
    gx: &mut [T],
    gy: &mut [T],
) {
    let (p0, p1, s0) = rows;
    let two = T::from_f64(2.0);
    let mut scratch = Scratch::new(w);
    let mut sums = [RowSums::new(w), RowSums::new(w), RowSums::new(w)];
    let mut sums_upto = None::<usize>; // last padded row whose sums are in `sums`
    // Horizontal adjoint of the moment gradients of output row i, for padded columns.
    let mut hrows: [[Vec<T>; 5]; 3] = std::array::from_fn(|_| std::array::from_fn(|_| vec![T::zero(); w + 2]));
    let mut gm: [Vec<T>; 5] = std::array::from_fn(|_| vec![T::zero(); w]);
    let mut g_row = vec![T::zero(); w];
    let mut done = None::<usize>; // last output row whose `hrows` entry is ready
    let mut acc: [Vec<T>; 5] = std::array::from_fn(|_| vec![T::zero(); w + 2]);
    for p in p0..p1 {
        // Make output rows up to min(p, h - 1) available.
        let need = p.min(h - 1);
        let first = match done {
            Some(d) => d + 1,
            None => p.saturating_sub(2),
        };
        for i in first..=need {
            for pr in sums_upto.map_or(i, |u| (u + 1).max(i))..=i + 2 {
                scratch.row_sums(x, y, pr, h, w, &mut sums[pr % 3]);
                sums_upto = Some(pr);
            }
            let win = [&sums[i % 3], &sums[(i + 1) % 3], &sums[(i + 2) % 3]];
            g_row_of(i, &mut g_row);
            moment_grads(win, &g_row, &mut gm);
            // Horizontal adjoint of the window: padded column pj collects columns
            // pj - 2 ..= pj of the output row.
            let hr = &mut hrows[i % 3];
            for q in 0..5 {
                let (src, dst) = (&gm[q], &mut hr[q]);
                dst.fill(T::zero());
                for off in 0..3 {
                    for (d, v) in dst[off..off + w].iter_mut().zip(src.iter()) {
                        *d += *v;
                    }
                }
            }
            done = Some(i);
        }
        // Padded row p collects output rows p - 2 ..= p.
        let (lo, hi) = (p.saturating_sub(2), p.min(h - 1));
        for q in 0..5 {
            acc[q].copy_from_slice(&hrows[lo % 3][q]);
            for i in lo + 1..=hi {
                for (a, v) in acc[q].iter_mut().zip(&hrows[i % 3][q]) {
                    *a += *v;
                }
            }
        }
        let r = refl(p, h);
        let (xr, yr) = (&x[r * w..][..w], &y[r * w..][..w]);
        let (gxr, gyr) = (&mut gx[(r - s0) * w..][..w], &mut gy[(r - s0) * w..][..w]);
        #[allow(clippy::needless_range_loop)] // pj indexes five accumulators and maps to c
        for pj in 0..w + 2 {
            let c = refl(pj, w);
            let (a, b) = (xr[c], yr[c]);
            // d mx/dx = 1, d exx/dx = 2x, d exy/dx = y (and symmetrically for y).
            gxr[c] += acc[0][pj] + two * a * acc[2][pj] + b * acc[4][pj];
            gyr[c] += acc[1][pj] + two * b * acc[3][pj] + a * acc[4][pj];
        }
    }
}

simd_dispatch!(
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn backward_band<T>(
        x: &[T],
        y: &[T],
        g_row_of: &dyn Fn(usize, &mut [T]),
        h: usize,
        w: usize,
        rows: (usize, usize, usize),
        gx: &mut [T],
        gy: &mut [T],
    ) => backward_band_impl
);

/// Splits `rows` into about `parts` bands; each is `(start, end)`.
pub(crate) fn bands(rows: usize, parts: usize) -> Vec<(usize, usize)> {
    let parts = parts.clamp(1, rows.max(1));
    let step = rows.div_ceil(parts);
    (0..rows).step_by(step.max(1)).map(|a| (a, (a + step).min(rows))).collect()
}

/// Bands of padded rows for the backward, as `(p0, p1, s0, s1)`: padded rows `p0..p1`
/// fold into source rows `s0..s1`, disjoint across bands (padded rows 0..=2 share the
/// first band, h-1..=h+1 the last, because reflection folds them onto the same rows).
pub(crate) fn backward_bands(h: usize, parts: usize) -> Vec<(usize, usize, usize, usize)> {
    let hp = h + 2;
    let mut cuts: Vec<usize> = bands(hp, parts).iter().map(|b| b.0).filter(|c| (3..h).contains(c)).collect();
    cuts.dedup();
    let mut edges = vec![0];
    edges.extend(cuts);
    edges.push(hp);
    edges
        .windows(2)
        .map(|e| {
            let (p0, p1) = (e[0], e[1]);
            let s0 = if p0 == 0 { 0 } else { p0 - 1 };
            let s1 = if p1 == hp { h } else { p1 - 1 };
            (p0, p1, s0, s1)
        })
        .collect()
}

/// The backward of one plane pair, its bands (`plan`, from [`backward_bands`]) in
/// parallel: each band writes its own disjoint rows of `gx`, `gy`.
pub(crate) fn backward_plane<T: Real>(
    x: &[T],
    y: &[T],
    g_row_of: &(dyn Fn(usize, &mut [T]) + Sync),
    (h, w): (usize, usize),
    plan: &[(usize, usize, usize, usize)],
    gx: &mut [T],
    gy: &mut [T],
) {
    let mut tasks = Vec::with_capacity(plan.len());
    let (mut rest_x, mut rest_y) = (gx, gy);
    for &(p0, p1, s0, s1) in plan {
        let (bx, tx) = rest_x.split_at_mut((s1 - s0) * w);
        let (by, ty) = rest_y.split_at_mut((s1 - s0) * w);
        tasks.push((p0, p1, s0, bx, by));
        (rest_x, rest_y) = (tx, ty);
    }
    tasks.into_par_iter().for_each(|(p0, p1, s0, bx, by)| backward_band(x, y, g_row_of, h, w, (p0, p1, s0), bx, by));
}

/// The backward of a two-image loss op whose backward op packs `[grad_x; grad_y]` as
/// `[2, ...]`: each gradient where its input is tracked.
pub(crate) fn pair_grads(
    x: &Tensor,
    y: &Tensor,
    grad: &Tensor,
    bwd: &impl CustomOp3,
) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
    if !x.track_op() && !y.track_op() {
        return Ok((None, None));
    }
    let both = x.apply_op3_no_bwd(y, grad, bwd)?;
    let gx = x.track_op().then(|| both.get(0)).transpose()?;
    let gy = y.track_op().then(|| both.get(1)).transpose()?;
    Ok((gx, gy))
}

/// Bands per plane so that all threads are busy when there are few planes.
pub(crate) fn parts_per_plane(planes: usize, rows: usize) -> usize {
    (4 * threads()).div_ceil(planes).clamp(1, (rows / 8).max(1))
}

/// `(B, C, H, W)` of a pair of image layouts, which must agree (H, W >= 2).
pub(crate) fn pair_dims(l1: &Layout, l2: &Layout, op: &str) -> candle_core::Result<(usize, usize, usize, usize)> {
    let (_, h, w) = plane_dims(l1, op)?;
    if l1.dims() != l2.dims() {
        bail!("{op}: shapes differ {:?} {:?}", l1.dims(), l2.dims())
    }
    Ok((l1.dims()[0], l1.dims()[1], h, w))
}

pub(crate) fn plane_dims(l: &Layout, op: &str) -> candle_core::Result<(usize, usize, usize)> {
    match l.dims() {
        &[b, c, h, w] if h >= 2 && w >= 2 => Ok((b * c, h, w)),
        d => bail!("{op}: expected [B,C,H,W] with H, W >= 2, got {d:?}"),
    }
}

impl CustomOp2 for SsimForward {
    fn name(&self) -> &'static str {
        "ssim-loss"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (_, _, h, w) = pair_dims(l1, l2, self.name())?;
        with_real!(s1, self.name(), |T| {
            let x = slice::<T>(s1, l1, self.name())?;
            let y = slice::<T>(s2, l2, self.name())?;
            let mut out = zeroed::<T>(x.len());
            let band = bands(h, parts_per_plane(x.len() / (h * w), h))[0].1;
            out.par_chunks_mut(h * w).zip(x.par_chunks(h * w).zip(y.par_chunks(h * w))).for_each(|(o, (xp, yp))| {
                o.par_chunks_mut(band * w).enumerate().for_each(|(k, ob)| {
                    forward_band(xp, yp, h, w, (k * band, ob.len() / w), &mut |i, l| {
                        ob[i * w..][..w].copy_from_slice(l)
                    })
                });
            });
            Ok((T::to_cpu_storage_owned(out), l1.shape().clone()))
        })
    }

    fn bwd(
        &self,
        x: &Tensor,
        y: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        pair_grads(x, y, grad, &SsimBackward)
    }
}

impl CustomOp3 for SsimBackward {
    fn name(&self) -> &'static str {
        "ssim-loss-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (_, h, w) = plane_dims(l1, self.name())?;
        with_real!(s1, self.name(), |T| {
            let x = slice::<T>(s1, l1, self.name())?;
            let y = slice::<T>(s2, l2, self.name())?;
            let g = View4::<T>::new(s3, l3, [l1.dims()[0], l1.dims()[1], h, w], self.name())?;
            // Output packs [grad_x; grad_y] as [2, B, C, H, W].
            let mut out = zeroed::<T>(2 * x.len());
            let (gx, gy) = out.split_at_mut(x.len());
            let channels = l1.dims()[1];
            let plan = backward_bands(h, parts_per_plane(x.len() / (h * w), h));
            gx.par_chunks_mut(h * w).zip(gy.par_chunks_mut(h * w)).enumerate().for_each(|(p, (gxp, gyp))| {
                let r = p * h * w..(p + 1) * h * w;
                let (xp, yp) = (&x[r.clone()], &y[r]);
                let (bi, ci) = (p / channels, p % channels);
                backward_plane(xp, yp, &|i, row| g.row_into(bi, ci, i, row), (h, w), &plan, gxp, gyp);
            });
            let mut dims = vec![2];
            dims.extend_from_slice(l1.dims());
            Ok((T::to_cpu_storage_owned(out), Shape::from(dims)))
        })
    }
}
