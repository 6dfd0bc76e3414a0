//! Ops that act on each `[H, W]` plane of a `[.., H, W]` tensor independently.
//!
//! Padding, pooling and resizing all map one input plane to one output plane, forward
//! and backward. [`PlaneKernel`] states that map once; [`apply`] turns it into a candle
//! custom op whose CPU forward and backward run in parallel over planes, and whose
//! backward is a second (non-differentiable) custom op holding the hand-written gradient.

use crate::cpu::{slice, with_real, zeroed};
use crate::real::Real;
use candle_core::WithDType;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Tensor, bail};
use rayon::prelude::*;

/// A plane-to-plane map with its hand-written adjoint.
pub(crate) trait PlaneKernel: Clone + Send + Sync + 'static {
    /// Name of the forward op (for candle's error messages and profiles).
    const NAME: &'static str;
    /// Name of the backward op.
    const BWD_NAME: &'static str;
    /// Output plane size for an input plane of `h x w`.
    fn out_hw(&self, h: usize, w: usize) -> (usize, usize);
    /// `dst` (`ho x wo`, uninitialised contents) from `src` (`h x w`).
    fn forward<T: Real>(&self, src: &[T], h: usize, w: usize, dst: &mut [T]);
    /// Accumulates the gradient of `src` into `grad_src` (zeroed) from `grad_dst`.
    fn backward<T: Real>(&self, src: &[T], h: usize, w: usize, grad_dst: &[T], grad_src: &mut [T]);
}

/// Applies `kernel` to the last two dims of `x` (rank >= 2) through the fused CPU op.
/// The caller validates arguments and handles non-CPU devices.
pub(crate) fn apply<K: PlaneKernel>(x: &Tensor, kernel: K) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op1(PlaneForward(kernel))
}

struct PlaneForward<K>(K);
struct PlaneBackward<K>(K);

fn plane_dims(layout: &Layout, op: &str) -> candle_core::Result<(Vec<usize>, usize, usize)> {
    let dims = layout.dims();
    if dims.len() < 2 {
        bail!("{op}: expected rank >= 2, got {dims:?}")
    }
    let (h, w) = (dims[dims.len() - 2], dims[dims.len() - 1]);
    Ok((dims[..dims.len() - 2].to_vec(), h, w))
}

impl<K: PlaneKernel> CustomOp1 for PlaneForward<K> {
    fn name(&self) -> &'static str {
        K::NAME
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let (lead, h, w) = plane_dims(layout, K::NAME)?;
        let (ho, wo) = self.0.out_hw(h, w);
        let mut out_dims = lead;
        out_dims.extend([ho, wo]);
        with_real!(storage, K::NAME, |T| {
            let src = slice::<T>(storage, layout, K::NAME)?;
            let mut dst = zeroed::<T>(src.len() / (h * w) * ho * wo);
            dst.par_chunks_mut(ho * wo).zip(src.par_chunks(h * w)).for_each(|(d, s)| self.0.forward(s, h, w, d));
            Ok((T::to_cpu_storage_owned(dst), Shape::from(out_dims)))
        })
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> candle_core::Result<Option<Tensor>> {
        if !arg.track_op() {
            return Ok(None);
        }
        let grad = grad_res.contiguous()?;
        Ok(Some(arg.apply_op2_no_bwd(&grad, &PlaneBackward(self.0.clone()))?))
    }
}

impl<K: PlaneKernel> CustomOp2 for PlaneBackward<K> {
    fn name(&self) -> &'static str {
        K::BWD_NAME
    }

    fn cpu_fwd(
        &self,
        s_src: &CpuStorage,
        l_src: &Layout,
        s_grad: &CpuStorage,
        l_grad: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (_, h, w) = plane_dims(l_src, K::BWD_NAME)?;
        let (ho, wo) = self.0.out_hw(h, w);
        with_real!(s_src, K::BWD_NAME, |T| {
            let src = slice::<T>(s_src, l_src, K::BWD_NAME)?;
            let grad_dst = slice::<T>(s_grad, l_grad, K::BWD_NAME)?;
            if grad_dst.len() / (ho * wo) != src.len() / (h * w) {
                bail!("{}: gradient shape {:?} does not match", K::BWD_NAME, l_grad.dims())
            }
            let mut grad_src = zeroed::<T>(src.len());
            grad_src
                .par_chunks_mut(h * w)
                .zip(src.par_chunks(h * w))
                .zip(grad_dst.par_chunks(ho * wo))
                .for_each(|((gs, s), gd)| self.0.backward(s, h, w, gd, gs));
            Ok((T::to_cpu_storage_owned(grad_src), l_src.shape().clone()))
        })
    }
}
