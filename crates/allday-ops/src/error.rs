//! The error type shared by the allday crates for bad arguments.

use candle_core::DType;

/// Errors from `allday-ops`: bad arguments (named) and errors from candle.
#[derive(Debug, thiserror::Error)]
pub enum OpsError {
    /// A tensor argument has the wrong rank or shape.
    #[error("argument `{arg}`: expected shape {expected}, got {got:?}")]
    Shape {
        /// Name of the offending argument.
        arg: &'static str,
        /// What was expected, in words (e.g. `[B,3,H,W]`).
        expected: String,
        /// The shape that was passed.
        got: Vec<usize>,
    },
    /// A tensor argument has a dtype the op does not support.
    #[error("argument `{arg}`: expected dtype f32 (or f64 for verification), got {got:?}")]
    DType {
        /// Name of the offending argument.
        arg: &'static str,
        /// The dtype that was passed.
        got: DType,
    },
    /// Any other invalid argument value (empty tensor, NaN, out-of-range parameter, ...).
    #[error("argument `{arg}`: {reason}")]
    Invalid {
        /// Name of the offending argument.
        arg: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// An error raised by candle itself.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A file error of allday-base's host code (its argument errors become [`OpsError::Invalid`]).
    #[error(transparent)]
    Base(allday_base::BaseError),
}

/// `Result` with [`OpsError`].
pub type Result<T> = std::result::Result<T, OpsError>;

impl From<allday_base::BaseError> for OpsError {
    /// An argument error stays one, so callers match [`OpsError::Invalid`] whichever crate
    /// checked the argument.
    fn from(e: allday_base::BaseError) -> Self {
        match e {
            allday_base::BaseError::Invalid { arg, reason } => OpsError::Invalid { arg, reason },
            other => OpsError::Base(other),
        }
    }
}

impl OpsError {
    /// Shorthand for [`OpsError::Invalid`].
    pub fn invalid(arg: &'static str, reason: impl Into<String>) -> Self {
        OpsError::Invalid { arg, reason: reason.into() }
    }
}
