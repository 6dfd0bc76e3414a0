//! candle 0.11 runs its CPU element-wise kernels on a pool of its own (beside rayon's, on
//! which our fused kernels run), whose workers spin 25,000 iterations waiting for the next
//! op before they sleep. On a machine with few cores the spinning worker takes a core from
//! the rayon workers of the fused op that follows: on this project's 2-core machine the
//! ResNet-18 encoder's forward + backward measured 319 ms with the default and 254 ms
//! with the workers parked at once (docs/benchmarks.md). Process-wide state read when
//! candle first runs a parallel op, so the binary and the benches opt in; the library
//! never calls it.

/// The environment variable candle reads for its workers' spin limit. A binary that wants
/// to respect a user's own value checks it before calling [`park_idle_candle_workers`]
/// (the library itself never reads the environment).
pub const CANDLE_SPIN_LIMIT_VAR: &str = "CANDLE_BARRIER_POOL_SPIN_LIMIT";

/// Makes candle's element-wise workers sleep as soon as they are idle (spin limit 0).
/// Has no effect once candle has run a parallel op.
///
/// # Safety
/// Sets an environment variable: no other thread may read or write the environment at the
/// same time. Call it at the start of `main`, before any thread is spawned.
#[allow(unsafe_code)]
pub unsafe fn park_idle_candle_workers() {
    // SAFETY: the caller guarantees that no other thread touches the environment.
    unsafe { std::env::set_var(CANDLE_SPIN_LIMIT_VAR, "0") };
}

/// The process-wide settings for CPU work that the binary, the benches and the timing
/// examples share: [`crate::allocator::retain_freed_memory`] and
/// [`park_idle_candle_workers`].
///
/// # Safety
/// As [`park_idle_candle_workers`]: call it at the start of `main`, before any thread is
/// spawned.
#[allow(unsafe_code)]
pub unsafe fn configure_cpu_process() {
    crate::allocator::retain_freed_memory();
    // SAFETY: forwarded to the caller.
    unsafe { park_idle_candle_workers() };
}
