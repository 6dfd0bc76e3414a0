//! The float element types the fused kernels are written for (f32 and f64).

use candle_core::WithDType;

/// A float element type of the fused CPU kernels: f32 for training, f64 for verification.
pub trait Real:
    WithDType
    + num_traits::Float
    + num_traits::AsPrimitive<usize>
    + num_traits::AsPrimitive<u32>
    + num_traits::AsPrimitive<f64>
    + std::iter::Sum
    + Send
    + Sync
{
}
impl Real for f32 {}
impl Real for f64 {}

/// `v` clamped to `[lo, hi]` (NaN stays NaN).
#[inline]
pub(crate) fn clamp<T: Real>(v: T, lo: T, hi: T) -> T {
    num_traits::Float::min(num_traits::Float::max(v, lo), hi)
}
