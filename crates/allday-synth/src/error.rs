//! The crate's error type.

use std::path::PathBuf;

/// Errors of `allday-synth`.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A configuration value that cannot be rendered; `key` names it as in the TOML file.
    #[error("config `{key}`: {reason}")]
    Config {
        /// The configuration key, e.g. `speed.max`.
        key: String,
        /// What is wrong with its value.
        reason: String,
    },
    /// A configuration file that does not parse (unknown key, wrong type, bad syntax).
    #[error("{path}: {reason}")]
    ConfigFile {
        /// The file.
        path: PathBuf,
        /// The parser's message, which names the key and line.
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
    /// An image that cannot be encoded or written.
    #[error("{}: {source}", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// The encoder's error.
        #[source]
        source: image::ImageError,
    },
    /// A file whose contents cannot be produced (the reason says why).
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// An error from `allday-base` (intrinsics, keyframes, `.npy`, the Gaussian filter).
    #[error(transparent)]
    Base(#[from] allday_base::BaseError),
}

impl SynthError {
    pub(crate) fn config(key: &str, reason: impl Into<String>) -> Self {
        SynthError::Config { key: key.to_string(), reason: reason.into() }
    }

    pub(crate) fn file(path: &std::path::Path, reason: impl std::fmt::Display) -> Self {
        SynthError::File { path: path.to_path_buf(), reason: reason.to_string() }
    }

    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        SynthError::Io { path: path.to_path_buf(), source }
    }

    pub(crate) fn image(path: &std::path::Path, source: image::ImageError) -> Self {
        SynthError::Image { path: path.to_path_buf(), source }
    }
}

/// `Result` with [`SynthError`].
pub type Result<T> = std::result::Result<T, SynthError>;
