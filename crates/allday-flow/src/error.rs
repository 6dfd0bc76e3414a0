//! The crate's error type.

/// Errors of `allday-flow`.
#[derive(Debug, thiserror::Error)]
pub enum FlowError {
    /// A bad argument (named in the message) or an error from an `allday-ops` kernel.
    #[error(transparent)]
    Ops(#[from] allday_ops::OpsError),
    /// An error raised by candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

/// `Result` with [`FlowError`].
pub type Result<T> = std::result::Result<T, FlowError>;
