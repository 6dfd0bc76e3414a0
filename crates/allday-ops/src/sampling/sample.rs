//! The fused bilinear sampler (`grid_sample` in pixel units, `align_corners = true`).
//!
//! `allday-geometry::bilinear_sample` validates its arguments and calls [`bilinear_sample`]
//! on CPU; its composed reference path lives beside it there.

use crate::cpu::{View4, slice, threads, with_real, zeroed};
use crate::real::{Real, clamp};
use candle_core::WithDType;
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Tensor, bail};
use num_traits::{AsPrimitive, One, Zero};
use rayon::prelude::*;

/// What a sample outside the image reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Padding {
    /// Coordinates are clamped to the image (`padding_mode="border"`); the coordinate
    /// gradient is zero where the clamp is active (on or beyond the border, as PyTorch).
    Border,
    /// Taps outside the image read zero (`padding_mode="zeros"`).
    Zeros,
}

/// The four taps of one bilinear sample, in the order (x0, y0), (x0+1, y0), (x0, y0+1),
/// (x0+1, y0+1): flat plane offsets and which lie inside, the fractional position, and
/// the factors that pass the coordinate gradient (0 where the border clamp is active).
struct Taps<T> {
    idx: [usize; 4],
    inside: [bool; 4],
    fx: T,
    fy: T,
    pass_x: T,
    pass_y: T,
}

#[inline(always)]
fn taps<T: Real>(x: T, y: T, h: usize, w: usize, padding: Padding) -> Taps<T> {
    let (wm1, hm1) = (T::from_f64((w - 1) as f64), T::from_f64((h - 1) as f64));
    let two = T::from_f64(2.0);
    // Limit the coordinates (Border: into the image; Zeros: to [-2, n + 1], beyond which
    // every tap is outside), so that `floor` is `trunc(v + 2) - 2` on a non-negative
    // value: x86-64's baseline has no rounding instruction and `floor` is a libm call.
    let (x, y, pass_x, pass_y) = match padding {
        Padding::Zeros => {
            let lim = |v: T, n: usize| clamp(v, -two, T::from_f64(n as f64 + 1.0));
            (lim(x, w), lim(y, h), T::one(), T::one())
        }
        Padding::Border => {
            let pass = |v: T, hi: T| if v > T::zero() && v < hi { T::one() } else { T::zero() };
            (clamp(x, T::zero(), wm1), clamp(y, T::zero(), hm1), pass(x, wm1), pass(y, hm1))
        }
    };
    let floor = |v: T| -> isize { AsPrimitive::<usize>::as_(v + two) as isize - 2 };
    let (mut x0, mut y0) = (floor(x), floor(y));
    if padding == Padding::Border {
        // Keep x0 + 1 inside at the last column (its weight is then 1 on x0 + 1).
        x0 = x0.min(w as isize - 2).max(0);
        y0 = y0.min(h as isize - 2).max(0);
    }
    let fx = x - T::from_f64(x0 as f64);
    let fy = y - T::from_f64(y0 as f64);
    let (iw, ih) = (w as isize, h as isize);
    let in_x = [x0 >= 0 && x0 < iw, x0 >= -1 && x0 + 1 < iw];
    let in_y = [y0 >= 0 && y0 < ih, y0 >= -1 && y0 + 1 < ih];
    let (dx, dy) = (isize::from(w > 1), if h > 1 { iw } else { 0 });
    let inside = [in_x[0] && in_y[0], in_x[1] && in_y[0], in_x[0] && in_y[1], in_x[1] && in_y[1]];
    let base = y0 * iw + x0;
    let idx = [base, base + dx, base + dy, base + dy + dx].map(|i| i.max(0) as usize);
    Taps { idx, inside, fx, fy, pass_x, pass_y }
}

impl<T: Real> Taps<T> {
    #[inline(always)]
    fn values(&self, plane: &[T]) -> [T; 4] {
        std::array::from_fn(|k| if self.inside[k] { plane[self.idx[k]] } else { T::zero() })
    }
    #[inline(always)]
    fn weights(&self) -> [T; 4] {
        let (gx, gy) = (T::one() - self.fx, T::one() - self.fy);
        [gx * gy, self.fx * gy, gx * self.fy, self.fx * self.fy]
    }
}

/// Pixels per block of [`border_band`]: the taps of a block are computed in one
/// branch-free pass (which vectorises), then applied channel by channel.
const BLOCK: usize = 64;

/// Border-padding forward of a band of pixels, specialised: after the clamp every tap
/// lies inside, so there are no per-tap tests (the hot path of training). Dispatches at
/// run time to an AVX2 + FMA build of the same code where the CPU has them.
fn border_band<T: Real>(img_b: &[T], h: usize, w: usize, crd: &[T], chans: &mut [&mut [T]]) {
    #[cfg(target_arch = "x86_64")]
    if crate::CpuFeatures::detect().avx2_fma {
        // SAFETY: the CPU supports the features the function was compiled for.
        #[allow(unsafe_code)]
        unsafe {
            border_band_avx2(img_b, h, w, crd, chans)
        };
        return;
    }
    border_band_impl(img_b, h, w, crd, chans)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn border_band_avx2<T: Real>(img_b: &[T], h: usize, w: usize, crd: &[T], chans: &mut [&mut [T]]) {
    border_band_impl(img_b, h, w, crd, chans)
}

#[inline(always)]
fn border_band_impl<T: Real>(img_b: &[T], h: usize, w: usize, crd: &[T], chans: &mut [&mut [T]]) {
    let plane = h * w;
    let (wm1, hm1) = (T::from_f64((w - 1) as f64), T::from_f64((h - 1) as f64));
    let (xmax, ymax) = (w.saturating_sub(2) as u32, h.saturating_sub(2) as u32);
    let (dx, dy) = (usize::from(w > 1), if h > 1 { w } else { 0 });
    let mut idx = [0u32; BLOCK];
    let mut wts = [[T::zero(); BLOCK]; 4];
    for (blk, crd_blk) in crd.chunks(2 * BLOCK).enumerate() {
        let n = crd_blk.len() / 2;
        for (p, xy) in crd_blk.chunks_exact(2).enumerate() {
            let (x, y) = (clamp(xy[0], T::zero(), wm1), clamp(xy[1], T::zero(), hm1));
            // x, y >= 0: truncation is floor.
            let x0 = AsPrimitive::<u32>::as_(x).min(xmax);
            let y0 = AsPrimitive::<u32>::as_(y).min(ymax);
            let fx = x - T::from_f64(x0 as f64);
            let fy = y - T::from_f64(y0 as f64);
            let (gx, gy) = (T::one() - fx, T::one() - fy);
            idx[p] = y0 * w as u32 + x0;
            wts[0][p] = gx * gy;
            wts[1][p] = fx * gy;
            wts[2][p] = gx * fy;
            wts[3][p] = fx * fy;
        }
        for (ci, dst) in chans.iter_mut().enumerate() {
            let pl = &img_b[ci * plane..][..plane];
            let dst = &mut dst[blk * BLOCK..][..n];
            for (p, o) in dst.iter_mut().enumerate() {
                let i00 = idx[p] as usize;
                let i10 = i00 + dy;
                // x0 <= w - 2 and y0 <= h - 2 (or 0 on a 1-pixel axis), so the largest
                // tap, i00 + dy + dx, is at most (h - 1) w + w - 1 < plane.
                debug_assert!(i10 + dx < plane);
                // SAFETY: shown in bounds above; unchecked reads let the loop vectorise
                // with gathers.
                #[allow(unsafe_code)]
                let v = unsafe {
                    [
                        *pl.get_unchecked(i00),
                        *pl.get_unchecked(i00 + dx),
                        *pl.get_unchecked(i10),
                        *pl.get_unchecked(i10 + dx),
                    ]
                };
                *o = v[0] * wts[0][p] + v[1] * wts[1][p] + v[2] * wts[2][p] + v[3] * wts[3][p];
            }
        }
    }
}

/// Border-padding coordinate gradient of one output row, specialised and blocked as
/// [`border_band`]; zero where the clamp is active (on or beyond the border). `g_row`
/// holds the row's upstream gradient, channel after channel.
fn border_grad_coords_row<T: Real>(img_b: &[T], g_row: &[T], h: usize, w: usize, crd: &[T], dst: &mut [T]) {
    #[cfg(target_arch = "x86_64")]
    if crate::CpuFeatures::detect().avx2_fma {
        // SAFETY: the CPU supports the features the function was compiled for.
        #[allow(unsafe_code)]
        unsafe {
            border_grad_coords_row_avx2(img_b, g_row, h, w, crd, dst)
        };
        return;
    }
    border_grad_coords_row_impl(img_b, g_row, h, w, crd, dst)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn border_grad_coords_row_avx2<T: Real>(img_b: &[T], g_row: &[T], h: usize, w: usize, crd: &[T], dst: &mut [T]) {
    border_grad_coords_row_impl(img_b, g_row, h, w, crd, dst)
}

#[inline(always)]
fn border_grad_coords_row_impl<T: Real>(img_b: &[T], g_row: &[T], h: usize, w: usize, crd: &[T], dst: &mut [T]) {
    let plane = h * w;
    let c = img_b.len() / plane;
    let wo = dst.len() / 2;
    let (wm1, hm1) = (T::from_f64((w - 1) as f64), T::from_f64((h - 1) as f64));
    let (xmax, ymax) = (w.saturating_sub(2) as u32, h.saturating_sub(2) as u32);
    let (dx, dy) = (usize::from(w > 1), if h > 1 { w } else { 0 });
    let mut idx = [0u32; BLOCK];
    let (mut fxs, mut fys) = ([T::zero(); BLOCK], [T::zero(); BLOCK]);
    let (mut pxs, mut pys) = ([T::zero(); BLOCK], [T::zero(); BLOCK]);
    for (blk, (crd_blk, dst_blk)) in crd.chunks(2 * BLOCK).zip(dst.chunks_mut(2 * BLOCK)).enumerate() {
        let n = crd_blk.len() / 2;
        for (p, xy) in crd_blk.chunks_exact(2).enumerate() {
            let (xr, yr) = (xy[0], xy[1]);
            pxs[p] = if xr > T::zero() && xr < wm1 { T::one() } else { T::zero() };
            pys[p] = if yr > T::zero() && yr < hm1 { T::one() } else { T::zero() };
            let (x, y) = (clamp(xr, T::zero(), wm1), clamp(yr, T::zero(), hm1));
            let x0 = AsPrimitive::<u32>::as_(x).min(xmax);
            let y0 = AsPrimitive::<u32>::as_(y).min(ymax);
            fxs[p] = x - T::from_f64(x0 as f64);
            fys[p] = y - T::from_f64(y0 as f64);
            idx[p] = y0 * w as u32 + x0;
        }
        let (mut gxs, mut gys) = ([T::zero(); BLOCK], [T::zero(); BLOCK]);
        for ci in 0..c {
            let pl = &img_b[ci * plane..][..plane];
            let g = &g_row[ci * wo + blk * BLOCK..][..n];
            for p in 0..n {
                let i00 = idx[p] as usize;
                let i10 = i00 + dy;
                debug_assert!(i10 + dx < plane);
                // SAFETY: in bounds as in `border_band_impl`.
                #[allow(unsafe_code)]
                let (v00, v01, v10, v11) = unsafe {
                    (
                        *pl.get_unchecked(i00),
                        *pl.get_unchecked(i00 + dx),
                        *pl.get_unchecked(i10),
                        *pl.get_unchecked(i10 + dx),
                    )
                };
                let (fx, fy) = (fxs[p], fys[p]);
                gxs[p] += g[p] * ((T::one() - fy) * (v01 - v00) + fy * (v11 - v10));
                gys[p] += g[p] * ((T::one() - fx) * (v10 - v00) + fx * (v11 - v01));
            }
        }
        for (p, o) in dst_blk.chunks_exact_mut(2).enumerate() {
            o[0] = gxs[p] * pxs[p];
            o[1] = gys[p] * pys[p];
        }
    }
}

/// Rows per parallel task so that there are several tasks per thread.
fn band_rows(rows: usize, planes: usize) -> usize {
    let bands_per_plane = (8 * threads()).div_ceil(planes).max(1);
    rows.div_ceil(bands_per_plane).max(1)
}

struct Dims {
    b: usize,
    c: usize,
    h: usize,
    w: usize,
    ho: usize,
    wo: usize,
}

fn dims(l_img: &Layout, l_crd: &Layout, op: &str) -> candle_core::Result<Dims> {
    match (l_img.dims(), l_crd.dims()) {
        (&[b, c, h, w], &[b2, ho, wo, 2]) if b == b2 => Ok(Dims { b, c, h, w, ho, wo }),
        (a, b) => bail!("{op}: bad shapes image {a:?} coords {b:?}"),
    }
}

struct SampleForward(Padding);
struct SampleGradCoords(Padding);
struct SampleGradImage(Padding);

/// Samples `image` `[B,C,H,W]` at `coords` `[B,Ho,Wo,2]` (pixels, x first) with the fused
/// CPU kernel; differentiable w.r.t. both. Arguments must already be validated, contiguous
/// and on the CPU.
pub fn bilinear_sample(image: &Tensor, coords: &Tensor, padding: Padding) -> candle_core::Result<Tensor> {
    image.contiguous()?.apply_op2(&coords.contiguous()?, SampleForward(padding))
}

/// The old name of [`bilinear_sample`] (the kernels are named for what they compute; the unfused
/// version is `_composed` where one exists).
#[deprecated(since = "0.2.0", note = "renamed to `bilinear_sample`")]
pub fn sample_fused(image: &Tensor, coords: &Tensor, padding: Padding) -> candle_core::Result<Tensor> {
    bilinear_sample(image, coords, padding)
}

impl CustomOp2 for SampleForward {
    fn name(&self) -> &'static str {
        "bilinear-sample"
    }

    fn cpu_fwd(
        &self,
        s_img: &CpuStorage,
        l_img: &Layout,
        s_crd: &CpuStorage,
        l_crd: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let d = dims(l_img, l_crd, self.name())?;
        with_real!(s_img, self.name(), |T| {
            let img = slice::<T>(s_img, l_img, self.name())?;
            let crd = slice::<T>(s_crd, l_crd, self.name())?;
            let mut out = zeroed::<T>(d.b * d.c * d.ho * d.wo);
            let band = band_rows(d.ho, d.b);
            let (plane_in, plane_out) = (d.h * d.w, d.ho * d.wo);
            // Tasks are (batch item, band of rows); each computes the taps of its pixels
            // once and writes that band of every channel plane.
            let mut tasks: Vec<(usize, usize, Vec<&mut [T]>)> = Vec::new();
            for (bi, out_b) in out.chunks_mut(d.c * plane_out).enumerate() {
                let mut per_band: Vec<Vec<&mut [T]>> = Vec::new();
                for plane in out_b.chunks_mut(plane_out) {
                    for (k, chunk) in plane.chunks_mut(band * d.wo).enumerate() {
                        if per_band.len() <= k {
                            per_band.push(Vec::with_capacity(d.c));
                        }
                        per_band[k].push(chunk);
                    }
                }
                tasks.extend(per_band.into_iter().enumerate().map(|(k, chans)| (bi, k * band * d.wo, chans)));
            }
            tasks.into_par_iter().for_each(|(bi, p0, mut chans)| {
                let img_b = &img[bi * d.c * plane_in..][..d.c * plane_in];
                let crd_b = &crd[(bi * plane_out + p0) * 2..];
                let n = chans[0].len();
                match self.0 {
                    Padding::Border => border_band(img_b, d.h, d.w, &crd_b[..2 * n], &mut chans),
                    Padding::Zeros => {
                        for (p, xy) in crd_b[..2 * n].chunks_exact(2).enumerate() {
                            let t = taps(xy[0], xy[1], d.h, d.w, self.0);
                            let wt = t.weights();
                            for (ci, dst) in chans.iter_mut().enumerate() {
                                let v = t.values(&img_b[ci * plane_in..][..plane_in]);
                                dst[p] = v[0] * wt[0] + v[1] * wt[1] + v[2] * wt[2] + v[3] * wt[3];
                            }
                        }
                    }
                }
            });
            Ok((T::to_cpu_storage_owned(out), Shape::from((d.b, d.c, d.ho, d.wo))))
        })
    }

    fn bwd(
        &self,
        image: &Tensor,
        coords: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let g_img =
            if image.track_op() { Some(image.apply_op3_no_bwd(coords, grad, &SampleGradImage(self.0))?) } else { None };
        let g_crd = if coords.track_op() {
            Some(image.apply_op3_no_bwd(coords, grad, &SampleGradCoords(self.0))?)
        } else {
            None
        };
        Ok((g_img, g_crd))
    }
}

impl CustomOp3 for SampleGradCoords {
    fn name(&self) -> &'static str {
        "bilinear-sample-grad-coords"
    }

    fn cpu_fwd(
        &self,
        s_img: &CpuStorage,
        l_img: &Layout,
        s_crd: &CpuStorage,
        l_crd: &Layout,
        s_g: &CpuStorage,
        l_g: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let d = dims(l_img, l_crd, self.name())?;
        with_real!(s_img, self.name(), |T| {
            let img = slice::<T>(s_img, l_img, self.name())?;
            let crd = slice::<T>(s_crd, l_crd, self.name())?;
            let g = View4::<T>::new(s_g, l_g, [d.b, d.c, d.ho, d.wo], self.name())?;
            let mut out = zeroed::<T>(crd.len());
            let band = band_rows(d.ho, d.b);
            let (plane_in, plane_out) = (d.h * d.w, d.ho * d.wo);
            out.par_chunks_mut(plane_out * 2).enumerate().for_each(|(bi, dst_b)| {
                let crd_b = &crd[bi * plane_out * 2..][..plane_out * 2];
                let img_b = &img[bi * d.c * plane_in..][..d.c * plane_in];
                dst_b.par_chunks_mut(band * d.wo * 2).enumerate().for_each(|(k, dst)| {
                    // The upstream gradient of one output row, all channels.
                    let mut g_row = vec![T::zero(); d.c * d.wo];
                    for (r, dst_r) in dst.chunks_mut(d.wo * 2).enumerate() {
                        let row = k * band + r;
                        for ci in 0..d.c {
                            g.row_into(bi, ci, row, &mut g_row[ci * d.wo..][..d.wo]);
                        }
                        let crd_r = &crd_b[row * d.wo * 2..][..d.wo * 2];
                        if self.0 == Padding::Border {
                            border_grad_coords_row(img_b, &g_row, d.h, d.w, crd_r, dst_r);
                            continue;
                        }
                        for (p, (o, xy)) in dst_r.chunks_exact_mut(2).zip(crd_r.chunks_exact(2)).enumerate() {
                            let t = taps(xy[0], xy[1], d.h, d.w, self.0);
                            let (mut gx, mut gy) = (T::zero(), T::zero());
                            for ci in 0..d.c {
                                let v = t.values(&img_b[ci * plane_in..][..plane_in]);
                                let go = g_row[ci * d.wo + p];
                                gx += go * ((T::one() - t.fy) * (v[1] - v[0]) + t.fy * (v[3] - v[2]));
                                gy += go * ((T::one() - t.fx) * (v[2] - v[0]) + t.fx * (v[3] - v[1]));
                            }
                            o[0] = gx * t.pass_x;
                            o[1] = gy * t.pass_y;
                        }
                    }
                });
            });
            Ok((T::to_cpu_storage_owned(out), l_crd.shape().clone()))
        })
    }
}

impl CustomOp3 for SampleGradImage {
    fn name(&self) -> &'static str {
        "bilinear-sample-grad-image"
    }

    fn cpu_fwd(
        &self,
        s_img: &CpuStorage,
        l_img: &Layout,
        s_crd: &CpuStorage,
        l_crd: &Layout,
        s_g: &CpuStorage,
        l_g: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let d = dims(l_img, l_crd, self.name())?;
        with_real!(s_img, self.name(), |T| {
            let crd = slice::<T>(s_crd, l_crd, self.name())?;
            let g = View4::<T>::new(s_g, l_g, [d.b, d.c, d.ho, d.wo], self.name())?;
            let (plane_in, plane_out) = (d.h * d.w, d.ho * d.wo);
            let mut out = zeroed::<T>(d.b * d.c * plane_in);
            // One task per image plane: the scatter of a plane never races with another.
            out.par_chunks_mut(plane_in).enumerate().for_each(|(plane, dst)| {
                let (bi, ci) = (plane / d.c, plane % d.c);
                let crd_b = &crd[bi * plane_out * 2..][..plane_out * 2];
                let mut g_row = vec![T::zero(); d.wo];
                for (row, crd_r) in crd_b.chunks_exact(d.wo * 2).enumerate() {
                    g.row_into(bi, ci, row, &mut g_row);
                    for (xy, &go) in crd_r.chunks_exact(2).zip(&g_row) {
                        let t = taps(xy[0], xy[1], d.h, d.w, self.0);
                        for ((&i, &inside), wt) in t.idx.iter().zip(&t.inside).zip(t.weights()) {
                            if inside {
                                dst[i] += go * wt;
                            }
                        }
                    }
                }
            });
            Ok((T::to_cpu_storage_owned(out), l_img.shape().clone()))
        })
    }
}

#[cfg(test)]
mod tests {
    //! The portable and AVX2 builds of the border kernels compute the same values (the
    //! property tests of `allday-geometry` exercise whichever this CPU dispatches to).
    use super::*;

    fn inputs() -> (Vec<f32>, Vec<f32>) {
        let (h, w) = (7usize, 9usize);
        let img: Vec<f32> = (0..3 * h * w).map(|i| ((i * 37) % 101) as f32 / 101.0).collect();
        let crd: Vec<f32> = (0..2 * 150).map(|i| ((i * 53) % 113) as f32 / 10.0 - 1.3).collect();
        (img, crd)
    }

    #[test]
    fn border_forward_builds_agree() {
        let (img, crd) = inputs();
        let run = |avx: bool| {
            let mut planes = vec![vec![0f32; 150]; 3];
            let mut chans: Vec<&mut [f32]> = planes.iter_mut().map(|p| p.as_mut_slice()).collect();
            if avx {
                border_band(&img, 7, 9, &crd, &mut chans);
            } else {
                border_band_impl(&img, 7, 9, &crd, &mut chans);
            }
            planes
        };
        assert_eq!(run(true), run(false));
    }

    #[test]
    fn border_grad_builds_agree() {
        let (img, crd) = inputs();
        let g: Vec<f32> = (0..3 * 150).map(|i| (i % 7) as f32 - 3.0).collect();
        let mut a = vec![0f32; 300];
        let mut b = vec![0f32; 300];
        border_grad_coords_row(&img, &g, 7, 9, &crd, &mut a);
        border_grad_coords_row_impl(&img, &g, 7, 9, &crd, &mut b);
        assert_eq!(a, b);
    }
}
