//! ELU as one multi-threaded op whose backward reads only its output.
//!
//! Every decoder block of Monodepth2 is conv -> ELU, at up to full resolution. candle's
//! `elu` runs single-threaded, and its backward builds about eight full-size tensors
//! (masks, `exp`, products). Since `elu'(x) = 1` for `x > 0` and `y + alpha` otherwise, the
//! fused backward is one pass over the output and the upstream gradient.

use crate::check;
use crate::cpu::{slice, with_real, zeroed};
use crate::error::{OpsError, Result};
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Tensor, WithDType, bail};
use num_traits::Zero;
use rayon::prelude::*;

/// Elements per parallel task.
const CHUNK: usize = 1 << 14;

/// `elu(x) = x` for `x > 0`, `alpha (exp(x) - 1)` otherwise, as PyTorch's `F.elu`, any
/// shape; fused on CPU (see the module docs), candle's `elu` elsewhere or when the fast
/// kernels are switched off.
///
/// ```
/// use allday_ops::elu;
/// use candle_core::{Device, Tensor};
/// let y = elu(&Tensor::new(&[-1f32, 0.0, 2.0], &Device::Cpu)?, 1.0)?.to_vec1::<f32>()?;
/// assert!((y[0] - (-1f32).exp_m1()).abs() < 1e-7 && y[1] == 0.0 && y[2] == 2.0);
/// # Ok::<(), allday_ops::OpsError>(())
/// ```
pub fn elu(x: &Tensor, alpha: f64) -> Result<Tensor> {
    check::float(x, "x")?;
    check_alpha(alpha)?;
    if !crate::use_fused_kernels(x.device()) || x.elem_count() == 0 {
        return elu_composed(x, alpha);
    }
    Ok(x.contiguous()?.apply_op1(Elu { alpha })?)
}

/// `v = elu(v)` in place: `v` for `v > 0`, `alpha (exp(v) - 1)` otherwise (shared by the
/// ELU op and the convolution's fused epilogue).
///
/// f32 goes through [`elu_f32`], a branch-free `expm1` that vectorises: libm's scalar
/// `expm1f` was 7.5 % of DepthNet inference's samples. f64 keeps libm's `exp_m1`.
pub(crate) fn elu_in_place<T: crate::real::Real>(v: &mut [T], alpha: T) {
    if let Some(v32) = crate::real::as_f32_mut(v) {
        let a: f64 = num_traits::AsPrimitive::<f64>::as_(alpha);
        elu_f32(v32, a as f32);
        return;
    }
    for x in v.iter_mut() {
        if *x <= T::zero() {
            *x = alpha * x.exp_m1();
        }
    }
}

crate::cpu::simd_dispatch!(fn elu_f32_dispatch<T>(v: &mut [f32], alpha: f32) => elu_f32_impl);

/// [`elu_in_place`] for f32, at the widest SIMD the CPU has.
fn elu_f32(v: &mut [f32], alpha: f32) {
    elu_f32_dispatch::<f32>(v, alpha)
}

#[inline(always)]
fn elu_f32_impl(v: &mut [f32], alpha: f32) {
    for x in v.iter_mut() {
        let e = alpha * expm1_nonpositive(*x);
        *x = if *x > 0.0 { *x } else { e };
    }
}

/// `exp(x) - 1` for `x <= 0` (positive `x` gives garbage, which ELU discards), to about
/// one ulp, branch-free so that it vectorises.
///
/// With `x = n ln 2 + r`, `|r| <= ln 2 / 2`: `expm1(x) = 2^n expm1(r) + (2^n - 1)`, where
/// `expm1(r)` is its degree-7 Taylor polynomial (truncation below 2e-8 relative) and `2^n`
/// is built from its exponent bits. Below -87 the result is -1 in f32 anyway, so `x` is
/// clamped there, which keeps `2^n` a normal number.
#[inline(always)]
pub(crate) fn expm1_nonpositive(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split so that n * LN2_HI is exact for |n| < 2^8.
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Adding and subtracting 1.5 * 2^23 rounds to the nearest integer (|v| < 2^22).
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 0.0);
    let n = (x * LOG2E + ROUND) - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    // expm1(r) = r + r^2 (1/2! + r/3! + ... + r^5/7!), in Horner form.
    let tail = 0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))));
    let p = r + r * r * tail;
    let scale = f32::from_bits(((n as i32 + 127) as u32) << 23);
    scale * p + (scale - 1.0)
}

/// ELU's `alpha` must be finite and non-negative.
pub(crate) fn check_alpha(alpha: f64) -> Result<()> {
    if !(alpha.is_finite() && alpha >= 0.0) {
        return Err(OpsError::invalid("alpha", format!("must be finite and non-negative, got {alpha}")));
    }
    Ok(())
}

/// `dx` of an ELU from its output `y` and upstream gradient `dy` (CPU).
pub(crate) fn elu_grad(y: &Tensor, dy: &Tensor, alpha: f64) -> candle_core::Result<Tensor> {
    y.apply_op2_no_bwd(&dy.contiguous()?, &EluBwd { alpha })
}

/// Reference: candle's own `elu` (any device).
pub fn elu_composed(x: &Tensor, alpha: f64) -> Result<Tensor> {
    check::float(x, "x")?;
    Ok(x.elu(alpha)?)
}

#[derive(Clone, Copy)]
struct Elu {
    alpha: f64,
}

/// `(y, dy) -> dx` from the output `y` of [`Elu`].
struct EluBwd {
    alpha: f64,
}

impl CustomOp1 for Elu {
    fn name(&self) -> &'static str {
        "elu"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        with_real!(storage, self.name(), |T| {
            let x = slice::<T>(storage, layout, self.name())?;
            let alpha = T::from_f64(self.alpha);
            let mut y = x.to_vec();
            y.par_chunks_mut(CHUNK).for_each(|yc| elu_in_place(yc, alpha));
            Ok((T::to_cpu_storage_owned(y), layout.shape().clone()))
        })
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(elu_grad(res, grad, self.alpha)?))
    }
}

impl CustomOp2 for EluBwd {
    fn name(&self) -> &'static str {
        "elu-bwd"
    }

    fn cpu_fwd(
        &self,
        s_y: &CpuStorage,
        l_y: &Layout,
        s_g: &CpuStorage,
        l_g: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        if l_y.dims() != l_g.dims() {
            bail!("{}: gradient shape {:?} does not match {:?}", self.name(), l_g.dims(), l_y.dims())
        }
        with_real!(s_y, self.name(), |T| {
            let y = slice::<T>(s_y, l_y, self.name())?;
            let g = slice::<T>(s_g, l_g, self.name())?;
            let alpha = T::from_f64(self.alpha);
            let mut dx = zeroed::<T>(y.len());
            dx.par_chunks_mut(CHUNK).zip(y.par_chunks(CHUNK).zip(g.par_chunks(CHUNK))).for_each(|(dc, (yc, gc))| {
                for ((d, &yv), &gv) in dc.iter_mut().zip(yc).zip(gc) {
                    *d = if yv > T::zero() { gv } else { gv * (yv + alpha) };
                }
            });
            Ok((T::to_cpu_storage_owned(dx), l_y.shape().clone()))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectorised_expm1_is_within_two_ulp_of_libm() {
        // Dense near 0 (where cancellation would show), across the reduction's
        // boundaries (multiples of ln 2 / 2), and down to where expm1 is -1.
        let mut xs: Vec<f32> = (0..=20_000).map(|i| -(i as f32) * 1e-5).collect();
        xs.extend((0..=200_000).map(|i| -(i as f32) * 5e-4));
        xs.extend([-1e-30, -1e-8, -f32::MIN_POSITIVE, -86.9, -87.0, -88.0, -200.0, f32::MIN]);
        for &x in &xs {
            let want = (x as f64).exp_m1();
            let got = expm1_nonpositive(x) as f64;
            let ulp = (want.abs() as f32).max(f32::MIN_POSITIVE);
            let ulp = (f32::from_bits(ulp.to_bits() + 1) - ulp) as f64;
            assert!((got - want).abs() <= 2.0 * ulp, "expm1({x}) = {got}, libm {want}");
        }
    }

    #[test]
    fn f32_elu_in_place_matches_the_definition() {
        let mut v: Vec<f32> = (-3000..3000).map(|i| i as f32 * 0.01).collect();
        v.extend([0.0, -0.0, 1e-20, -1e-20, -100.0]);
        let want: Vec<f64> = v.iter().map(|&x| if x > 0.0 { x as f64 } else { 0.7 * (x as f64).exp_m1() }).collect();
        elu_in_place(&mut v, 0.7f32);
        for (g, w) in v.iter().zip(&want) {
            assert!((*g as f64 - w).abs() <= 3e-7 * (1.0 + w.abs()), "{g} vs {w}");
        }
    }
}
