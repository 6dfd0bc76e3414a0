//! The fused per-pixel photometric error of Monodepth2 (the paper's `pe`):
//! `alpha mean_c(ssim_loss(p, t)) + (1 - alpha) mean_c |p - t|` -> `[B,1,H,W]`.
//!
//! Built from candle's ops (`allday-photometric::photometric_error_composed`) it is a
//! dozen full-size tensors — the SSIM map, a difference, its absolute value, two channel
//! means, two scalings and a sum — and as many backward nodes, each allocated, zeroed and
//! added into by candle's autograd; it is evaluated for every source and scale of every
//! step. Here one pass per row band streams the SSIM moments of each channel (the kernels
//! of [`crate::ssim`]) and sums both terms straight into the output; the backward
//! recomputes the moments, as the SSIM op's does, and adds the L1 term's gradient in the
//! same task. The gradient of `|p - t|` at a tie is 0, as PyTorch's (candle's `abs`
//! takes +1 there).

use crate::cpu::{View4, simd_dispatch, slice, with_real, zeroed};
use crate::real::Real;
use crate::ssim::{backward_bands, backward_plane, bands, forward_band, pair_dims, pair_grads, parts_per_plane};
use candle_core::WithDType;
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Tensor};
use rayon::prelude::*;

/// The photometric error of `pred` and `target` (both `[B,C,H,W]`, H, W >= 2) with the
/// fused CPU kernel, differentiable w.r.t. both. Arguments must be validated (same shape
/// and dtype, `alpha` in [0, 1]) and on the CPU.
pub fn photometric_error(pred: &Tensor, target: &Tensor, alpha: f64) -> candle_core::Result<Tensor> {
    pred.contiguous()?.apply_op2(&target.contiguous()?, PhotometricForward { alpha })
}

/// The old name of [`photometric_error`] (the kernels are named for what they compute; the unfused
/// version is `_composed` where one exists).
#[deprecated(since = "0.2.0", note = "renamed to `photometric_error`")]
pub fn photometric_error_fused(pred: &Tensor, target: &Tensor, alpha: f64) -> candle_core::Result<Tensor> {
    photometric_error(pred, target, alpha)
}

struct PhotometricForward {
    alpha: f64,
}

struct PhotometricBackward {
    alpha: f64,
}

/// The per-channel weights of the two terms: `(alpha / C, (1 - alpha) / C)`.
fn weights<T: Real>(alpha: f64, channels: usize) -> (T, T) {
    let c = channels.max(1) as f64;
    (T::from_f64(alpha / c), T::from_f64((1.0 - alpha) / c))
}

/// `out += ws ssim_loss + wl |x - y|` along one row.
#[inline(always)]
fn blend_row_impl<T: Real>(out: &mut [T], loss: &[T], x: &[T], y: &[T], ws: T, wl: T) {
    for (((o, &l), &a), &b) in out.iter_mut().zip(loss).zip(x).zip(y) {
        *o = *o + ws * l + wl * (a - b).abs();
    }
}

simd_dispatch!(fn blend_row<T>(out: &mut [T], loss: &[T], x: &[T], y: &[T], ws: T, wl: T) => blend_row_impl);

/// The derivative of `|d|`, 0 at a tie.
#[inline]
fn sign<T: Real>(d: T) -> T {
    if d > T::zero() {
        T::one()
    } else if d < T::zero() {
        -T::one()
    } else {
        T::zero()
    }
}

impl CustomOp2 for PhotometricForward {
    fn name(&self) -> &'static str {
        "photometric-error"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, c, h, w) = pair_dims(l1, l2, self.name())?;
        with_real!(s1, self.name(), |T| {
            let x = slice::<T>(s1, l1, self.name())?;
            let y = slice::<T>(s2, l2, self.name())?;
            let (ws, wl) = weights::<T>(self.alpha, c);
            let mut out = zeroed::<T>(b * h * w);
            let band = bands(h, parts_per_plane(b, h))[0].1;
            let item = c * h * w;
            out.par_chunks_mut(h * w).zip(x.par_chunks(item).zip(y.par_chunks(item))).for_each(|(o, (xi, yi))| {
                o.par_chunks_mut(band * w).enumerate().for_each(|(k, ob)| {
                    let (r0, rows) = (k * band, ob.len() / w);
                    for (xp, yp) in xi.chunks(h * w).zip(yi.chunks(h * w)) {
                        forward_band(xp, yp, h, w, (r0, rows), &mut |i, loss| {
                            blend_row(
                                &mut ob[i * w..][..w],
                                loss,
                                &xp[(r0 + i) * w..][..w],
                                &yp[(r0 + i) * w..][..w],
                                ws,
                                wl,
                            )
                        });
                    }
                });
            });
            Ok((T::to_cpu_storage_owned(out), Shape::from((b, 1, h, w))))
        })
    }

    fn bwd(
        &self,
        x: &Tensor,
        y: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        pair_grads(x, y, grad, &PhotometricBackward { alpha: self.alpha })
    }
}

impl CustomOp3 for PhotometricBackward {
    fn name(&self) -> &'static str {
        "photometric-error-bwd"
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
        let (b, c, h, w) = pair_dims(l1, l2, self.name())?;
        with_real!(s1, self.name(), |T| {
            let x = slice::<T>(s1, l1, self.name())?;
            let y = slice::<T>(s2, l2, self.name())?;
            let g = View4::<T>::new(s3, l3, [b, 1, h, w], self.name())?;
            let (ws, wl) = weights::<T>(self.alpha, c);
            // Output packs [grad_pred; grad_target] as [2, B, C, H, W].
            let mut out = zeroed::<T>(2 * x.len());
            let (gx, gy) = out.split_at_mut(x.len());
            let plan = backward_bands(h, parts_per_plane(b * c, h));
            gx.par_chunks_mut(h * w).zip(gy.par_chunks_mut(h * w)).enumerate().for_each(|(p, (gxp, gyp))| {
                let r = p * h * w..(p + 1) * h * w;
                let (xp, yp) = (&x[r.clone()], &y[r]);
                let bi = p / c;
                // The SSIM term: every channel's map gets `alpha / C` of the upstream gradient.
                let ssim_g = |i: usize, row: &mut [T]| {
                    g.row_into(bi, 0, i, row);
                    row.iter_mut().for_each(|v| *v *= ws);
                };
                backward_plane(xp, yp, &ssim_g, (h, w), &plan, gxp, gyp);
                // The L1 term.
                let mut g_row = vec![<T as num_traits::Zero>::zero(); w];
                for i in 0..h {
                    g.row_into(bi, 0, i, &mut g_row);
                    let at = i * w..(i + 1) * w;
                    let rows = gxp[at.clone()].iter_mut().zip(&mut gyp[at.clone()]).zip(&xp[at.clone()]).zip(&yp[at]);
                    for ((((dx, dy), &a), &t), &gv) in rows.zip(&g_row) {
                        let d = wl * gv * sign(a - t);
                        *dx += d;
                        *dy -= d;
                    }
                }
            });
            let mut dims = vec![2];
            dims.extend_from_slice(l1.dims());
            Ok((T::to_cpu_storage_owned(out), Shape::from(dims)))
        })
    }
}
