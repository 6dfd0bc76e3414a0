//! Monodepth2's per-pixel minimum reprojection with auto-masking, and the masked mean
//! of the paper's Eq. 1.

use crate::error::{PhotometricError, Result};
use allday_ops::RandomTensors;
use allday_ops::{OpsError, SeededRng, check, min_over_channels};
use candle_core::{DType, Tensor};

/// Standard deviation of the noise that breaks ties in favour of neither an identity
/// candidate nor a reprojection (Monodepth2's `randn * 1e-5`).
pub const TIE_BREAK_STD: f64 = 1e-5;

/// The per-pixel minimum over all candidate errors.
#[derive(Debug, Clone)]
pub struct MinReprojection {
    /// The minimum error per pixel, `[B,1,H,W]` (differentiable; `+inf` where every
    /// candidate is `+inf`).
    pub loss: Tensor,
    /// Which candidate won, `[B,1,H,W]` u32: `0..num_identity` are the identity
    /// (unwarped) candidates, then the reprojections in the order given.
    pub winner: Tensor,
    /// How many identity candidates came first.
    pub num_identity: usize,
}

impl MinReprojection {
    /// `[B,1,H,W]` f32 mask, 1 where a reprojection won (Monodepth2's
    /// `identity_selection`): the pixels the auto-mask keeps.
    pub fn reprojection_won(&self) -> Result<Tensor> {
        Ok(self.winner.ge(self.num_identity as u32)?.to_dtype(DType::F32)?)
    }
}

fn validate(list: &[Tensor], arg: &'static str, shape: &mut Option<Vec<usize>>) -> Result<()> {
    for t in list {
        let d = check::tensor(t, arg, 4, "[B,1,H,W]")?;
        check::dim_eq(d, 1, 1, arg, "[B,1,H,W]")?;
        match shape {
            None => *shape = Some(d.to_vec()),
            Some(s) if s.as_slice() != d => {
                return Err(OpsError::Shape {
                    arg,
                    expected: format!("{s:?} (all candidates alike)"),
                    got: d.to_vec(),
                }
                .into());
            }
            _ => {}
        }
    }
    Ok(())
}

/// Per-pixel minimum of the `reprojection` errors and the `identity` errors (those of
/// the unwarped sources; pass none to disable auto-masking). Each is `[B,1,H,W]`;
/// identity errors get `N(0, 1e-5^2)` noise from `rng` first, as Monodepth2, so that a
/// static pixel does not tie. Reprojection errors may be `+inf` where invalid (outside
/// M_t).
pub fn min_reprojection(reprojection: &[Tensor], identity: &[Tensor], rng: &mut SeededRng) -> Result<MinReprojection> {
    if reprojection.is_empty() {
        return Err(PhotometricError::invalid("reprojection", "need at least one candidate"));
    }
    let mut shape = None;
    validate(reprojection, "reprojection", &mut shape)?;
    validate(identity, "identity", &mut shape)?;
    let mut candidates = Vec::with_capacity(identity.len() + reprojection.len());
    for id in identity {
        let noise = rng.normal(id.dims(), 0.0, TIE_BREAK_STD, id.dtype(), id.device())?;
        candidates.push((id + noise)?);
    }
    candidates.extend(reprojection.iter().cloned());
    let (loss, winner) = min_over_channels(&Tensor::cat(&candidates, 1)?)?;
    Ok(MinReprojection { loss, winner, num_identity: identity.len() })
}

/// `error` where `mask` (`[B,1,H,W]`, 1 = valid) is set, `+inf` elsewhere: an invalid
/// reprojection candidate then never wins the minimum.
pub fn invalid_to_infinity(error: &Tensor, mask: &Tensor) -> Result<Tensor> {
    check::tensor(error, "error", 4, "[B,1,H,W]")?;
    check::tensor(mask, "mask", 4, "[B,1,H,W]")?;
    if mask.dims() != error.dims() {
        return Err(OpsError::Shape {
            arg: "mask",
            expected: format!("{:?}", error.dims()),
            got: mask.dims().to_vec(),
        }
        .into());
    }
    let inf = Tensor::full(f32::INFINITY, error.dims(), error.device())?.to_dtype(error.dtype())?;
    Ok(mask.ne(0.0)?.where_cond(error, &inf)?)
}

/// Mean over the finite elements of `loss` (pixels with no finite candidate leave the
/// mean); zero if none is finite. Differentiable w.r.t. the finite elements.
pub fn mean_of_finite(loss: &Tensor) -> Result<Tensor> {
    check::float(loss, "loss")?;
    Ok(allday_ops::mean_of_finite(loss)?)
}
