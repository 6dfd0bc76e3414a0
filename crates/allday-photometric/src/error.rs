//! The crate's error type.

/// Errors of `allday-photometric`.
#[derive(Debug, thiserror::Error)]
pub enum PhotometricError {
    /// A bad argument (named in the message) or an error from an `allday-ops` kernel.
    #[error(transparent)]
    Ops(#[from] allday_ops::OpsError),
    /// An error raised by candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

impl PhotometricError {
    /// A bad argument value.
    pub fn invalid(arg: &'static str, reason: impl Into<String>) -> Self {
        PhotometricError::Ops(allday_ops::OpsError::invalid(arg, reason))
    }
}

/// `Result` with [`PhotometricError`].
pub type Result<T> = std::result::Result<T, PhotometricError>;
