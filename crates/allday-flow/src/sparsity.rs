//! The residual-flow sparsity loss L_r (paper §3.3, after Li et al. 2021).

use crate::error::Result;
use allday_ops::{OpsError, check};
use candle_core::Tensor;

/// Guard in the denominator so that zero flow gives zero loss and a zero gradient.
pub const SPARSITY_EPS: f64 = 1e-12;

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
        let term = (ratio + 1.0)?.sqrt()?.broadcast_mul(&m)?.mean_all()?;
        let term = (term / 2f64.powi(s as i32))?;
        total = Some(match total {
            None => term,
            Some(t) => (t + term)?,
        });
    }
    total.ok_or_else(|| OpsError::invalid("flows", "need at least one scale").into())
}
