//! The differentiable bilinear sampler: PyTorch's `grid_sample(align_corners=True)`
//! with the coordinates in pixels instead of `[-1, 1]`.

use crate::error::Result;
use allday_ops::{OpsError, Padding, check, sample::bilinear_sample as bilinear_sample_kernel};
use candle_core::{DType, Tensor};

fn validate(image: &Tensor, coords: &Tensor) -> Result<()> {
    let i = check::tensor(image, "image", 4, "[B,C,H,W]")?;
    let c = check::tensor(coords, "coords", 4, "[B,Ho,Wo,2]")?;
    if c[0] != i[0] || c[3] != 2 {
        return Err(OpsError::Shape {
            arg: "coords",
            expected: format!("[{},Ho,Wo,2] (batch of `image`)", i[0]),
            got: c.to_vec(),
        }
        .into());
    }
    check::same_dtype(image, coords, "coords")?;
    Ok(())
}

/// Samples `image` `[B,C,H,W]` at `coords` `[B,Ho,Wo,2]` (pixels, x first) -> `[B,C,Ho,Wo]`.
///
/// Pixel centres are at integers, so `coords = (x, y)` reads `image[.., y, x]` exactly at
/// integer positions. [`Padding::Border`] clamps coordinates into the image (and passes
/// no coordinate gradient where it clamps), [`Padding::Zeros`] reads zero outside.
/// Differentiable w.r.t. `image` and `coords`; the gradient of an input that needs none
/// is not computed. Fused multi-threaded kernel on CPU, [`bilinear_sample_composed`]
/// elsewhere.
///
/// ```
/// use allday_geometry::{bilinear_sample, Padding};
/// use candle_core::{Device, Tensor};
/// let img = Tensor::new(&[[[[0f32, 10.], [20., 30.]]]], &Device::Cpu)?;
/// let at = Tensor::new(&[[[[0.5f32, 0.5], [1.0, 0.0]]]], &Device::Cpu)?; // [1,1,2,2]
/// let v = bilinear_sample(&img, &at, Padding::Zeros)?;
/// assert_eq!(v.flatten_all()?.to_vec1::<f32>()?, [15., 10.]);
/// # Ok::<(), allday_geometry::GeometryError>(())
/// ```
pub fn bilinear_sample(image: &Tensor, coords: &Tensor, padding: Padding) -> Result<Tensor> {
    validate(image, coords)?;
    if allday_ops::use_fused_kernels(image.device()) {
        Ok(bilinear_sample_kernel(image, coords, padding)?)
    } else {
        bilinear_sample_composed(image, coords, padding)
    }
}

/// Reference sampler composed from candle primitives (`floor`, `gather`, element-wise
/// ops), differentiable through candle's autograd on any device. Same contract as
/// [`bilinear_sample`], except that at a coordinate exactly on the border the clamp's
/// gradient is split as candle's `clamp` splits ties.
pub fn bilinear_sample_composed(image: &Tensor, coords: &Tensor, padding: Padding) -> Result<Tensor> {
    validate(image, coords)?;
    let (b, c, h, w) = image.dims4()?;
    let (_, ho, wo, _) = coords.dims4()?;
    let n = ho * wo;
    let flat = coords.reshape((b, n, 2))?;
    let (mut x, mut y) = (flat.narrow(2, 0, 1)?.squeeze(2)?, flat.narrow(2, 1, 1)?.squeeze(2)?);
    let (wm1, hm1) = ((w - 1) as f64, (h - 1) as f64);
    if padding == Padding::Border {
        x = x.clamp(0.0, wm1)?;
        y = y.clamp(0.0, hm1)?;
    }
    let (x0, y0) = (x.detach().floor()?, y.detach().floor()?);
    let (fx, fy) = ((&x - &x0)?, (&y - &y0)?);
    let (gx, gy) = (fx.affine(-1.0, 1.0)?, fy.affine(-1.0, 1.0)?);
    let src = image.reshape((b, c, h * w))?;
    let mut out: Option<Tensor> = None;
    for (dx, dy, wt) in
        [(0.0, 0.0, (&gx * &gy)?), (1.0, 0.0, (&fx * &gy)?), (0.0, 1.0, (&gx * &fy)?), (1.0, 1.0, (&fx * &fy)?)]
    {
        let (cx, cy) = ((&x0 + dx)?, (&y0 + dy)?);
        let inside = cx.ge(0.0)?.mul(&cx.le(wm1)?)?.mul(&cy.ge(0.0)?)?.mul(&cy.le(hm1)?)?;
        let idx = (cy.clamp(0.0, hm1)? * w as f64)?.add(&cx.clamp(0.0, wm1)?)?.to_dtype(DType::U32)?;
        let idx = idx.unsqueeze(1)?.broadcast_as((b, c, n))?.contiguous()?;
        let v = src.gather(&idx, 2)?;
        let term = v.broadcast_mul(&(wt * inside.to_dtype(image.dtype())?)?.unsqueeze(1)?)?;
        out = Some(match out {
            None => term,
            Some(acc) => (acc + term)?,
        });
    }
    let out = out.ok_or_else(|| OpsError::invalid("coords", "no taps"))?;
    Ok(out.reshape((b, c, ho, wo))?)
}
