#![doc = include_str!("../README.md")]

mod error;
mod min_reprojection;
mod smoothness;
mod ssim;

pub use error::{PhotometricError, Result};
pub use min_reprojection::{MinReprojection, TIE_BREAK_STD, invalid_to_infinity, mean_of_finite, min_reprojection};
pub use smoothness::{edge_aware_second_order_smoothness, edge_aware_smoothness};
pub use ssim::{SSIM_WEIGHT, photometric_error, photometric_error_composed, ssim_loss, ssim_loss_composed};
