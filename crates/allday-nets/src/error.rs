//! The crate's error type.

use std::path::PathBuf;

/// Errors of `allday-nets`.
#[derive(Debug, thiserror::Error)]
pub enum NetsError {
    /// A bad argument (named in the message) or an error from an `allday-ops` kernel.
    #[error(transparent)]
    Ops(#[from] allday_ops::OpsError),
    /// A checkpoint that cannot be read or does not fit the network.
    #[error("checkpoint {}: {reason}", path.display())]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong (missing or mis-shaped tensors are listed by name).
        reason: String,
    },
    /// An error from the lighting parametrisation.
    #[error(transparent)]
    Lighting(#[from] allday_lighting::LightingError),
    /// An error raised by candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

impl NetsError {
    pub(crate) fn invalid(arg: &'static str, reason: impl Into<String>) -> Self {
        NetsError::Ops(allday_ops::OpsError::invalid(arg, reason))
    }
}

impl From<allday_layers::LayersError> for NetsError {
    fn from(e: allday_layers::LayersError) -> Self {
        match e {
            allday_layers::LayersError::Ops(e) => NetsError::Ops(e),
            allday_layers::LayersError::Checkpoint { path, reason } => NetsError::Checkpoint { path, reason },
            allday_layers::LayersError::Candle(e) => NetsError::Candle(e),
        }
    }
}

/// `Result` with [`NetsError`].
pub type Result<T> = std::result::Result<T, NetsError>;
