#![doc = include_str!("../README.md")]

mod camera;
mod error;
mod projection;
mod reconstruct;
mod sampler;
pub mod se3;

pub use allday_base::{Intrinsics, Triplet, keyframes_by_distance, npy, travelled_distance, triplets};
pub use allday_ops::Padding;
pub use camera::IntrinsicsTensors;
pub use error::{GeometryError, Result};
pub use projection::{
    PROJECTION_EPS, backproject, pixel_grid, project, transformation_from_parameters, warp_coords, warp_coords_composed,
};
pub use reconstruct::{Reconstruction, SUPPORT_TOLERANCE_PX, in_bounds_mask, reconstruct};
pub use sampler::{bilinear_sample, bilinear_sample_composed};
