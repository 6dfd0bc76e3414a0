//! Monodepth2's edge-aware smoothness of disparity.

use crate::error::Result;
use allday_ops::{OpsError, check};
use candle_core::Tensor;

/// `mean(|dx d| exp(-mean_c |dx I|)) + mean(|dy d| exp(-mean_c |dy I|))` of `disp`
/// `[B,1,H,W]` as given (the caller normalises it, e.g. by its mean) and `image`
/// `[B,C,H,W]` of the same size -> scalar. Needs H, W >= 2.
pub fn edge_aware_smoothness(disp: &Tensor, image: &Tensor) -> Result<Tensor> {
    let [h, w] = validate(disp, image, 2)?;
    let dx = |t: &Tensor| -> Result<Tensor> { Ok((t.narrow(3, 0, w - 1)? - t.narrow(3, 1, w - 1)?)?.abs()?) };
    let dy = |t: &Tensor| -> Result<Tensor> { Ok((t.narrow(2, 0, h - 1)? - t.narrow(2, 1, h - 1)?)?.abs()?) };
    let wx = dx(image)?.mean_keepdim(1)?.neg()?.exp()?;
    let wy = dy(image)?.mean_keepdim(1)?.neg()?.exp()?;
    let sx = (dx(disp)? * wx)?.mean_all()?;
    let sy = (dy(disp)? * wy)?.mean_all()?;
    Ok((sx + sy)?)
}

/// The second-order edge-aware smoothness: `mean(|dxx d| w_x) + mean(|dyy d| w_y)`, with
/// `dxx d = d(x-1) - 2 d(x) + d(x+1)` and `w = exp(-mean_c (|dx I|_left + |dx I|_right) / 2)`
/// at the centre pixel. Disparity is affine in the image coordinates on any plane (road,
/// facade), so this costs nothing on planes where the first-order term
/// ([`edge_aware_smoothness`]) flattens a road's disparity ramp. Not Monodepth2's term (a
/// deviation where the trainer uses it). Needs H, W >= 3.
pub fn edge_aware_second_order_smoothness(disp: &Tensor, image: &Tensor) -> Result<Tensor> {
    let [h, w] = validate(disp, image, 3)?;
    // Along `dim` of length n: first differences (n-1) and second differences (n-2).
    let first = |t: &Tensor, dim: usize, n: usize| -> Result<Tensor> {
        Ok((t.narrow(dim, 1, n - 1)? - t.narrow(dim, 0, n - 1)?)?)
    };
    let term = |dim: usize, n: usize| -> Result<Tensor> {
        let g = first(disp, dim, n)?;
        let dd = (g.narrow(dim, 1, n - 2)? - g.narrow(dim, 0, n - 2)?)?.abs()?;
        let a = first(image, dim, n)?.abs()?.mean_keepdim(1)?;
        let w = ((a.narrow(dim, 0, n - 2)? + a.narrow(dim, 1, n - 2)?)? * -0.5)?.exp()?;
        Ok((dd * w)?.mean_all()?)
    };
    Ok((term(3, w)? + term(2, h)?)?)
}

/// Checks `disp` `[B,1,H,W]` with H, W >= `min` and `image` `[B,C,H,W]` of its size and
/// dtype; returns `[H, W]`.
fn validate(disp: &Tensor, image: &Tensor, min: usize) -> Result<[usize; 2]> {
    let d = check::tensor(disp, "disp", 4, "[B,1,H,W]")?;
    check::dim_eq(d, 1, 1, "disp", "[B,1,H,W]")?;
    if d[2] < min || d[3] < min {
        return Err(OpsError::invalid("disp", format!("needs H, W >= {min}, got {d:?}")).into());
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
    Ok([d[2], d[3]])
}
