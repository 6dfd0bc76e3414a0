//! The crate's error type.

/// Errors of `allday-nets`.
#[derive(Debug, thiserror::Error)]
pub enum NetsError {
    /// A bad argument (named in the message) or an error from an `allday-ops` kernel.
    #[error(transparent)]
    Ops(#[from] allday_ops::OpsError),
    /// A checkpoint that cannot be read or written, or does not fit the network
    /// ([`allday_layers::LayersError`]'s checkpoint variants, kept whole; boxed so that
    /// every `Result` above stays small).
    #[error(transparent)]
    Checkpoint(Box<allday_layers::LayersError>),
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
            allday_layers::LayersError::Candle(e) => NetsError::Candle(e),
            checkpoint => NetsError::Checkpoint(Box::new(checkpoint)),
        }
    }
}

/// `Result` with [`NetsError`].
pub type Result<T> = std::result::Result<T, NetsError>;
