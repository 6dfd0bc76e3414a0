//! Training and evaluation data behind one trait: frame triplets (target and sources) with
//! their camera, from `allday-synth` sequences (here), prepared RobotCar data and a user's
//! own folders and KITTI raw read in place (with the trainer).

mod augment;
mod folder;
mod kitti;
mod loader;
mod mixed;
mod robotcar;
mod synth;

pub use augment::{Augmentation, ColorJitter};
pub use folder::{FolderDataset, read_intrinsics_file};
pub use kitti::{
    KittiDataset, ground_truth_dir, ground_truth_file, ground_truth_kind, split_file, write_ground_truth_kind,
};
pub use loader::{TensorBatch, load_batch};
pub use mixed::MixedDataset;
pub use robotcar::RobotcarDataset;
#[allow(deprecated)]
pub use synth::SynthSplit;
pub(crate) use synth::read_header as read_synth_header;
pub use synth::{SynthDataset, SynthTruth};

use allday_geometry::Intrinsics;
use std::path::PathBuf;

/// Which part of a dataset: every reader (synthetic, folder, RobotCar, KITTI) reads the
/// same three.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// Training triplets (at `data.stride`).
    Train,
    /// Validation triplets.
    Val,
    /// Test triplets.
    Test,
}

/// A data error, naming the file (and line) at fault.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file that is malformed (or missing what it should hold).
    #[error("{path}{}: {reason}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    File {
        /// The file.
        path: PathBuf,
        /// 1-based line, for text files.
        line: Option<usize>,
        /// What is wrong.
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
    /// An image that cannot be decoded.
    #[error("{}: {source}", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// The decoder's error.
        #[source]
        source: image::ImageError,
    },
    /// From the KITTI reader (it names the file).
    #[error(transparent)]
    Kitti(#[from] allday_kitti::KittiError),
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

    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        DataError::Io { path: path.to_path_buf(), source }
    }

    pub(crate) fn image(path: &std::path::Path, source: image::ImageError) -> Self {
        DataError::Image { path: path.to_path_buf(), source }
    }
}

/// Checks a dataset's sample offsets: the target 0 first, then -1 and/or 1.
pub(crate) fn check_offsets(offsets: &[i32]) -> Result<(), DataError> {
    if offsets.first() != Some(&0) || offsets.iter().any(|o| !(-1..=1).contains(o)) {
        return Err(DataError::Invalid {
            arg: "offsets",
            reason: format!("need 0 first, then -1 and/or 1, got {offsets:?}"),
        });
    }
    Ok(())
}

/// Checks the sampling arguments every folder-reading dataset takes: the offsets, and a
/// positive stride and size.
pub(crate) fn check_sampling(offsets: &[i32], stride: usize, width: usize, height: usize) -> Result<(), DataError> {
    check_offsets(offsets)?;
    if stride == 0 || width == 0 || height == 0 {
        return Err(DataError::Invalid { arg: "stride/width/height", reason: "must be positive".into() });
    }
    Ok(())
}

/// `root` itself if it holds `marker`, else its sub-folders that do, sorted; none is an
/// error saying what was looked for.
pub fn sequence_dirs(root: &std::path::Path, marker: &str, what: &str) -> Result<Vec<PathBuf>, DataError> {
    let mut dirs: Vec<PathBuf> = if root.join(marker).is_file() {
        vec![root.to_path_buf()]
    } else {
        std::fs::read_dir(root)
            .map_err(|e| DataError::io(root, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join(marker).is_file())
            .collect()
    };
    dirs.sort();
    if dirs.is_empty() {
        return Err(DataError::file(root, None, format!("no {what} ({marker}) here")));
    }
    Ok(dirs)
}

/// A sample from the files of its frames: each loaded by `load`, the camera resized to
/// `size`.
pub(crate) fn sample_from_files(
    paths: Vec<PathBuf>,
    load: impl Fn(&std::path::Path) -> Result<Frame, DataError>,
    camera: &Intrinsics,
    size: (usize, usize),
    offsets: &[i32],
    timestamp_us: u64,
) -> Result<Sample, DataError> {
    let frames = paths.iter().map(|p| load(p)).collect::<Result<Vec<_>, _>>()?;
    let intrinsics = camera
        .resized(size.0, size.1)
        .map_err(|e| DataError::Invalid { arg: "width/height", reason: e.to_string() })?;
    Ok(Sample { frames, offsets: offsets.to_vec(), intrinsics, timestamp_us, loss_frames: None, paths })
}

/// Sorted, without repeats.
pub(crate) fn unique_sorted(files: impl IntoIterator<Item = PathBuf>) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = files.into_iter().collect();
    files.sort();
    files.dedup();
    files
}

/// Reads an RGB image, resized (triangle filter) to `size` (width, height) if it differs.
pub fn load_frame(path: &std::path::Path, size: (usize, usize)) -> Result<Frame, DataError> {
    let img = image::open(path).map_err(|e| DataError::image(path, e))?.to_rgb32f();
    let (w, h) = img.dimensions();
    let frame = Frame { width: w as usize, height: h as usize, pixels: img.pixels().map(|p| p.0).collect() };
    resize_frame(&frame, size.0, size.1)
}

/// `frame` at `width x height`: the one resize of training, evaluation and prediction
/// (a triangle filter widened by the scale factor, so downsizing is antialiased); a frame
/// of that size already is returned as it is.
pub fn resize_frame(frame: &Frame, width: usize, height: usize) -> Result<Frame, DataError> {
    if (frame.width, frame.height) == (width, height) {
        return Ok(frame.clone());
    }
    let flat: Vec<f32> = frame.pixels.iter().flatten().copied().collect();
    let img = image::Rgb32FImage::from_raw(frame.width as u32, frame.height as u32, flat).ok_or_else(|| {
        DataError::Invalid {
            arg: "frame",
            reason: format!("{} pixels for {}x{}", frame.pixels.len(), frame.width, frame.height),
        }
    })?;
    let img = image::imageops::resize(&img, width as u32, height as u32, image::imageops::FilterType::Triangle);
    Ok(Frame { width, height, pixels: img.pixels().map(|p| p.0).collect() })
}

/// An RGB frame, row-major, values in [0, 1]: allday-base's `Image`, the type the denoiser
/// and the trainer share.
pub type Frame = allday_base::Image;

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
    /// The images the loss compares, when they differ from `frames` (denoised), same order.
    pub loss_frames: Option<Vec<Frame>>,
    /// The file each frame was read from (empty for in-memory data), same order.
    pub paths: Vec<PathBuf>,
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
    /// Every image file the samples read, sorted (for caches of derived images).
    fn image_files(&self) -> Vec<PathBuf> {
        Vec::new()
    }
    /// Metric z-depth of the target of sample `index` at the dataset's output resolution
    /// (row-major, 0 = none), where the dataset has ground truth.
    fn depth_truth(&self, _index: usize) -> Result<Option<Vec<f32>>, DataError> {
        Ok(None)
    }
    /// The name evaluation reports sample `index` under, where the dataset mixes several
    /// (a part's name, e.g. `day` or `night`); None: the caller's label.
    fn condition(&self, _index: usize) -> Option<&str> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unreadable_folders_and_images_keep_their_causes() {
        let missing = std::path::Path::new("no/such/dataset");
        match sequence_dirs(missing, "sequence.toml", "synthetic sequence") {
            Err(DataError::Io { path, source }) => {
                assert_eq!(path, missing);
                assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
            }
            other => panic!("expected DataError::Io, got {other:?}"),
        }
        let scratch = tempfile::Builder::new().prefix("allday-data-errors-").tempdir().unwrap();
        let dir = scratch.path().to_path_buf();
        std::fs::create_dir_all(&dir).unwrap();
        let fake = dir.join("frame.png");
        std::fs::write(&fake, b"not a PNG").unwrap();
        let err = load_frame(&fake, (4, 4)).unwrap_err();
        assert!(matches!(&err, DataError::Image { path, .. } if *path == fake), "{err:?}");
        assert!(std::error::Error::source(&err).is_some(), "the decoder's error is kept");
        // An empty folder is malformed, not unreadable.
        assert!(matches!(sequence_dirs(&dir, "sequence.toml", "synthetic sequence"), Err(DataError::File { .. })));
    }
}
