//! **allday** — self-supervised monocular depth and ego-motion that works by day and by
//! night: a Monodepth2 baseline plus the three repairs of the photometric loss of
//! *When the Sun Goes Down* (Vankadari et al., CoRL 2022) — a per-pixel lighting-change
//! transform, a residual flow for moving objects and blur, and denoised loss images.
//!
//! This root crate holds three jobs, and the `allday` binary (`src/bin/allday`, one module
//! per subcommand) on top of them:
//!
//! - **the trainer**: [`config`] -> [`data`] -> [`denoised`] -> [`method`] (the loss) ->
//!   [`optim`] -> [`train`] (one step) -> [`run`] (epochs, checkpoints, validation, the
//!   [`average`] of the weights) -> [`session`];
//! - **evaluation and prediction**: [`evaluate`] (a model or another method's maps on a
//!   dataset, beside constant depth and the layout prior), [`predict`];
//! - **experiment workflows**: [`workflow`] (the quick-start, the ablation, the RobotCar and
//!   KITTI preparation steps, their reports).
//!
//! It re-exports the crates it composes:
//!
//! | module | crate | what |
//! |---|---|---|
//! | [`base`] | `allday-base` | the candle-free foundation: seeded RNG, `.npy`, pinhole intrinsics, keyframes and triplets, host plane kernels |
//! | [`ops`] | `allday-ops` | fused differentiable ops candle lacks (padding, pooling, resizing, sampler and SSIM kernels), random tensors |
//! | [`geometry`] | `allday-geometry` | camera tensors, SE(3), back-projection / projection, bilinear sampler, reconstruction |
//! | [`photometric`] | `allday-photometric` | SSIM, photometric error, min reprojection + auto-mask, smoothness |
//! | [`lighting`] | `allday-lighting` | the lighting-change model (affine / scale-only) |
//! | [`flow`] | `allday-flow` | residual-flow sparsity loss, upsampling, colour rendering |
//! | [`metrics`] | `allday-eval` | depth metrics, ATE and the evaluation protocols (RobotCar, KITTI) |
//! | [`nets`] | `allday-nets` | ResNet encoders, depth / pose decoders, MotionNet with flow and lighting heads |
//! | [`denoise`] | `allday-denoise` | Neighbor2Neighbor denoising of the loss images (training and frozen inference) |
//! | [`synth`] | `allday-synth` | the synthetic all-day benchmark with exact depth, pose, flow and lighting change |
//! | [`robotcar`] | `allday-robotcar` | Oxford RobotCar read in place: demosaic, undistortion, poses, splits, LiDAR ground truth |
//! | [`kitti`] | `allday-kitti` | KITTI raw read in place: calibration, Velodyne, split lists, ground truth as Monodepth2 exports it |
//!
//! ```
//! use allday::geometry::IntrinsicsTensors;
//! use allday::{geometry, photometric};
//! use candle_core::{DType, Device, Tensor};
//!
//! let dev = Device::Cpu;
//! let cam = geometry::Intrinsics::new(100.0, 100.0, 15.5, 7.5, 32, 16)?;
//! let img = Tensor::rand(0f32, 1., (1, 3, 16, 32), &dev)?;
//! let depth = Tensor::full(5f32, (1, 1, 16, 32), &dev)?;
//! let identity = Tensor::eye(4, DType::F32, &dev)?.unsqueeze(0)?;
//! let rec = geometry::reconstruct(&img, &depth, &cam.to_tensor(1, &dev)?, &cam.inverse_to_tensor(1, &dev)?,
//!                                 &identity, None, geometry::Padding::Border)?;
//! let err = photometric::photometric_error(&rec.image, &img, photometric::SSIM_WEIGHT)?;
//! assert!(err.max_all()?.to_scalar::<f32>()? < 1e-4); // the identity warp reproduces the image
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod allocator;
pub mod average;
pub mod checkpoint;
pub mod config;
pub mod data;
pub mod denoised;
pub mod device;
mod error;
pub mod evaluate;
pub mod method;
pub mod optim;
pub mod plot;
pub mod predict;
pub mod run;
pub mod session;
pub mod threads;
pub mod train;
pub mod workflow;

pub use error::{AlldayError, Result};

pub use allday_base as base;
pub use allday_denoise as denoise;
pub use allday_eval as metrics;
pub use allday_flow as flow;
pub use allday_geometry as geometry;
pub use allday_kitti as kitti;
pub use allday_lighting as lighting;
pub use allday_nets as nets;
pub use allday_ops as ops;
pub use allday_photometric as photometric;
pub use allday_robotcar as robotcar;
pub use allday_synth as synth;
