#![doc = include_str!("../README.md")]

mod error;
mod filter;
mod float;
mod image;
mod intrinsics;
mod keyframes;
pub mod npy;
mod resize;
mod rng;

pub use error::{BaseError, Result};
pub use filter::{gaussian_blur_plane, gaussian_kernel};
pub use float::Float;
pub use image::Image;
pub use intrinsics::Intrinsics;
pub use keyframes::{Triplet, keyframes_by_distance, travelled_distance, triplets};
pub use resize::{Tap, bilinear_taps, resize_bilinear_plane, resize_plane_with_taps};
pub use rng::{RngState, SeededRng};
