//! The crate's error type.

/// Errors of `allday-base`: a bad argument (named), or a file that cannot be read,
/// written or parsed (named, with the system's error as the source).
#[derive(Debug, thiserror::Error)]
pub enum BaseError {
    /// An invalid argument value (empty plane, NaN, out-of-range parameter, ...).
    #[error("argument `{arg}`: {reason}")]
    Invalid {
        /// Name of the offending argument.
        arg: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// A file that cannot be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The system's error.
        #[source]
        source: std::io::Error,
    },
    /// An image file that cannot be decoded or encoded.
    #[error("{}: {source}", path.display())]
    Image {
        /// The file.
        path: std::path::PathBuf,
        /// The codec's error (boxed: it is large).
        #[source]
        source: Box<image::ImageError>,
    },
    /// A file whose contents are malformed.
    #[error("{}: {reason}", path.display())]
    File {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

impl BaseError {
    /// Shorthand for [`BaseError::Invalid`].
    pub fn invalid(arg: &'static str, reason: impl Into<String>) -> Self {
        BaseError::Invalid { arg, reason: reason.into() }
    }

    pub(crate) fn image(path: &std::path::Path, source: image::ImageError) -> Self {
        BaseError::Image { path: path.to_path_buf(), source: Box::new(source) }
    }
}

/// `Result` with [`BaseError`].
pub type Result<T> = std::result::Result<T, BaseError>;
