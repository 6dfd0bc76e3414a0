//! Differentiable tensor ops that candle 0.11 lacks or gets wrong, each with a fused,
//! multi-threaded CPU kernel and a hand-written backward, next to a composed reference
//! path built from candle primitives that runs on any device.
//!
//! | op | fused (CPU) | composed reference |
//! |---|---|---|
//! | reflection padding | [`reflection_pad2d`] | [`reflection_pad2d_composed`] |
//! | max-pool with padding (ResNet stem 3x3/2/1) | [`max_pool2d`] | [`max_pool2d_composed`] |
//! | nearest upsampling, accumulating backward | [`upsample_nearest`] | [`upsample_nearest_composed`] |
//! | bilinear resize, `align_corners = false` | [`resize_bilinear`] | [`resize_bilinear_composed`] |
//! | bilinear sampler (kernel only) | [`sample::sample_fused`] | in `allday-geometry` |
//! | SSIM loss (kernel only) | [`ssim::ssim_loss_fused`] | in `allday-photometric` |
//!
//! The public functions pick the fused kernel when the tensor lives on the CPU and the
//! composed path elsewhere; tests hold the two equal and both equal to PyTorch. Every
//! device-specific line of the workspace lives in this crate. [`SeededRng`] replaces
//! candle's unseedable CPU `randn`.
//!
//! Kernels accept f32 (training) and f64 (finite-difference verification).
//!
//! ```
//! use allday_ops::{max_pool2d, reflection_pad2d, resize_bilinear, upsample_nearest, MaxPool2d, SeededRng};
//! use candle_core::{DType, Device, Var};
//!
//! let mut rng = SeededRng::new(7);
//! let x = Var::from_tensor(&rng.uniform((1, 3, 8, 10), 0.0, 1.0, DType::F32, &Device::Cpu)?)?;
//! let y = max_pool2d(&reflection_pad2d(x.as_tensor(), 1)?, MaxPool2d::RESNET_STEM)?;
//! let y = resize_bilinear(&upsample_nearest(&y, 2)?, 8, 10)?;
//! let grads = y.sum_all()?.backward()?;
//! assert_eq!(grads.get(x.as_tensor()).map(|g| g.dims().to_vec()), Some(vec![1, 3, 8, 10]));
//! # Ok::<(), allday_ops::OpsError>(())
//! ```

pub mod check;
mod cpu;
mod error;
mod pad;
mod plane;
mod pool;
mod real;
mod resize;
mod rng;
pub mod sample;
pub mod ssim;

pub use error::{OpsError, Result};
pub use pad::{reflection_pad2d, reflection_pad2d_composed};
pub use pool::{MaxPool2d, max_pool2d, max_pool2d_composed};
pub use real::Real;
pub use resize::{
    Tap, bilinear_taps, resize_bilinear, resize_bilinear_composed, resize_bilinear_plane, upsample_nearest,
    upsample_nearest_composed,
};
pub use rng::{RngState, SeededRng};
pub use sample::Padding;
