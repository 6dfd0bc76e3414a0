//! Training and evaluation data behind one trait: frame triplets (target and sources) with
//! their camera, from `allday-synth` sequences (here), prepared RobotCar data and a user's
//! own folders (with the trainer).

mod augment;
mod loader;
mod synth;

pub use augment::{Augmentation, ColorJitter};
pub use loader::{TensorBatch, load_batch};
pub use synth::{SynthDataset, SynthSplit};

use allday_geometry::Intrinsics;
use std::path::PathBuf;

/// A data error, naming the file (and line) at fault.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file that cannot be read or is malformed.
    #[error("{path}{}: {reason}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    File {
        /// The file.
        path: PathBuf,
        /// 1-based line, for text files.
        line: Option<usize>,
        /// What is wrong.
        reason: String,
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

impl DataError {
    pub(crate) fn file(path: &std::path::Path, line: Option<usize>, reason: impl std::fmt::Display) -> Self {
        DataError::File { path: path.to_path_buf(), line, reason: reason.to_string() }
    }
}

/// An RGB frame, row-major, values in [0, 1].
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Pixels.
    pub pixels: Vec<[f32; 3]>,
}

/// One training sample: the frames at the requested offsets (target first), and the camera.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// Target, then the sources in the order of the dataset's offsets.
    pub frames: Vec<Frame>,
    /// Offsets of `frames` relative to the target (0 first).
    pub offsets: Vec<i32>,
    /// Intrinsics at the frames' resolution.
    pub intrinsics: Intrinsics,
    /// Target timestamp, microseconds.
    pub timestamp_us: u64,
}

/// A source of samples: the trainer indexes it; implementations load lazily.
pub trait Dataset: Send + Sync {
    /// Number of samples.
    fn len(&self) -> usize;
    /// Whether there are none.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Sample `index`, at the dataset's output resolution.
    fn sample(&self, index: usize) -> Result<Sample, DataError>;
}
