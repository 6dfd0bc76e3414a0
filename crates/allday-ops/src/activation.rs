//! ELU as one multi-threaded op whose backward reads only its output.
//!
//! Every decoder block of Monodepth2 is conv -> ELU, at up to full resolution. candle's
//! `elu` runs single-threaded, and its backward builds about eight full-size tensors
//! (masks, `exp`, products). Since `elu'(x) = 1` for `x > 0` and `y + alpha` otherwise, the
//! fused backward is one pass over the output and the upstream gradient.

use crate::check;
use crate::cpu::{slice, with_real};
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
    if !(x.device().is_cpu() && crate::fast_kernels_enabled()) || x.elem_count() == 0 {
        return elu_composed(x, alpha);
    }
    Ok(x.contiguous()?.apply_op1(Elu { alpha })?)
}

/// `v = elu(v)` in place: `v` for `v > 0`, `alpha (exp(v) - 1)` otherwise (shared by the
/// ELU op and the convolution's fused epilogue).
pub(crate) fn elu_in_place<T: crate::real::Real>(v: &mut [T], alpha: T) {
    for x in v.iter_mut() {
        if *x <= T::zero() {
            *x = alpha * x.exp_m1();
        }
    }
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
            let mut dx = vec![T::zero(); y.len()];
            dx.par_chunks_mut(CHUNK).zip(y.par_chunks(CHUNK).zip(g.par_chunks(CHUNK))).for_each(|(dc, (yc, gc))| {
                for ((d, &yv), &gv) in dc.iter_mut().zip(yc).zip(gc) {
                    *d = if yv > T::zero() { gv } else { gv * (yv + alpha) };
                }
            });
            Ok((T::to_cpu_storage_owned(dx), l_y.shape().clone()))
        })
    }
}
