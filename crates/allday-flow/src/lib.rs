#![doc = include_str!("../README.md")]

mod apply;
mod color;
mod error;
mod sparsity;

pub use apply::{add_flow_to_coords, endpoint_error, upsample_flow};
pub use color::{color_wheel, color_wheel_legend, flow_color, flow_to_image};
pub use error::{FlowError, Result};
pub use sparsity::{SPARSITY_EPS, SparsityReduction, sparsity_loss, sparsity_loss_reduced};
