//! The crate's error type.

use std::path::PathBuf;

/// Errors of `allday-layers`.
#[derive(Debug, thiserror::Error)]
pub enum LayersError {
    /// A bad argument (named in the message) or an error from an `allday-ops` kernel.
    #[error(transparent)]
    Ops(#[from] allday_ops::OpsError),
    /// A checkpoint that cannot be read or does not fit the parameters.
    #[error("checkpoint {}: {reason}", path.display())]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong (missing or mis-shaped tensors are listed by name).
        reason: String,
    },
    /// An error raised by candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

impl LayersError {
    pub(crate) fn invalid(arg: &'static str, reason: impl Into<String>) -> Self {
        LayersError::Ops(allday_ops::OpsError::invalid(arg, reason))
    }
}

/// `Result` with [`LayersError`].
pub type Result<T> = std::result::Result<T, LayersError>;
