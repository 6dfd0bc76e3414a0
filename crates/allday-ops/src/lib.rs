#![doc = include_str!("../README.md")]

mod activation;
mod backward;
mod batch_norm;
mod channel_min;
pub mod check;
mod conv;
mod conv_batch_norm;
mod conv_direct;
mod conv_kernels;
mod cpu;
mod error;
mod filter;
mod finite_mean;
mod matmul;
mod pad;
pub mod photometric;
mod plane;
mod policy;
mod pool;
mod real;
mod resize;
mod rng;
pub mod sample;
pub mod ssim;
pub mod warp;

pub use activation::{elu, elu_composed};
pub use backward::backward;
pub use batch_norm::{
    BatchNormOutput, NormStats, batch_norm2d, batch_norm2d_add_relu, batch_norm2d_add_relu_composed,
    batch_norm2d_composed,
};
pub use channel_min::{min_over_channels, min_over_channels_composed};
pub use conv::{ConvPadding, ConvSpec, conv2d, conv2d_composed, conv2d_elu, conv2d_elu_composed};
pub use conv_batch_norm::{conv2d_batch_norm, conv2d_batch_norm_composed};
pub use error::{OpsError, Result};
pub use filter::{gaussian_blur_plane, gaussian_kernel};
pub use finite_mean::{mean_of_finite, mean_of_finite_composed};
pub use pad::{reflection_pad2d, reflection_pad2d_composed};
pub use policy::{
    ConvTiling, CpuFeatures, DirectIsa, KernelPolicy, ParsePolicyError, PatchGradLayout, Preference, use_fused_kernels,
};
pub use pool::{MaxPool2d, max_pool2d, max_pool2d_composed};
pub use real::Real;
pub use resize::{
    Tap, bilinear_taps, resize_bilinear, resize_bilinear_composed, resize_bilinear_plane, upsample_nearest,
    upsample_nearest_composed,
};
pub use rng::{RngState, SeededRng};
pub use sample::Padding;
