//! The photometric side of self-supervised depth: Monodepth2's SSIM (a fused CPU op with
//! a composed reference), the SSIM + L1 photometric error, the per-pixel minimum
//! reprojection with auto-masking, the masked mean of the paper's Eq. 1, and edge-aware
//! disparity smoothness.
//!
//! ```
//! use allday_ops::SeededRng;
//! use allday_photometric::{edge_aware_smoothness, mean_of_finite, min_reprojection, photometric_error, SSIM_WEIGHT};
//! use candle_core::{DType, Device};
//!
//! let dev = Device::Cpu;
//! let mut rng = SeededRng::new(0);
//! let target = rng.uniform((2, 3, 16, 24), 0.0, 1.0, DType::F32, &dev)?;
//! let warped = rng.uniform((2, 3, 16, 24), 0.0, 1.0, DType::F32, &dev)?;
//! let source = rng.uniform((2, 3, 16, 24), 0.0, 1.0, DType::F32, &dev)?;
//! let reproj = photometric_error(&warped, &target, SSIM_WEIGHT)?;
//! let ident = photometric_error(&source, &target, SSIM_WEIGHT)?;
//! let best = min_reprojection(&[reproj], &[ident], &mut rng)?;
//! let disp = rng.uniform((2, 1, 16, 24), 0.1, 1.0, DType::F32, &dev)?;
//! let loss = (mean_of_finite(&best.loss)? + (edge_aware_smoothness(&disp, &target)? * 1e-3)?)?;
//! assert!(loss.to_scalar::<f32>()?.is_finite());
//! # Ok::<(), allday_photometric::PhotometricError>(())
//! ```

mod error;
mod min_reprojection;
mod smoothness;
mod ssim;

pub use error::{PhotometricError, Result};
pub use min_reprojection::{MinReprojection, TIE_BREAK_STD, invalid_to_infinity, mean_of_finite, min_reprojection};
pub use smoothness::edge_aware_smoothness;
pub use ssim::{SSIM_WEIGHT, photometric_error, ssim_loss, ssim_loss_composed};
