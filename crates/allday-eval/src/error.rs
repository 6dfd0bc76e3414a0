//! The crate's error type.

/// Errors of `allday-eval`.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A bad argument value, named.
    #[error("argument `{arg}`: {reason}")]
    Invalid {
        /// The offending argument.
        arg: &'static str,
        /// Why.
        reason: String,
    },
    /// An image has no ground-truth pixel inside the evaluation range.
    #[error("no valid ground-truth pixel in ({min}, {max}] m")]
    NoValidPixels {
        /// Lower bound (exclusive).
        min: f64,
        /// Upper bound (inclusive).
        max: f64,
    },
}

impl EvalError {
    pub(crate) fn invalid(arg: &'static str, reason: impl Into<String>) -> Self {
        EvalError::Invalid { arg, reason: reason.into() }
    }
}

/// `Result` with [`EvalError`].
pub type Result<T> = std::result::Result<T, EvalError>;
