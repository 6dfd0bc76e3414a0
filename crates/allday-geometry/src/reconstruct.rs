//! Reconstructing the target view from a source image: the warp of the paper's Eq. 1
//! and its in-bounds mask M_t.

use crate::error::Result;
use crate::projection::warp_coords;
use crate::sampler::bilinear_sample;
use allday_ops::{OpsError, Padding, check};
use candle_core::Tensor;

/// A source image warped into the target view.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// The warped source, `[B,C,H,W]` on the target's grid.
    pub image: Tensor,
    /// Where each target pixel samples the source, `[B,H,W,2]` pixels (x first), after
    /// any residual offset was added.
    pub coords: Tensor,
    /// M_t: 1 where every tap of the bilinear sample lies inside the source image, else 0,
    /// `[B,1,H,W]`, carrying no gradient.
    pub mask: Tensor,
}

/// How far (pixels) a sampling position may lie outside `[0, W - 1] x [0, H - 1]` and
/// still count as in bounds: float rounding of a warp to an exact border pixel, which
/// zero padding darkens by at most this fraction.
pub const SUPPORT_TOLERANCE_PX: f64 = 1e-3;

/// M_t of the paper's Eq. 1 for `coords` `[B,H,W,2]` into a `width x height` image: 1
/// where the bilinear sample's support lies inside the image, `x in [0, W - 1]` and
/// `y in [0, H - 1]` (up to [`SUPPORT_TOLERANCE_PX`]); `[B,1,H,W]`, no gradient. The
/// rounded position (`[-0.5, W - 0.5)`) accepted a half-pixel band where zero padding
/// already darkens a tap (issue 22).
pub fn in_bounds_mask(coords: &Tensor, width: usize, height: usize) -> Result<Tensor> {
    let d = check::tensor(coords, "coords", 4, "[B,H,W,2]")?;
    check::dim_eq(d, 3, 2, "coords", "[B,H,W,2]")?;
    let c = coords.detach();
    let (x, y) = (c.narrow(3, 0, 1)?, c.narrow(3, 1, 1)?);
    let (lo, xmax, ymax) =
        (-SUPPORT_TOLERANCE_PX, width as f64 - 1.0 + SUPPORT_TOLERANCE_PX, height as f64 - 1.0 + SUPPORT_TOLERANCE_PX);
    let inside = x.ge(lo)?.mul(&x.le(xmax)?)?.mul(&y.ge(lo)?)?.mul(&y.le(ymax)?)?;
    Ok(inside.to_dtype(coords.dtype())?.permute((0, 3, 1, 2))?.contiguous()?)
}

/// Warps `source` `[B,C,Hs,Ws]` into the target view given the target's `depth`
/// `[B,1,H,W]`, the intrinsics `k` / `inv_k` `[B,3,3]` and the pose `source_from_target`
/// `[B,4,4]` (the paper's T_{t,s}): `V_t = project(K T D_t K^-1 u)`, sampled at
/// `V_t + offset` where `offset` `[B,H,W,2]` (pixels) is e.g. a residual flow.
pub fn reconstruct(
    source: &Tensor,
    depth: &Tensor,
    k: &Tensor,
    inv_k: &Tensor,
    source_from_target: &Tensor,
    offset: Option<&Tensor>,
    padding: Padding,
) -> Result<Reconstruction> {
    let s = check::tensor(source, "source", 4, "[B,C,H,W]")?;
    let (hs, ws) = (s[2], s[3]);
    let mut coords = warp_coords(depth, inv_k, k, source_from_target)?;
    if let Some(off) = offset {
        check::tensor(off, "offset", 4, "[B,H,W,2]")?;
        if off.dims() != coords.dims() {
            return Err(OpsError::Shape {
                arg: "offset",
                expected: format!("{:?}", coords.dims()),
                got: off.dims().to_vec(),
            }
            .into());
        }
        coords = (coords + off)?;
    }
    let image = bilinear_sample(source, &coords, padding)?;
    let mask = in_bounds_mask(&coords, ws, hs)?;
    Ok(Reconstruction { image, coords, mask })
}
