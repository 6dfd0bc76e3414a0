//! Batch normalisation (training statistics and running estimates), fused forward and backward.

pub(crate) mod batch_norm;
