//! Errors of `allday-kitti`: every one names the file (and line) at fault.

use std::path::PathBuf;

/// What went wrong, and where.
#[derive(Debug, thiserror::Error)]
pub enum KittiError {
    /// A file that could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A file whose contents break its format.
    #[error("{path}{}: {reason}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Format {
        /// The file.
        path: PathBuf,
        /// 1-based line, for text files.
        line: Option<usize>,
        /// What is wrong.
        reason: String,
    },
    /// An image that could not be decoded or written.
    #[error("{path}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: image::ImageError,
    },
    /// A bad argument.
    #[error("`{arg}`: {reason}")]
    Invalid {
        /// The argument.
        arg: &'static str,
        /// What is wrong.
        reason: String,
    },
}

impl KittiError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        KittiError::Io { path: path.to_path_buf(), source }
    }

    pub(crate) fn format(path: &std::path::Path, line: Option<usize>, reason: impl Into<String>) -> Self {
        KittiError::Format { path: path.to_path_buf(), line, reason: reason.into() }
    }
}

/// `Result` with [`KittiError`].
pub type Result<T> = std::result::Result<T, KittiError>;
