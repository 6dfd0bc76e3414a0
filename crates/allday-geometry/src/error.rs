//! The crate's error type.

/// Errors of `allday-geometry`.
#[derive(Debug, thiserror::Error)]
pub enum GeometryError {
    /// A bad argument (named in the message) or an error from an `allday-ops` kernel.
    #[error(transparent)]
    Ops(#[from] allday_ops::OpsError),
    /// An error raised by candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A file error of allday-base (a `.npy` file read through the re-exported `npy`).
    #[error(transparent)]
    Base(allday_base::BaseError),
}

impl From<allday_base::BaseError> for GeometryError {
    /// An argument error stays one (as [`GeometryError::Ops`]); a file error is kept whole.
    fn from(e: allday_base::BaseError) -> Self {
        match e {
            allday_base::BaseError::Invalid { arg, reason } => GeometryError::invalid(arg, reason),
            other => GeometryError::Base(other),
        }
    }
}

impl GeometryError {
    /// A bad argument value.
    pub fn invalid(arg: &'static str, reason: impl Into<String>) -> Self {
        GeometryError::Ops(allday_ops::OpsError::invalid(arg, reason))
    }
}

/// `Result` with [`GeometryError`].
pub type Result<T> = std::result::Result<T, GeometryError>;
