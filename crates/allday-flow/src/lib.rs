//! Residual flow (paper §3.3): a per-pixel 2-D correction added to the rigid
//! reprojection so that moving objects and motion blur stop breaking the photometric
//! loss. This crate holds what surrounds the decoder: the sparsity loss L_r, upsampling a
//! scale's flow to full resolution, adding it to reprojection coordinates, the end-point
//! error against ground truth and a flow-to-colour rendering.
//!
//! ```
//! use allday_flow::{add_flow_to_coords, flow_to_image, sparsity_loss, upsample_flow};
//! use candle_core::{DType, Device, Tensor};
//!
//! let dev = Device::Cpu;
//! // Scale-1 flow of a 16x24 image: half resolution, pixels of its own scale.
//! let flow1 = Tensor::ones((1, 2, 8, 12), DType::F32, &dev)?;
//! let full = upsample_flow(&flow1, 16, 24)?; // 2 full-resolution pixels each way
//! assert_eq!(full.max_all()?.to_scalar::<f32>()?, 2.0);
//! let coords = Tensor::zeros((1, 16, 24, 2), DType::F32, &dev)?;
//! let moved = add_flow_to_coords(&coords, &full)?;
//! assert_eq!(moved.dims(), &[1, 16, 24, 2]);
//! let loss = sparsity_loss(&[full.clone(), flow1])?;
//! assert!(loss.to_scalar::<f32>()? > 0.0);
//! let picture = flow_to_image(&full, Some(4.0))?;
//! assert_eq!(picture.dimensions(), (24, 16));
//! # Ok::<(), allday_flow::FlowError>(())
//! ```

mod apply;
mod color;
mod error;
mod sparsity;

pub use apply::{add_flow_to_coords, endpoint_error, upsample_flow};
pub use color::{color_wheel_legend, flow_color, flow_to_image};
pub use error::{FlowError, Result};
pub use sparsity::{SPARSITY_EPS, sparsity_loss};
