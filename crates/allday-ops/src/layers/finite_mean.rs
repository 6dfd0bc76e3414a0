//! The mean over the finite elements of a tensor: the masked mean of the paper's Eq. 1,
//! where pixels with no valid reprojection candidate are `+inf` and leave the mean.
//!
//! From candle's ops it is eight (a mask, a zero tensor, a select, two sums, a cast, a
//! clamp, a division) with as many backward nodes; here it is one reduction and one
//! gradient pass.

use crate::cpu::{slice, with_real};
use crate::error::Result;
use crate::real::Real;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Tensor, WithDType, bail};
use rayon::prelude::*;

/// Elements per parallel task.
const CHUNK: usize = 1 << 14;

/// Mean over the finite elements of `x` (any shape, float) -> a scalar; zero if none is
/// finite. Differentiable w.r.t. the finite elements (the others get a zero gradient).
/// One fused pass on the CPU (unless the [`crate::KernelPolicy`] says composed),
/// [`mean_of_finite_composed`] elsewhere.
///
/// ```
/// use candle_core::{Device, Tensor};
/// let x = Tensor::new(&[1f32, f32::INFINITY, 3.0], &Device::Cpu)?;
/// assert_eq!(allday_ops::mean_of_finite(&x)?.to_scalar::<f32>()?, 2.0);
/// # Ok::<(), allday_ops::OpsError>(())
/// ```
pub fn mean_of_finite(x: &Tensor) -> Result<Tensor> {
    crate::check::float(x, "x")?;
    if !crate::use_fused_kernels(x.device()) {
        return mean_of_finite_composed(x);
    }
    Ok(x.contiguous()?.apply_op1(FiniteMean)?)
}

/// Reference of [`mean_of_finite`] from candle's ops (any device).
pub fn mean_of_finite_composed(x: &Tensor) -> Result<Tensor> {
    crate::check::float(x, "x")?;
    let finite = x.abs()?.lt(f64::INFINITY)?;
    let total = finite.where_cond(x, &x.zeros_like()?)?.sum_all()?;
    let count = finite.to_dtype(x.dtype())?.sum_all()?.maximum(1.0)?;
    Ok((total / count)?)
}

struct FiniteMean;
struct FiniteMeanBwd;

/// The sum of the finite elements of `x` (in f64) and how many there are.
fn finite_sum<T: Real>(x: &[T]) -> (f64, usize) {
    x.par_chunks(CHUNK)
        .map(|c| {
            c.iter()
                .filter(|v| v.is_finite())
                .fold((0.0, 0), |(s, n), &v| (s + num_traits::AsPrimitive::<f64>::as_(v), n + 1))
        })
        .reduce(|| (0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
}

impl CustomOp1 for FiniteMean {
    fn name(&self) -> &'static str {
        "finite-mean"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        with_real!(s, self.name(), |T| {
            let (sum, n) = finite_sum(slice::<T>(s, l, self.name())?);
            let mean = T::from_f64(sum / n.max(1) as f64);
            Ok((T::to_cpu_storage_owned(vec![mean]), Shape::from(())))
        })
    }

    fn bwd(&self, x: &Tensor, _res: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(x.apply_op2_no_bwd(grad, &FiniteMeanBwd)?))
    }
}

impl CustomOp2 for FiniteMeanBwd {
    fn name(&self) -> &'static str {
        "finite-mean-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        if l2.dims().iter().product::<usize>() != 1 {
            bail!("{}: expected a scalar gradient, got {:?}", self.name(), l2.dims())
        }
        with_real!(s1, self.name(), |T| {
            let x = slice::<T>(s1, l1, self.name())?;
            // The one element of the scalar upstream gradient (any strides).
            let g = *T::cpu_storage_as_slice(s2)?
                .get(l2.start_offset())
                .ok_or_else(|| candle_core::Error::Msg(format!("{}: empty gradient storage", self.name())))?;
            let (_, n) = finite_sum(x);
            let share = g / T::from_f64(n.max(1) as f64);
            let mut dx = vec![T::from_f64(0.0); x.len()];
            dx.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(|(d, c)| {
                for (dv, v) in d.iter_mut().zip(c) {
                    *dv = if v.is_finite() { share } else { T::from_f64(0.0) };
                }
            });
            Ok((T::to_cpu_storage_owned(dx), l1.shape().clone()))
        })
    }
}
