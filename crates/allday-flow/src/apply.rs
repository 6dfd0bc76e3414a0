//! Bringing a residual flow to the resolution of the loss and adding it to the rigid
//! reprojection coordinates.

use crate::error::Result;
use allday_ops::{OpsError, check, resize_bilinear};
use candle_core::Tensor;

fn check_flow(flow: &Tensor) -> Result<&[usize]> {
    let d = check::tensor(flow, "flow", 4, "[B,2,H,W]")?;
    check::dim_eq(d, 1, 2, "flow", "[B,2,H,W]")?;
    Ok(d)
}

/// Upsamples a flow `[B,2,h,w]` in pixels of its own scale to `[B,2,height,width]` in
/// full-resolution pixels: bilinear (align_corners = false), then x scaled by
/// `width / w` and y by `height / h` (both `2^s` for a scale-s map of a size divisible
/// by `2^s`).
pub fn upsample_flow(flow: &Tensor, height: usize, width: usize) -> Result<Tensor> {
    let d = check_flow(flow)?;
    let (sx, sy) = (width as f64 / d[3] as f64, height as f64 / d[2] as f64);
    let up = resize_bilinear(flow, height, width)?;
    let (x, y) = ((up.narrow(1, 0, 1)? * sx)?, (up.narrow(1, 1, 1)? * sy)?);
    Ok(Tensor::cat(&[x, y], 1)?)
}

/// `coords + flow`: reprojection coordinates `[B,H,W,2]` (pixels, x first) corrected by a
/// residual flow `[B,2,H,W]` (pixels, channel 0 = x) on the same grid.
pub fn add_flow_to_coords(coords: &Tensor, flow: &Tensor) -> Result<Tensor> {
    let c = check::tensor(coords, "coords", 4, "[B,H,W,2]")?;
    let f = check_flow(flow)?;
    if c[0] != f[0] || c[1] != f[2] || c[2] != f[3] || c[3] != 2 {
        return Err(OpsError::Shape {
            arg: "coords",
            expected: format!("[{},{},{},2] (grid of `flow`)", f[0], f[2], f[3]),
            got: c.to_vec(),
        }
        .into());
    }
    Ok((coords + flow.permute((0, 2, 3, 1))?)?)
}

/// Mean end-point error `mean |pred - truth|_2` of two flows `[B,2,H,W]`, optionally
/// over a `[B,1,H,W]` mask (1 = counted) -> scalar.
pub fn endpoint_error(pred: &Tensor, truth: &Tensor, mask: Option<&Tensor>) -> Result<Tensor> {
    let d = check_flow(pred)?;
    if truth.dims() != d {
        return Err(OpsError::Shape {
            arg: "truth",
            expected: format!("{d:?} (shape of `pred`)"),
            got: truth.dims().to_vec(),
        }
        .into());
    }
    let epe = (pred - truth)?.sqr()?.sum_keepdim(1)?.sqrt()?;
    match mask {
        None => Ok(epe.mean_all()?),
        Some(m) => {
            if m.dims() != epe.dims() {
                return Err(OpsError::Shape {
                    arg: "mask",
                    expected: format!("{:?}", epe.dims()),
                    got: m.dims().to_vec(),
                }
                .into());
            }
            let m = m.to_dtype(epe.dtype())?;
            Ok(((epe * &m)?.sum_all()? / m.sum_all()?.maximum(1.0)?)?)
        }
    }
}
