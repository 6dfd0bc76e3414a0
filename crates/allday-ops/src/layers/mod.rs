//! The small layers and reductions: ELU, max-pooling, the minimum over channels, the mean of finite values.

pub(crate) mod activation;
pub(crate) mod channel_min;
pub(crate) mod finite_mean;
pub(crate) mod pool;
