//! Monodepth2's edge-aware smoothness of disparity.

use crate::error::Result;
use allday_ops::{OpsError, check};
use candle_core::Tensor;

/// `mean(|dx d| exp(-mean_c |dx I|)) + mean(|dy d| exp(-mean_c |dy I|))` of `disp`
/// `[B,1,H,W]` as given (the caller normalises it, e.g. by its mean) and `image`
/// `[B,C,H,W]` of the same size -> scalar. Needs H, W >= 2.
pub fn edge_aware_smoothness(disp: &Tensor, image: &Tensor) -> Result<Tensor> {
    let d = check::tensor(disp, "disp", 4, "[B,1,H,W]")?;
    check::dim_eq(d, 1, 1, "disp", "[B,1,H,W]")?;
    if d[2] < 2 || d[3] < 2 {
        return Err(OpsError::invalid("disp", format!("needs H, W >= 2, got {d:?}")).into());
    }
    let i = check::tensor(image, "image", 4, "[B,C,H,W]")?;
    if i[0] != d[0] || i[2] != d[2] || i[3] != d[3] {
        return Err(OpsError::Shape {
            arg: "image",
            expected: format!("[{},C,{},{}] (size of `disp`)", d[0], d[2], d[3]),
            got: i.to_vec(),
        }
        .into());
    }
    check::same_dtype(disp, image, "image")?;
    let (h, w) = (d[2], d[3]);
    let dx = |t: &Tensor| -> Result<Tensor> { Ok((t.narrow(3, 0, w - 1)? - t.narrow(3, 1, w - 1)?)?.abs()?) };
    let dy = |t: &Tensor| -> Result<Tensor> { Ok((t.narrow(2, 0, h - 1)? - t.narrow(2, 1, h - 1)?)?.abs()?) };
    let wx = dx(image)?.mean_keepdim(1)?.neg()?.exp()?;
    let wy = dy(image)?.mean_keepdim(1)?.neg()?.exp()?;
    let sx = (dx(disp)? * wx)?.mean_all()?;
    let sy = (dy(disp)? * wy)?.mean_all()?;
    Ok((sx + sy)?)
}
