//! The photometric loss kernels: SSIM and the SSIM + L1 error.

pub mod photometric;
pub mod ssim;
