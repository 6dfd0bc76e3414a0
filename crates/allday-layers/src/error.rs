//! The crate's error type.

use std::path::PathBuf;

/// Errors of `allday-layers`.
#[derive(Debug, thiserror::Error)]
pub enum LayersError {
    /// A bad argument (named in the message) or an error from an `allday-ops` kernel.
    #[error(transparent)]
    Ops(#[from] allday_ops::OpsError),
    /// A checkpoint file that cannot be read or parsed (safetensors or a `.pth` pickle).
    #[error("checkpoint {}: cannot be read: {source}", path.display())]
    CheckpointRead {
        /// The file.
        path: PathBuf,
        /// candle's reader's error (boxed: candle's error is large, and every `Result` of
        /// the crates above would carry its size).
        #[source]
        source: Box<candle_core::Error>,
    },
    /// A checkpoint file that cannot be written.
    #[error("checkpoint {}: cannot be written: {source}", path.display())]
    CheckpointWrite {
        /// The file.
        path: PathBuf,
        /// The writer's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A checkpoint that does not fit the parameters: tensors the network needs are absent
    /// or have other shapes (each listed by its file key).
    #[error("checkpoint {}: {}", path.display(), mismatch_reason(missing, misshaped))]
    CheckpointMismatch {
        /// The file (or what the tensors came from).
        path: PathBuf,
        /// File keys the network needs that the file lacks.
        missing: Vec<String>,
        /// `key (file [..], network [..])` for tensors whose shapes differ.
        misshaped: Vec<String>,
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

fn mismatch_reason(missing: &[String], misshaped: &[String]) -> String {
    let mut parts = Vec::new();
    if !missing.is_empty() {
        parts.push(format!("missing tensors: {}", missing.join(", ")));
    }
    if !misshaped.is_empty() {
        parts.push(format!("mis-shaped tensors: {}", misshaped.join(", ")));
    }
    parts.join("; ")
}

/// `Result` with [`LayersError`].
pub type Result<T> = std::result::Result<T, LayersError>;
