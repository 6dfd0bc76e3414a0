//! Camera geometry for self-supervised depth: pinhole intrinsics with exact resize /
//! crop / flip conventions, SE(3) on the host (nalgebra), and the batched differentiable
//! tensor functions of the training step — back-projection, projection, Monodepth2's
//! pose parametrisation, a fast bilinear sampler and view reconstruction with its
//! in-bounds mask.
//!
//! Conventions: NCHW f32 tensors; pixel centres at integers (x = column, y = row);
//! camera axes x right, y down, z forward; depth is metric z; `T_{a<-b}` (here
//! `a_from_b`) maps points of camera b into camera a.
//!
//! ```
//! use allday_geometry::{Intrinsics, Padding, reconstruct, transformation_from_parameters};
//! use candle_core::{DType, Device, Tensor};
//!
//! let dev = Device::Cpu;
//! let cam = Intrinsics::new(200.0, 200.0, 31.5, 15.5, 64, 32)?;
//! let source = Tensor::rand(0f32, 1., (1, 3, 32, 64), &dev)?;
//! let depth = Tensor::full(10f32, (1, 1, 32, 64), &dev)?;
//! // The source camera sits 0.5 m to the right of the target camera.
//! let aa = Tensor::zeros((1, 3), DType::F32, &dev)?;
//! let t = Tensor::new(&[[-0.5f32, 0., 0.]], &dev)?;
//! let pose = transformation_from_parameters(&aa, &t, false)?;
//! let rec = reconstruct(&source, &depth, &cam.to_tensor(1, &dev)?, &cam.inverse_to_tensor(1, &dev)?,
//!                       &pose, None, Padding::Border)?;
//! // A point at 10 m shifts by fx * 0.5 / 10 = 10 pixels: the last 10 columns leave the image.
//! let valid = rec.mask.sum_all()?.to_scalar::<f32>()?;
//! assert_eq!(valid, (32 * (64 - 10)) as f32);
//! # Ok::<(), allday_geometry::GeometryError>(())
//! ```

mod camera;
mod error;
mod projection;
mod reconstruct;
mod sampler;
pub mod se3;

pub use allday_ops::Padding;
pub use camera::Intrinsics;
pub use error::{GeometryError, Result};
pub use projection::{PROJECTION_EPS, backproject, pixel_grid, project, transformation_from_parameters};
pub use reconstruct::{Reconstruction, in_bounds_mask, reconstruct};
pub use sampler::{bilinear_sample, bilinear_sample_composed};
