//! The float element types of the host kernels (f32 for data, f64 for verification).

/// A float element type of the host kernels.
pub trait Float: num_traits::Float + std::ops::AddAssign + std::iter::Sum + Send + Sync + 'static {
    /// `v` in this type (rounded to nearest for f32).
    fn of_f64(v: f64) -> Self;
}

impl Float for f32 {
    fn of_f64(v: f64) -> Self {
        v as f32
    }
}

impl Float for f64 {
    fn of_f64(v: f64) -> Self {
        v
    }
}
