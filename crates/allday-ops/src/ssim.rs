//! The fused SSIM loss kernel (Monodepth2's: reflection pad 1, 3x3 mean, C1 = 0.01^2,
//! C2 = 0.03^2, output `clamp((1 - SSIM) / 2, 0, 1)` per channel) with its hand-derived
//! backward.
//!
//! `allday-photometric::ssim_loss` validates its arguments and calls [`ssim_loss_fused`]
//! on CPU; the composed reference path lives beside it there.
//!
//! With the five window moments `mx, my, exx, eyy, exy` (3x3 means of x, y, x^2, y^2, xy
//! over the reflection-padded planes), `sx = exx - mx^2`, `sy = eyy - my^2`,
//! `sxy = exy - mx my`, SSIM = `n1 n2 / (d1 d2)` with `n1 = 2 mx my + C1`,
//! `n2 = 2 sxy + C2`, `d1 = mx^2 + my^2 + C1`, `d2 = sx + sy + C2`. The backward takes
//! the derivative of SSIM w.r.t. each moment, spreads it back over the 3x3 windows
//! (the adjoint of the mean) and folds the padding back (the adjoint of the reflection).

use crate::cpu::{slice, with_real};
use crate::real::{Real, clamp};
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Tensor, bail};
use candle_core::WithDType;
use num_traits::Zero;
use rayon::prelude::*;

/// SSIM's stabilising constant for the means, `0.01^2`.
pub const SSIM_C1: f64 = 0.01 * 0.01;
/// SSIM's stabilising constant for the variances, `0.03^2`.
pub const SSIM_C2: f64 = 0.03 * 0.03;

/// Per-pixel SSIM loss of `x` and `y` (both `[B,C,H,W]`, H, W >= 2) with the fused CPU
/// kernel; differentiable w.r.t. both. Arguments must be validated and on the CPU.
pub fn ssim_loss_fused(x: &Tensor, y: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op2(&y.contiguous()?, SsimForward)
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

/// The five 3x3 window moments of one plane pair, each `h x w`.
struct Moments<T> {
    mx: Vec<T>,
    my: Vec<T>,
    exx: Vec<T>,
    eyy: Vec<T>,
    exy: Vec<T>,
}

fn moments<T: Real>(x: &[T], y: &[T], h: usize, w: usize) -> Moments<T> {
    // Horizontal 3-sums of each padded row (padded rows 0..h+2), then vertical 3-sums.
    let hp = h + 2;
    let mut hs = vec![[T::zero(); 5]; hp * w];
    for pr in 0..hp {
        let r = refl(pr, h);
        let (xr, yr) = (&x[r * w..][..w], &y[r * w..][..w]);
        let row = &mut hs[pr * w..][..w];
        for (j, acc) in row.iter_mut().enumerate() {
            let mut s = [T::zero(); 5];
            for pc in j..j + 3 {
                let c = refl(pc, w);
                let (a, b) = (xr[c], yr[c]);
                s[0] += a;
                s[1] += b;
                s[2] += a * a;
                s[3] += b * b;
                s[4] += a * b;
            }
            *acc = s;
        }
    }
    let ninth = T::from_f64(1.0 / 9.0);
    let mut m = Moments {
        mx: vec![T::zero(); h * w],
        my: vec![T::zero(); h * w],
        exx: vec![T::zero(); h * w],
        eyy: vec![T::zero(); h * w],
        exy: vec![T::zero(); h * w],
    };
    for i in 0..h {
        for j in 0..w {
            let (a, b, c) = (hs[i * w + j], hs[(i + 1) * w + j], hs[(i + 2) * w + j]);
            let s = |k: usize| (a[k] + b[k] + c[k]) * ninth;
            let p = i * w + j;
            m.mx[p] = s(0);
            m.my[p] = s(1);
            m.exx[p] = s(2);
            m.eyy[p] = s(3);
            m.exy[p] = s(4);
        }
    }
    m
}

/// SSIM and its derivatives w.r.t. the five moments at one pixel.
#[inline]
fn ssim_at<T: Real>(mx: T, my: T, exx: T, eyy: T, exy: T) -> (T, [T; 5]) {
    let (c1, c2, two) = (T::from_f64(SSIM_C1), T::from_f64(SSIM_C2), T::from_f64(2.0));
    let (sx, sy, sxy) = (exx - mx * mx, eyy - my * my, exy - mx * my);
    let (n1, n2) = (two * mx * my + c1, two * sxy + c2);
    let (d1, d2) = (mx * mx + my * my + c1, sx + sy + c2);
    let s = n1 * n2 / (d1 * d2);
    let (ds_dn1, ds_dn2) = (n2 / (d1 * d2), n1 / (d1 * d2));
    let (ds_dd1, ds_dd2) = (-s / d1, -s / d2);
    let d_mx = ds_dn1 * two * my + ds_dd1 * two * mx - ds_dn2 * two * my - ds_dd2 * two * mx;
    let d_my = ds_dn1 * two * mx + ds_dd1 * two * my - ds_dn2 * two * mx - ds_dd2 * two * my;
    (s, [d_mx, d_my, ds_dd2, ds_dd2, two * ds_dn2])
}

fn loss_of<T: Real>(s: T) -> T {
    let half = T::from_f64(0.5);
    clamp((T::one() - s) * half, T::zero(), T::one())
}

fn forward_plane<T: Real>(x: &[T], y: &[T], h: usize, w: usize, out: &mut [T]) {
    let m = moments(x, y, h, w);
    for (p, o) in out.iter_mut().enumerate() {
        let (s, _) = ssim_at(m.mx[p], m.my[p], m.exx[p], m.eyy[p], m.exy[p]);
        *o = loss_of(s);
    }
}

/// Writes the gradients of `sum(g * loss)` w.r.t. `x` and `y` into `gx`, `gy` (zeroed).
fn backward_plane<T: Real>(x: &[T], y: &[T], g: &[T], h: usize, w: usize, gx: &mut [T], gy: &mut [T]) {
    let m = moments(x, y, h, w);
    let (hp, wp) = (h + 2, w + 2);
    let (half, ninth) = (T::from_f64(0.5), T::from_f64(1.0 / 9.0));
    // Per-pixel gradient w.r.t. the five moments (already divided by the window size).
    let mut gm = vec![[T::zero(); 5]; h * w];
    for (p, gmp) in gm.iter_mut().enumerate() {
        let (s, d) = ssim_at(m.mx[p], m.my[p], m.exx[p], m.eyy[p], m.exy[p]);
        let l = (T::one() - s) * half;
        // clamp's gradient passes on the closed interval, as PyTorch's.
        if l >= T::zero() && l <= T::one() {
            let k = -half * g[p] * ninth;
            *gmp = d.map(|dv| dv * k);
        }
    }
    // Adjoint of the 3x3 window: padded pixel (pi, pj) collects the windows of outputs
    // (pi - a, pj - b), a, b in 0..3. Horizontal pass into (h x wp), then vertical.
    let mut hsum = vec![[T::zero(); 5]; h * wp];
    for i in 0..h {
        for pj in 0..wp {
            let mut s = [T::zero(); 5];
            for j in pj.saturating_sub(2)..=pj.min(w - 1) {
                let v = gm[i * w + j];
                for k in 0..5 {
                    s[k] += v[k];
                }
            }
            hsum[i * wp + pj] = s;
        }
    }
    for pi in 0..hp {
        let r = refl(pi, h);
        for pj in 0..wp {
            let mut s = [T::zero(); 5];
            for i in pi.saturating_sub(2)..=pi.min(h - 1) {
                let v = hsum[i * wp + pj];
                for k in 0..5 {
                    s[k] += v[k];
                }
            }
            let c = refl(pj, w);
            let (a, b) = (x[r * w + c], y[r * w + c]);
            let two = T::from_f64(2.0);
            // d mx/dx = 1, d exx/dx = 2x, d exy/dx = y (and symmetrically for y);
            // the padded pixel's gradient folds back onto its source pixel.
            gx[r * w + c] += s[0] + two * a * s[2] + b * s[4];
            gy[r * w + c] += s[1] + two * b * s[3] + a * s[4];
        }
    }
}

fn plane_dims(l: &Layout, op: &str) -> candle_core::Result<(usize, usize, usize)> {
    match l.dims() {
        &[b, c, h, w] if h >= 2 && w >= 2 => Ok((b * c, h, w)),
        d => bail!("{op}: expected [B,C,H,W] with H, W >= 2, got {d:?}"),
    }
}

impl CustomOp2 for SsimForward {
    fn name(&self) -> &'static str {
        "ssim-loss"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let (_, h, w) = plane_dims(l1, self.name())?;
        if l1.dims() != l2.dims() {
            bail!("{}: shapes differ {:?} {:?}", self.name(), l1.dims(), l2.dims())
        }
        with_real!(s1, self.name(), |T| {
            let x = slice::<T>(s1, l1, self.name())?;
            let y = slice::<T>(s2, l2, self.name())?;
            let mut out = vec![T::zero(); x.len()];
            out.par_chunks_mut(h * w)
                .zip(x.par_chunks(h * w).zip(y.par_chunks(h * w)))
                .for_each(|(o, (xp, yp))| forward_plane(xp, yp, h, w, o));
            Ok((T::to_cpu_storage_owned(out), l1.shape().clone()))
        })
    }

    fn bwd(&self, x: &Tensor, y: &Tensor, _res: &Tensor, grad: &Tensor) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        if !x.track_op() && !y.track_op() {
            return Ok((None, None));
        }
        let both = x.apply_op3_no_bwd(y, &grad.contiguous()?, &SsimBackward)?;
        let gx = x.track_op().then(|| both.get(0)).transpose()?;
        let gy = y.track_op().then(|| both.get(1)).transpose()?;
        Ok((gx, gy))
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
            let g = slice::<T>(s3, l3, self.name())?;
            // Output packs [grad_x; grad_y] as [2, B, C, H, W].
            let mut out = vec![T::zero(); 2 * x.len()];
            let (gx, gy) = out.split_at_mut(x.len());
            gx.par_chunks_mut(h * w)
                .zip(gy.par_chunks_mut(h * w))
                .enumerate()
                .for_each(|(p, (gxp, gyp))| {
                    let r = p * h * w..(p + 1) * h * w;
                    backward_plane(&x[r.clone()], &y[r.clone()], &g[r], h, w, gxp, gyp);
                });
            let mut dims = vec![2];
            dims.extend_from_slice(l1.dims());
            Ok((T::to_cpu_storage_owned(out), Shape::from(dims)))
        })
    }
}
