//! The crate's error type.

use std::path::PathBuf;

/// Errors of `allday-robotcar`.
#[derive(Debug, thiserror::Error)]
pub enum RobotcarError {
    /// A file that cannot be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// Malformed contents: `line` is 1-based (0 when the problem is not on one line, such
    /// as a binary file of the wrong length).
    #[error("{}{}: {reason}", path.display(), if *line > 0 { format!(":{line}") } else { String::new() })]
    Parse {
        /// The file.
        path: PathBuf,
        /// The 1-based line, or 0.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A bad argument value, named.
    #[error("argument `{arg}`: {reason}")]
    Invalid {
        /// The offending argument.
        arg: &'static str,
        /// Why.
        reason: String,
    },
    /// A pose was requested where the pose source cannot give one (outside its time range, or
    /// across a gap in the visual odometry).
    #[error("no pose for t = {timestamp} µs: {reason}")]
    NoPose {
        /// The requested time.
        timestamp: i64,
        /// Why.
        reason: String,
    },
    /// An error from `allday-base` (intrinsics, keyframes, `.npy`).
    #[error(transparent)]
    Base(#[from] allday_base::BaseError),
}

impl RobotcarError {
    pub(crate) fn invalid(arg: &'static str, reason: impl Into<String>) -> Self {
        RobotcarError::Invalid { arg, reason: reason.into() }
    }

    pub(crate) fn parse(path: impl Into<PathBuf>, line: usize, reason: impl Into<String>) -> Self {
        RobotcarError::Parse { path: path.into(), line, reason: reason.into() }
    }

    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        RobotcarError::Io { path: path.into(), source }
    }
}

/// `Result` with [`RobotcarError`].
pub type Result<T> = std::result::Result<T, RobotcarError>;

/// Reads a whole file, naming it on failure.
pub(crate) fn read_file(path: &std::path::Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| RobotcarError::io(path, e))
}

/// Reads a whole text file, naming it on failure (invalid UTF-8 is a parse error).
pub(crate) fn read_text(path: &std::path::Path) -> Result<String> {
    String::from_utf8(read_file(path)?).map_err(|e| {
        let bytes = e.as_bytes();
        let line = 1 + bytes[..e.utf8_error().valid_up_to()].iter().filter(|&&b| b == b'\n').count();
        RobotcarError::parse(path, line, "not valid UTF-8 text")
    })
}
