//! The fused bilinear sampler (`grid_sample` in pixel units, `align_corners = true`).
//!
//! `allday-geometry::bilinear_sample` validates its arguments and calls [`sample_fused`]
//! on CPU; its composed reference path lives beside it there.

use crate::cpu::{slice, threads, with_real};
use crate::real::{Real, clamp};
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Tensor, bail};
use candle_core::WithDType;
use num_traits::{One, Zero};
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

/// The four taps of one bilinear sample: flat plane offsets (or `None` outside) and
/// weights, plus the factors that pass the coordinate gradient (0 where clamped).
struct Taps<T> {
    idx: [Option<usize>; 4],
    fx: T,
    fy: T,
    pass_x: T,
    pass_y: T,
}

#[inline]
fn taps<T: Real>(x: T, y: T, h: usize, w: usize, padding: Padding) -> Taps<T> {
    let (wm1, hm1) = (T::from_f64((w - 1) as f64), T::from_f64((h - 1) as f64));
    let (x, y, pass_x, pass_y) = match padding {
        Padding::Zeros => (x, y, T::one(), T::one()),
        Padding::Border => {
            let pass = |v: T, hi: T| if v > T::zero() && v < hi { T::one() } else { T::zero() };
            (clamp(x, T::zero(), wm1), clamp(y, T::zero(), hm1), pass(x, wm1), pass(y, hm1))
        }
    };
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let inside = |v: T, hi: T| v >= T::zero() && v <= hi;
    let mut idx = [None; 4];
    for (k, (dx, dy)) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)].into_iter().enumerate() {
        let (cx, cy) = (x0 + T::from_f64(dx), y0 + T::from_f64(dy));
        if inside(cx, wm1) && inside(cy, hm1) {
            idx[k] = Some(cy.to_f64() as usize * w + cx.to_f64() as usize);
        }
    }
    Taps { idx, fx, fy, pass_x, pass_y }
}

impl<T: Real> Taps<T> {
    #[inline]
    fn values(&self, plane: &[T]) -> [T; 4] {
        self.idx.map(|i| i.map_or(T::zero(), |i| plane[i]))
    }
    #[inline]
    fn weights(&self) -> [T; 4] {
        let (gx, gy) = (T::one() - self.fx, T::one() - self.fy);
        [gx * gy, self.fx * gy, gx * self.fy, self.fx * self.fy]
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
pub fn sample_fused(image: &Tensor, coords: &Tensor, padding: Padding) -> candle_core::Result<Tensor> {
    image.contiguous()?.apply_op2(&coords.contiguous()?, SampleForward(padding))
}

impl CustomOp2 for SampleForward {
    fn name(&self) -> &'static str {
        "bilinear-sample"
    }

    fn cpu_fwd(&self, s_img: &CpuStorage, l_img: &Layout, s_crd: &CpuStorage, l_crd: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let d = dims(l_img, l_crd, self.name())?;
        with_real!(s_img, self.name(), |T| {
            let img = slice::<T>(s_img, l_img, self.name())?;
            let crd = slice::<T>(s_crd, l_crd, self.name())?;
            let mut out = vec![T::zero(); d.b * d.c * d.ho * d.wo];
            let band = band_rows(d.ho, d.b * d.c);
            out.par_chunks_mut(d.ho * d.wo).enumerate().for_each(|(plane, dst_p)| {
                let src = &img[plane * d.h * d.w..][..d.h * d.w];
                let crd_b = &crd[(plane / d.c) * d.ho * d.wo * 2..][..d.ho * d.wo * 2];
                dst_p.par_chunks_mut(band * d.wo).enumerate().for_each(|(k, dst)| {
                    let crd_k = &crd_b[k * band * d.wo * 2..];
                    for (o, xy) in dst.iter_mut().zip(crd_k.chunks_exact(2)) {
                        let t = taps(xy[0], xy[1], d.h, d.w, self.0);
                        let (v, wt) = (t.values(src), t.weights());
                        *o = v[0] * wt[0] + v[1] * wt[1] + v[2] * wt[2] + v[3] * wt[3];
                    }
                });
            });
            Ok((T::to_cpu_storage_owned(out), Shape::from((d.b, d.c, d.ho, d.wo))))
        })
    }

    fn bwd(&self, image: &Tensor, coords: &Tensor, _res: &Tensor, grad: &Tensor) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let g_img = if image.track_op() {
            Some(image.apply_op3_no_bwd(coords, &grad, &SampleGradImage(self.0))?)
        } else {
            None
        };
        let g_crd = if coords.track_op() {
            Some(image.apply_op3_no_bwd(coords, &grad, &SampleGradCoords(self.0))?)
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
            let g = slice::<T>(s_g, l_g, self.name())?;
            let mut out = vec![T::zero(); crd.len()];
            let band = band_rows(d.ho, d.b);
            let (plane_in, plane_out) = (d.h * d.w, d.ho * d.wo);
            out.par_chunks_mut(plane_out * 2).enumerate().for_each(|(bi, dst_b)| {
                let crd_b = &crd[bi * plane_out * 2..][..plane_out * 2];
                dst_b.par_chunks_mut(band * d.wo * 2).enumerate().for_each(|(k, dst)| {
                    let p0 = k * band * d.wo;
                    for (p, o) in dst.chunks_exact_mut(2).enumerate() {
                        let pix = p0 + p;
                        let t = taps(crd_b[2 * pix], crd_b[2 * pix + 1], d.h, d.w, self.0);
                        if t.pass_x == T::zero() && t.pass_y == T::zero() {
                            continue;
                        }
                        let (mut gx, mut gy) = (T::zero(), T::zero());
                        for ci in 0..d.c {
                            let plane = bi * d.c + ci;
                            let v = t.values(&img[plane * plane_in..][..plane_in]);
                            let go = g[plane * plane_out + pix];
                            gx += go * ((T::one() - t.fy) * (v[1] - v[0]) + t.fy * (v[3] - v[2]));
                            gy += go * ((T::one() - t.fx) * (v[2] - v[0]) + t.fx * (v[3] - v[1]));
                        }
                        o[0] = gx * t.pass_x;
                        o[1] = gy * t.pass_y;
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
            let g = slice::<T>(s_g, l_g, self.name())?;
            let (plane_in, plane_out) = (d.h * d.w, d.ho * d.wo);
            let mut out = vec![T::zero(); d.b * d.c * plane_in];
            // One task per image plane: the scatter of a plane never races with another.
            out.par_chunks_mut(plane_in).enumerate().for_each(|(plane, dst)| {
                let bi = plane / d.c;
                let crd_b = &crd[bi * plane_out * 2..][..plane_out * 2];
                let g_p = &g[plane * plane_out..][..plane_out];
                for (xy, &go) in crd_b.chunks_exact(2).zip(g_p) {
                    let t = taps(xy[0], xy[1], d.h, d.w, self.0);
                    for (i, wt) in t.idx.iter().zip(t.weights()) {
                        if let Some(i) = *i {
                            dst[i] += go * wt;
                        }
                    }
                }
            });
            Ok((T::to_cpu_storage_owned(out), l_img.shape().clone()))
        })
    }
}
