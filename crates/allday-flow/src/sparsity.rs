//! The residual-flow sparsity loss L_r (paper §3.3, after Li et al. 2021).

use crate::error::Result;
use allday_ops::{OpsError, check};
use candle_core::Tensor;

/// Guard in the denominator so that zero flow gives zero loss and a zero gradient.
pub const SPARSITY_EPS: f64 = 1e-12;

/// How [`sparsity_loss_reduced`] reduces each scale's per-pixel terms.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SparsityReduction {
    /// The mean over pixels (and items and channels): `lambda_r` does not depend on the
    /// resolution. allday's default, a deviation from the paper.
    #[default]
    Mean,
    /// The paper's sum over the pixels of each scale (averaged over items, summed over the
    /// two channels): the term grows with the image area, so the same `lambda_r` weighs
    /// the flow `H W / 4^s`-fold more than with [`Mean`](Self::Mean) at scale `s`.
    Sum,
}

/// L_r over the scales of one residual flow: `flows[s]` is `[B,2,H/2^s,W/2^s]` in pixels
/// of its own scale. Per scale, per item and channel, `m = stop_grad(mean |R|)`;
/// `loss_s = mean(m sqrt(1 + |R| / (m + 1e-12)))`; the total is `sum_s loss_s / 2^s`.
///
/// The paper's sum over pixels is a mean here, so that `lambda_r = 1e-3` does not depend
/// on the resolution. Since `R_s` is in pixels of its own scale, the weight of a
/// full-resolution pixel of flow at scale `s` is `1/4^s` — a deliberate reading of the
/// paper's `1/2^s` (see `docs/flow.md`). Zero flow gives zero loss and a finite, zero
/// gradient; the loss is positively homogeneous: `L(k R) = k L(R)` for `k > 0`.
///
/// ```
/// use candle_core::{DType, Device, Tensor};
/// let zero = Tensor::zeros((1, 2, 8, 8), DType::F32, &Device::Cpu)?;
/// let l = allday_flow::sparsity_loss(&[zero])?;
/// assert_eq!(l.to_scalar::<f32>()?, 0.0);
/// # Ok::<(), allday_flow::FlowError>(())
/// ```
pub fn sparsity_loss(flows: &[Tensor]) -> Result<Tensor> {
    sparsity_loss_reduced(flows, SparsityReduction::Mean)
}

/// [`sparsity_loss`] with the per-scale reduction chosen: the pixel mean, or the paper's
/// sum over `Omega(I_{t,s})`.
///
/// ```
/// use allday_flow::{SparsityReduction, sparsity_loss_reduced};
/// use candle_core::{Device, Tensor};
/// let r = Tensor::ones((1, 2, 4, 8), candle_core::DType::F32, &Device::Cpu)?;
/// let mean = sparsity_loss_reduced(&[r.clone()], SparsityReduction::Mean)?.to_scalar::<f32>()?;
/// let sum = sparsity_loss_reduced(&[r], SparsityReduction::Sum)?.to_scalar::<f32>()?;
/// // Both channels of all 32 pixels: a uniform flow of 1 gives sqrt(2) per value.
/// assert!((mean - 2f32.sqrt()).abs() < 1e-6 && (sum - 64.0 * 2f32.sqrt()).abs() < 1e-4);
/// # Ok::<(), allday_flow::FlowError>(())
/// ```
pub fn sparsity_loss_reduced(flows: &[Tensor], reduction: SparsityReduction) -> Result<Tensor> {
    if flows.is_empty() {
        return Err(OpsError::invalid("flows", "need at least one scale").into());
    }
    let mut total: Option<Tensor> = None;
    for (s, r) in flows.iter().enumerate() {
        let d = check::tensor(r, "flows", 4, "[B,2,H,W] per scale")?;
        check::dim_eq(d, 1, 2, "flows", "[B,2,H,W] per scale")?;
        let abs = r.abs()?;
        let m = abs.mean_keepdim(3)?.mean_keepdim(2)?.detach(); // [B,2,1,1]
        let ratio = abs.broadcast_div(&(&m + SPARSITY_EPS)?)?;
        let per_pixel = (ratio + 1.0)?.sqrt()?.broadcast_mul(&m)?;
        let term = match reduction {
            SparsityReduction::Mean => per_pixel.mean_all()?,
            // Summed over channels and pixels, averaged over the batch.
            SparsityReduction::Sum => (per_pixel.sum_all()? / d[0] as f64)?,
        };
        let term = (term / 2f64.powi(s as i32))?;
        total = Some(match total {
            None => term,
            Some(t) => (t + term)?,
        });
    }
    total.ok_or_else(|| OpsError::invalid("flows", "need at least one scale").into())
}
