//! A convolution (no bias) followed by batch norm (+ ReLU) as one op: ResNet's
//! `conv -> bn (-> relu)` outside a block's tail (the stem, each block's first conv, the
//! downsample).
//!
//! As two ops the convolution's output is a graph node, and candle's backward gives it a
//! gradient the way it gives every node one: a zero tensor of its size, plus an add. That
//! is two passes over a full-size tensor per layer (the stem's is 8 MB at B=4 320x96, 16 MB
//! at 320x192). Here the convolution's output is internal: the op keeps it for the
//! backward, which runs batch norm's backward into a buffer and the convolution's backward
//! from that buffer. Batch norm's `weight` and `bias` travel packed (`[weight | bias]`), as
//! a custom op takes at most three inputs.

use std::sync::{Arc, OnceLock};

use candle_core::{CpuStorage, CustomOp3, Device, Layout, Shape, Tensor, WithDType, bail};

use crate::batch_norm::{self, BatchNormOp, BatchNormOutput, NormStats};
use crate::conv::{self, ConvOp, ConvSpec};
use crate::conv_kernels;
use crate::cpu::{dims4, slice, with_real};
use crate::error::Result;

/// `batch_norm2d(conv2d(x, weight, None, spec), bn_weight, bn_bias, stats, eps, relu)` as
/// one op on CPU (see the module docs); the two ops in turn elsewhere or when the fast
/// kernels are switched off. Arguments and errors as the two functions'.
///
/// ```
/// use allday_ops::{ConvSpec, NormStats, conv2d_batch_norm};
/// use candle_core::{Device, Tensor};
/// let x = Tensor::new(&[1f32, 3.0, 5.0, 7.0], &Device::Cpu)?.reshape((1, 1, 2, 2))?;
/// let w = Tensor::new(&[[[[2f32]]]], &Device::Cpu)?; // 1x1: doubles x
/// let (g, b) = (Tensor::new(&[1f32], &Device::Cpu)?, Tensor::new(&[0f32], &Device::Cpu)?);
/// let out = conv2d_batch_norm(&x, &w, ConvSpec::zeros(1, 0), &g, &b, NormStats::Batch, 1e-5, true)?;
/// let mean = out.batch_stats.as_ref().map(|(m, _)| m.to_vec1::<f32>()).transpose()?;
/// assert_eq!(mean, Some(vec![8.0])); // mean of 2x
/// assert_eq!(out.y.flatten_all()?.to_vec1::<f32>()?[0], 0.0); // below the mean: rectified
/// # Ok::<(), allday_ops::OpsError>(())
/// ```
#[allow(clippy::too_many_arguments)]
pub fn conv2d_batch_norm(
    x: &Tensor,
    weight: &Tensor,
    spec: ConvSpec,
    bn_weight: &Tensor,
    bn_bias: &Tensor,
    stats: NormStats<'_>,
    eps: f64,
    relu: bool,
) -> Result<BatchNormOutput> {
    conv::validate(x, weight, None, spec)?;
    let (b, _, h, w) = x.dims4()?;
    let (cout, _, k, _) = weight.dims4()?;
    let out = [b, cout, spec.out_len(h, k), spec.out_len(w, k)];
    batch_norm::validate_dims(out, x, [(bn_weight, "bn_weight"), (bn_bias, "bn_bias")], stats, eps)?;
    if !crate::use_fused_kernels(x.device()) {
        return conv2d_batch_norm_composed(x, weight, spec, bn_weight, bn_bias, stats, eps, relu);
    }
    let op = ConvBatchNorm {
        conv: ConvOp::plain(k, spec),
        norm: BatchNormOp::new(stats, eps, relu, false)?,
        conv_out: Arc::new(OnceLock::new()),
    };
    let params = Tensor::cat(&[bn_weight, bn_bias], 0)?;
    let y = x.contiguous()?.apply_op3(&weight.contiguous()?, &params, op.clone())?;
    let batch_stats = op.norm.batch_stats(&y)?;
    Ok(BatchNormOutput { y, batch_stats })
}

/// Reference for [`conv2d_batch_norm`]: [`crate::conv2d_composed`] then
/// [`crate::batch_norm2d_composed`] (any device).
#[allow(clippy::too_many_arguments)]
pub fn conv2d_batch_norm_composed(
    x: &Tensor,
    weight: &Tensor,
    spec: ConvSpec,
    bn_weight: &Tensor,
    bn_bias: &Tensor,
    stats: NormStats<'_>,
    eps: f64,
    relu: bool,
) -> Result<BatchNormOutput> {
    let z = conv::conv2d_composed(x, weight, None, spec)?;
    batch_norm::batch_norm2d_composed(&z, bn_weight, bn_bias, stats, eps, relu)
}

/// `(x, weight, [bn weight | bn bias]) -> y`; keeps the convolution's output.
#[derive(Clone)]
struct ConvBatchNorm {
    conv: ConvOp,
    norm: BatchNormOp,
    /// Set by the forward pass: the convolution's output, which batch norm normalised.
    conv_out: Arc<OnceLock<Tensor>>,
}

impl CustomOp3 for ConvBatchNorm {
    fn name(&self) -> &'static str {
        "conv2d-batch-norm2d"
    }

    fn cpu_fwd(
        &self,
        s_x: &CpuStorage,
        l_x: &Layout,
        s_w: &CpuStorage,
        l_w: &Layout,
        s_p: &CpuStorage,
        l_p: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let name = self.name();
        let wd = dims4(l_w, "weight", name)?;
        let s = self.conv.shape(dims4(l_x, "x", name)?, wd[0]);
        let shape = self.conv.out_shape(&s);
        let (b, c, hw) = (s.b, s.cout, shape.elem_count() / (s.b * s.cout).max(1));
        with_real!(s_x, name, |T| {
            let params = slice::<T>(s_p, l_p, name)?;
            if params.len() != 2 * c {
                bail!("{name}: parameters {:?} do not fit {c} channels", l_p.dims())
            }
            let z = conv_kernels::forward(slice::<T>(s_x, l_x, name)?, slice::<T>(s_w, l_w, name)?, None, None, &s)?;
            let y = self.norm.normalise_planes(&z, None, &params[..c], &params[c..], (b, c, hw))?;
            // The first forward of this op value keeps its output; an op is applied once.
            let _ = self.conv_out.set(Tensor::from_vec(z, shape.clone(), &Device::Cpu)?);
            Ok((T::to_cpu_storage_owned(y), shape))
        })
    }

    fn bwd(
        &self,
        x: &Tensor,
        weight: &Tensor,
        params: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let Some(z) = self.conv_out.get() else { bail!("{}: backward before forward", self.name()) };
        let bn_weight = params.narrow(0, 0, params.dim(0)? / 2)?;
        let (dz, _, dparams) = self.norm.grads(z, &bn_weight, res, grad)?;
        let (dx, dw, _) = self.conv.grads(x, weight, z, &dz, false)?;
        Ok((dx, dw, Some(dparams)))
    }
}
