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
    /// A file that cannot be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The system's error.
        #[source]
        source: std::io::Error,
    },
    /// A file whose contents are malformed.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

impl From<allday_base::BaseError> for GeometryError {
    /// Keeps the kind: an argument error stays one (as [`GeometryError::Ops`]), a file
    /// error keeps its path and source.
    fn from(e: allday_base::BaseError) -> Self {
        match e {
            allday_base::BaseError::Invalid { arg, reason } => GeometryError::invalid(arg, reason),
            allday_base::BaseError::Io { path, source } => GeometryError::Io { path, source },
            allday_base::BaseError::File { path, reason } => GeometryError::File { path, reason },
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
