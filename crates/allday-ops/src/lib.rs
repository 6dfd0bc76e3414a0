#![doc = include_str!("../README.md")]

mod convolution;
mod error;
mod layers;
mod losses;
mod normalisation;
mod runtime;
mod sampling;

// The ops grouped by family; each module keeps its flat name inside the crate
// (`crate::conv`) and the public ones outside it (`allday_ops::sample`).
use convolution::{conv, conv_batch_norm, conv_direct, conv_kernels, matmul};
use layers::{activation, channel_min, finite_mean, pool};
pub use losses::{photometric, ssim};
use normalisation::batch_norm;
pub use runtime::check;
use runtime::{backward, cpu, plane, policy, real, rng};
use sampling::{pad, resize};
pub use sampling::{sample, warp};

pub use activation::{elu, elu_composed};
pub use allday_base::{
    RngState, SeededRng, Tap, bilinear_taps, gaussian_blur_plane, gaussian_kernel, resize_bilinear_plane,
};
pub use backward::backward;
pub use batch_norm::{
    BatchNormOutput, NormStats, batch_norm2d, batch_norm2d_add_relu, batch_norm2d_add_relu_composed,
    batch_norm2d_composed,
};
pub use channel_min::{min_over_channels, min_over_channels_composed};
pub use conv::{ConvPadding, ConvSpec, conv2d, conv2d_composed, conv2d_elu, conv2d_elu_composed};
pub use conv_batch_norm::{conv2d_batch_norm, conv2d_batch_norm_composed};
pub use error::{OpsError, Result};
pub use finite_mean::{mean_of_finite, mean_of_finite_composed};
pub use pad::{reflection_pad2d, reflection_pad2d_composed};
pub use policy::{
    ConvTiling, CpuFeatures, DirectIsa, KernelPolicy, ParsePolicyError, PatchGradLayout, Preference, use_fused_kernels,
};
pub use pool::{MaxPool2d, max_pool2d, max_pool2d_composed};
pub use real::Real;
pub use resize::{resize_bilinear, resize_bilinear_composed, upsample_nearest, upsample_nearest_composed};
pub use rng::RandomTensors;
pub use sample::Padding;
