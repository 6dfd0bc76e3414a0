//! The float element types the fused kernels are written for (f32 and f64).

use candle_core::WithDType;

/// A float element type of the fused CPU kernels: f32 for training, f64 for verification.
pub trait Real:
    WithDType
    + allday_base::Float
    + num_traits::AsPrimitive<usize>
    + num_traits::AsPrimitive<u32>
    + num_traits::AsPrimitive<f64>
{
}
impl Real for f32 {}
impl Real for f64 {}

/// `v` as f32 when `T` is f32 (for kernels written for f32 only); `None` otherwise.
pub(crate) fn as_f32<T: Real>(v: &[T]) -> Option<&[f32]> {
    is_f32::<T>().then(|| {
        // SAFETY: T is f32 (checked), so the cast is an identity.
        #[allow(unsafe_code)]
        unsafe {
            std::slice::from_raw_parts(v.as_ptr().cast::<f32>(), v.len())
        }
    })
}

/// As [`as_f32`], mutably.
pub(crate) fn as_f32_mut<T: Real>(v: &mut [T]) -> Option<&mut [f32]> {
    is_f32::<T>().then(|| {
        // SAFETY: T is f32 (checked), so the cast is an identity.
        #[allow(unsafe_code)]
        unsafe {
            std::slice::from_raw_parts_mut(v.as_mut_ptr().cast::<f32>(), v.len())
        }
    })
}

/// An f32 kernel's result as `Vec<T>` when `T` is f32; `None` otherwise.
pub(crate) fn from_f32_vec<T: Real>(v: Vec<f32>) -> Option<Vec<T>> {
    is_f32::<T>().then(|| {
        let mut v = std::mem::ManuallyDrop::new(v);
        // SAFETY: T is f32 (checked): the same allocation, length and capacity.
        #[allow(unsafe_code)]
        unsafe {
            Vec::from_raw_parts(v.as_mut_ptr().cast::<T>(), v.len(), v.capacity())
        }
    })
}

/// Whether `T` is f32.
pub(crate) fn is_f32<T: 'static>() -> bool {
    std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>()
}

/// `v` clamped to `[lo, hi]` (NaN stays NaN).
#[inline]
pub(crate) fn clamp<T: Real>(v: T, lo: T, hi: T) -> T {
    num_traits::Float::min(num_traits::Float::max(v, lo), hi)
}
