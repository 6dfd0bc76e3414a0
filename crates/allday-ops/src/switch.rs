//! The switch between the fused CPU kernels of the networks and the loss (convolution,
//! batch norm, ELU, photometric error, warp, channel minimum, finite mean) and their
//! composed references from candle's own ops.
//!
//! On by default; `ALLDAY_FAST_KERNELS=0` in the environment, [`set_fast_kernels`] for the
//! process, or [`with_fast_kernels`] for one closure on the calling thread turn it off.
//! Non-CPU devices always take the composed path.

use std::cell::Cell;
use std::sync::atomic::{AtomicU8, Ordering};

/// 0 = not read yet, 1 = on, 2 = off.
static PROCESS: AtomicU8 = AtomicU8::new(0);

thread_local! {
    /// A per-thread override set by [`with_fast_kernels`].
    static OVERRIDE: Cell<Option<bool>> = const { Cell::new(None) };
}

/// Turns the fused CPU kernels on or off for the whole process.
pub fn set_fast_kernels(on: bool) {
    PROCESS.store(if on { 1 } else { 2 }, Ordering::Relaxed);
}

/// Whether the calling thread dispatches to the fused CPU kernels.
pub fn fast_kernels_enabled() -> bool {
    if let Some(on) = OVERRIDE.with(Cell::get) {
        return on;
    }
    match PROCESS.load(Ordering::Relaxed) {
        0 => {
            let on = std::env::var("ALLDAY_FAST_KERNELS").map_or(true, |v| v != "0");
            set_fast_kernels(on);
            on
        }
        v => v == 1,
    }
}

/// Runs `f` with the fused kernels on or off for calls made on this thread (the choice is
/// made where an op is called, so work the op hands to other threads follows it), then
/// restores the previous setting, also if `f` panics.
///
/// ```
/// use allday_ops::{fast_kernels_enabled, with_fast_kernels};
/// assert!(!with_fast_kernels(false, fast_kernels_enabled));
/// ```
pub fn with_fast_kernels<R>(on: bool, f: impl FnOnce() -> R) -> R {
    struct Restore(Option<bool>);
    impl Drop for Restore {
        fn drop(&mut self) {
            OVERRIDE.with(|o| o.set(self.0));
        }
    }
    let _restore = Restore(OVERRIDE.with(|o| o.replace(Some(on))));
    f()
}

/// A process-wide kernel choice for tests and experiments: forced on, forced off, or left
/// to the measured rule (`None`). Read from the environment variable `var` on first use
/// (`on` / `off` force it; anything else, or unset, leaves the rule), unless set first.
pub(crate) struct ForcedChoice {
    /// 0 = not read yet, 1 = the rule, 2 = off, 3 = on.
    code: AtomicU8,
    var: &'static str,
    on: &'static str,
    off: &'static str,
}

impl ForcedChoice {
    pub(crate) const fn new(var: &'static str, on: &'static str, off: &'static str) -> Self {
        ForcedChoice { code: AtomicU8::new(0), var, on, off }
    }

    pub(crate) fn set(&self, choice: Option<bool>) {
        let code = match choice {
            None => 1,
            Some(false) => 2,
            Some(true) => 3,
        };
        self.code.store(code, Ordering::Relaxed);
    }

    pub(crate) fn get(&self) -> Option<bool> {
        let code = match self.code.load(Ordering::Relaxed) {
            0 => {
                let choice = match std::env::var(self.var) {
                    Ok(v) if v == self.on => Some(true),
                    Ok(v) if v == self.off => Some(false),
                    _ => None,
                };
                self.set(choice);
                self.code.load(Ordering::Relaxed)
            }
            c => c,
        };
        match code {
            2 => Some(false),
            3 => Some(true),
            _ => None,
        }
    }
}
