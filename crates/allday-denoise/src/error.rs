//! The crate's error type.

use std::path::PathBuf;

/// Errors of `allday-denoise`.
#[derive(Debug, thiserror::Error)]
pub enum DenoiseError {
    /// A bad argument or configuration value; the message names it.
    #[error("`{arg}`: {reason}")]
    Invalid {
        /// The argument or configuration key.
        arg: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A file or folder that cannot be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The system's error.
        #[source]
        source: std::io::Error,
    },
    /// An image that cannot be decoded, encoded or written.
    #[error("{}: {source}", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// The codec's error.
        #[source]
        source: image::ImageError,
    },
    /// A file that is not what it should be (the reason says why).
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// An error from the parameters and layers (a checkpoint that does not fit).
    #[error(transparent)]
    Layers(#[from] allday_layers::LayersError),
    /// An error from an `allday-ops` kernel.
    #[error(transparent)]
    Ops(#[from] allday_ops::OpsError),
    /// An error raised by candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

impl DenoiseError {
    pub(crate) fn invalid(arg: &'static str, reason: impl Into<String>) -> Self {
        DenoiseError::Invalid { arg, reason: reason.into() }
    }

    pub(crate) fn file(path: &std::path::Path, reason: impl std::fmt::Display) -> Self {
        DenoiseError::File { path: path.to_path_buf(), reason: reason.to_string() }
    }

    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        DenoiseError::Io { path: path.to_path_buf(), source }
    }
}

impl From<allday_base::BaseError> for DenoiseError {
    /// Keeps the kind: an image, file or argument error of allday-base stays one here.
    fn from(e: allday_base::BaseError) -> Self {
        match e {
            allday_base::BaseError::Invalid { arg, reason } => DenoiseError::Invalid { arg, reason },
            allday_base::BaseError::Io { path, source } => DenoiseError::Io { path, source },
            allday_base::BaseError::Image { path, source } => DenoiseError::Image { path, source: *source },
            allday_base::BaseError::File { path, reason } => DenoiseError::File { path, reason },
        }
    }
}

/// `Result` with [`DenoiseError`].
pub type Result<T> = std::result::Result<T, DenoiseError>;
