//! Sampling and warping: the bilinear sampler, the warp coordinates, resizing, reflection padding.

pub(crate) mod pad;
pub(crate) mod resize;
pub mod sample;
pub mod warp;
