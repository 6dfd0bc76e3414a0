//! Plain f32 image planes and the Gaussian filter on them (no tensors).

pub(crate) mod filter;
pub(crate) mod plane;
