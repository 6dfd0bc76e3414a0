//! SSIM loss (Monodepth2's 3x3 variant) and the photometric error built on it.

use crate::error::{PhotometricError, Result};
use allday_ops::ssim::{SSIM_C1, SSIM_C2};
use allday_ops::{OpsError, check, reflection_pad2d_composed};
use candle_core::Tensor;

fn validate_pair(x: &Tensor, y: &Tensor, x_name: &'static str, y_name: &'static str) -> Result<()> {
    let d = check::tensor(x, x_name, 4, "[B,C,H,W]")?;
    if d[2] < 2 || d[3] < 2 {
        return Err(PhotometricError::invalid(x_name, format!("needs H, W >= 2 for reflection padding, got {d:?}")));
    }
    check::tensor(y, y_name, 4, "[B,C,H,W]")?;
    if y.dims() != d {
        return Err(OpsError::Shape {
            arg: y_name,
            expected: format!("{d:?} (shape of `{x_name}`)"),
            got: y.dims().to_vec(),
        }
        .into());
    }
    check::same_dtype(x, y, y_name)?;
    Ok(())
}

/// Per-pixel, per-channel SSIM loss `clamp((1 - SSIM(x, y)) / 2, 0, 1)` -> `[B,C,H,W]`,
/// with Monodepth2's definition: reflection padding 1, 3x3 mean window,
/// `C1 = 0.01^2`, `C2 = 0.03^2`. Differentiable w.r.t. both inputs. Fused multi-threaded
/// kernel on CPU, [`ssim_loss_composed`] elsewhere.
///
/// ```
/// use candle_core::{Device, Tensor};
/// let x = Tensor::rand(0f32, 1., (1, 3, 8, 8), &Device::Cpu)?;
/// let same = allday_photometric::ssim_loss(&x, &x)?;
/// assert!(same.abs()?.max_all()?.to_scalar::<f32>()? < 1e-6);
/// # Ok::<(), allday_photometric::PhotometricError>(())
/// ```
pub fn ssim_loss(x: &Tensor, y: &Tensor) -> Result<Tensor> {
    validate_pair(x, y, "x", "y")?;
    if allday_ops::use_fused_kernels(x.device()) {
        Ok(allday_ops::ssim::ssim_loss(x, y)?)
    } else {
        ssim_loss_composed(x, y)
    }
}

/// 3x3 mean of a padded `[B,C,H+2,W+2]` tensor -> `[B,C,H,W]` from shifted slices.
fn box3(p: &Tensor, h: usize, w: usize) -> Result<Tensor> {
    let rows = ((p.narrow(3, 0, w)? + p.narrow(3, 1, w)?)? + p.narrow(3, 2, w)?)?;
    let s = ((rows.narrow(2, 0, h)? + rows.narrow(2, 1, h)?)? + rows.narrow(2, 2, h)?)?;
    Ok((s / 9.0)?)
}

/// Reference SSIM loss composed from candle primitives (any device): the same contract
/// as [`ssim_loss`], written as Monodepth2's module is.
pub fn ssim_loss_composed(x: &Tensor, y: &Tensor) -> Result<Tensor> {
    validate_pair(x, y, "x", "y")?;
    let (_, _, h, w) = x.dims4()?;
    let (px, py) = (reflection_pad2d_composed(x, 1)?, reflection_pad2d_composed(y, 1)?);
    let mu_x = box3(&px, h, w)?;
    let mu_y = box3(&py, h, w)?;
    let sigma_x = (box3(&px.sqr()?, h, w)? - mu_x.sqr()?)?;
    let sigma_y = (box3(&py.sqr()?, h, w)? - mu_y.sqr()?)?;
    let sigma_xy = (box3(&(&px * &py)?, h, w)? - (&mu_x * &mu_y)?)?;
    let n = ((&mu_x * &mu_y)?.affine(2.0, SSIM_C1)? * sigma_xy.affine(2.0, SSIM_C2)?)?;
    let d = ((mu_x.sqr()? + mu_y.sqr()?)?.affine(1.0, SSIM_C1)? * (sigma_x + sigma_y)?.affine(1.0, SSIM_C2)?)?;
    Ok((n / d)?.affine(-0.5, 0.5)?.clamp(0.0, 1.0)?)
}

/// Monodepth2's SSIM weight in the photometric error.
pub const SSIM_WEIGHT: f64 = 0.85;

/// The per-pixel photometric error
/// `alpha * mean_c(ssim_loss(pred, target)) + (1 - alpha) * mean_c(|pred - target|)`
/// -> `[B,1,H,W]` (Monodepth2 and the paper use `alpha = 0.85`, [`SSIM_WEIGHT`]).
/// Differentiable w.r.t. both inputs. One fused multi-threaded kernel on CPU (unless the
/// [`allday_ops::KernelPolicy`] asks for the composed references), [`photometric_error_composed`] elsewhere.
///
/// ```
/// use candle_core::{Device, Tensor};
/// let x = Tensor::rand(0f32, 1., (2, 3, 8, 8), &Device::Cpu)?;
/// let e = allday_photometric::photometric_error(&x, &(&x + 0.5)?, allday_photometric::SSIM_WEIGHT)?;
/// assert_eq!(e.dims(), &[2, 1, 8, 8]);
/// # Ok::<(), allday_photometric::PhotometricError>(())
/// ```
pub fn photometric_error(pred: &Tensor, target: &Tensor, alpha: f64) -> Result<Tensor> {
    validate_error_args(pred, target, alpha)?;
    if allday_ops::use_fused_kernels(pred.device()) {
        Ok(allday_ops::photometric::photometric_error(pred, target, alpha)?)
    } else {
        photometric_error_composed(pred, target, alpha)
    }
}

fn validate_error_args(pred: &Tensor, target: &Tensor, alpha: f64) -> Result<()> {
    validate_pair(pred, target, "pred", "target")?;
    if !(0.0..=1.0).contains(&alpha) {
        return Err(PhotometricError::invalid("alpha", format!("must lie in [0, 1], got {alpha}")));
    }
    Ok(())
}

/// Reference photometric error composed from candle primitives (any device): the same
/// contract as [`photometric_error`], written as Monodepth2's `compute_reprojection_loss`
/// (except that `|x|`'s gradient at 0 is candle's +1, not 0).
pub fn photometric_error_composed(pred: &Tensor, target: &Tensor, alpha: f64) -> Result<Tensor> {
    validate_error_args(pred, target, alpha)?;
    let l1 = (pred - target)?.abs()?.mean_keepdim(1)?;
    if alpha == 0.0 {
        return Ok(l1);
    }
    let ssim = ssim_loss(pred, target)?.mean_keepdim(1)?;
    Ok((ssim.affine(alpha, 0.0)? + l1.affine(1.0 - alpha, 0.0)?)?)
}
