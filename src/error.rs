//! The trainer's error type.

/// Errors of the `allday` trainer library.
#[derive(Debug, thiserror::Error)]
pub enum AlldayError {
    /// A configuration error (file, key, line).
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A data error (file, line).
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
    /// From the networks.
    #[error(transparent)]
    Nets(#[from] allday_nets::NetsError),
    /// From geometry.
    #[error(transparent)]
    Geometry(#[from] allday_geometry::GeometryError),
    /// From the photometric losses.
    #[error(transparent)]
    Photometric(#[from] allday_photometric::PhotometricError),
    /// From the lighting model.
    #[error(transparent)]
    Lighting(#[from] allday_lighting::LightingError),
    /// From the flow crate.
    #[error(transparent)]
    Flow(#[from] allday_flow::FlowError),
    /// From the KITTI reader.
    #[error(transparent)]
    Kitti(#[from] allday_kitti::KittiError),
    /// A file that cannot be written.
    #[error("{}: {source}", path.display())]
    Write {
        /// The file or folder.
        path: std::path::PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A file that cannot be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A safetensors file (weights, optimiser moments, average sums) that cannot be read or
    /// written.
    #[error("{}: {source}", path.display())]
    Tensors {
        /// The file.
        path: std::path::PathBuf,
        /// candle's error (boxed: it is large).
        #[source]
        source: Box<candle_core::Error>,
    },
    /// A checkpoint's `state.json` that cannot be parsed or written.
    #[error("{}: {source}", path.display())]
    RunState {
        /// The file.
        path: std::path::PathBuf,
        /// serde_json's error.
        #[source]
        source: serde_json::Error,
    },
    /// An error met while restoring a run from a checkpoint file, with the file.
    #[error("{}: {source}", path.display())]
    InCheckpoint {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong (boxed: the enum holds itself).
        #[source]
        source: Box<AlldayError>,
    },
    /// An image that cannot be written (or whose pixels do not fit its size).
    #[error("{}: {reason}", path.display())]
    ImageWrite {
        /// The image file.
        path: std::path::PathBuf,
        /// What went wrong.
        reason: String,
        /// The encoder's error, when it was the encoder (boxed: it is large).
        #[source]
        source: Option<Box<image::ImageError>>,
    },
    /// A line of a run's `log.jsonl` that is not a JSON record.
    #[error("{}: line {line}: {reason}", path.display())]
    Log {
        /// The log file.
        path: std::path::PathBuf,
        /// Its line (1-based).
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A plot that cannot be drawn or written.
    #[error("{}: {reason}", path.display())]
    Plot {
        /// The plot file.
        path: std::path::PathBuf,
        /// plotters' error.
        reason: String,
    },
    /// From the RobotCar reader.
    #[error(transparent)]
    Robotcar(#[from] allday_robotcar::RobotcarError),
    /// From the synthetic benchmark.
    #[error(transparent)]
    Synth(#[from] allday_synth::SynthError),
    /// From an op.
    #[error(transparent)]
    Ops(#[from] allday_ops::OpsError),
    /// From the host foundation (intrinsics, `.npy` files, keyframes).
    #[error(transparent)]
    Base(#[from] allday_base::BaseError),
    /// From candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A checkpoint or run folder whose contents do not fit (another format version, other
    /// tensors, another run).
    #[error("{}: {reason}", path.display())]
    Checkpoint {
        /// The file or folder.
        path: std::path::PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// From the denoiser.
    #[error(transparent)]
    Denoise(#[from] allday_denoise::DenoiseError),
    /// From the evaluation.
    #[error(transparent)]
    Eval(#[from] allday_eval::EvalError),
    /// A device that cannot be named or opened.
    #[error(transparent)]
    Device(#[from] crate::device::DeviceError),
    /// A bad argument.
    #[error("`{arg}`: {reason}")]
    Invalid {
        /// The argument.
        arg: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// Parameter and checkpoint errors of `allday-layers` are the networks' errors.
impl From<allday_nets::LayersError> for AlldayError {
    fn from(e: allday_nets::LayersError) -> Self {
        AlldayError::Nets(e.into())
    }
}

impl AlldayError {
    /// A safetensors file error at `path`.
    pub(crate) fn tensors(path: &std::path::Path, source: candle_core::Error) -> Self {
        AlldayError::Tensors { path: path.to_path_buf(), source: Box::new(source) }
    }

    /// A file or folder that cannot be written, renamed or removed.
    pub(crate) fn write(path: &std::path::Path, source: std::io::Error) -> Self {
        AlldayError::Write { path: path.to_path_buf(), source }
    }

    /// An image encoder's failure to write `path`.
    pub fn image_write(path: &std::path::Path, source: image::ImageError) -> Self {
        AlldayError::ImageWrite { path: path.to_path_buf(), reason: source.to_string(), source: Some(Box::new(source)) }
    }
}

/// `Result` with [`AlldayError`].
pub type Result<T> = std::result::Result<T, AlldayError>;
