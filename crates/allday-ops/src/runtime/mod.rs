//! What every op relies on: the kernel policy and its dispatch check, the one CPU-feature probe, the backward pass that hands gradients over, shape checks, the plane-by-plane op plumbing, the float trait and the seeded RNG's tensors.

pub(crate) mod backward;
pub mod check;
pub(crate) mod cpu;
pub(crate) mod plane;
pub(crate) mod policy;
pub(crate) mod real;
pub(crate) mod rng;
