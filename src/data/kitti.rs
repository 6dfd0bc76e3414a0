//! KITTI raw read in place (docs/kitti.md): the frames of Monodepth2-format split lists
//! (`<data.split_dir>/{train,val,test}_files.txt`, the user's copy of e.g. Monodepth2's
//! `splits/eigen_zhou` or `splits/eigen`), each with its date's calibration, and the depth
//! ground truth `allday kitti ground-truth` wrote under `<data.split_dir>/ground_truth/`.

use super::Split;
use super::{DataError, Dataset, Sample};
use allday_eval::KittiGroundTruth;
use allday_geometry::Intrinsics;
use allday_kitti::{Camera, RawRoot, SplitEntry};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The split list of `split` in a Monodepth2 split folder.
pub fn split_file(split_dir: &Path, split: Split) -> PathBuf {
    split_dir.join(match split {
        Split::Train => "train_files.txt",
        Split::Val => "val_files.txt",
        Split::Test => "test_files.txt",
    })
}

/// Where `allday kitti ground-truth` writes, and the KITTI data source reads, the depth
/// ground truth of a split folder's frames.
pub fn ground_truth_dir(split_dir: &Path) -> PathBuf {
    split_dir.join("ground_truth")
}

/// The file recording which ground truth a `ground_truth/` folder holds.
const KIND_FILE: &str = "kind.txt";

/// The ground-truth file of `entry` under `dir` (`<folder>/image_0N/<frame>.npy`).
pub fn ground_truth_file(dir: &Path, entry: &SplitEntry) -> PathBuf {
    dir.join(&entry.folder).join(entry.camera.folder()).join(format!("{:010}.npy", entry.frame))
}

/// Records which ground truth `dir` holds (read back by [`ground_truth_kind`]).
pub fn write_ground_truth_kind(dir: &Path, kind: KittiGroundTruth) -> Result<(), DataError> {
    let path = dir.join(KIND_FILE);
    let text = match kind {
        KittiGroundTruth::Eigen => "velodyne\n",
        KittiGroundTruth::Improved => "improved\n",
    };
    std::fs::write(&path, text).map_err(|e| DataError::io(&path, e))
}

/// Which ground truth `dir` holds: `velodyne` (the Eigen protocol) or `improved`.
pub fn ground_truth_kind(dir: &Path) -> Result<KittiGroundTruth, DataError> {
    let path = dir.join(KIND_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| DataError::io(&path, e))?;
    match text.trim() {
        "velodyne" => Ok(KittiGroundTruth::Eigen),
        "improved" => Ok(KittiGroundTruth::Improved),
        other => Err(DataError::file(&path, Some(1), format!("`{other}` is neither `velodyne` nor `improved`"))),
    }
}

/// Samples of one split of KITTI raw.
#[derive(Clone, Debug)]
pub struct KittiDataset {
    raw: RawRoot,
    entries: Vec<SplitEntry>,
    /// Each sample's frame paths in the order of `offsets`.
    paths: Vec<Vec<PathBuf>>,
    /// Native camera per (date, camera).
    cameras: BTreeMap<(String, Camera), Intrinsics>,
    offsets: Vec<i32>,
    size: (usize, usize),
    ground_truth: PathBuf,
}

impl KittiDataset {
    /// Opens `split` of the raw root `root` by the lists in `split_dir`, sources at
    /// frame -/+ `stride`, resized to `width x height`. Every frame a training or validation
    /// sample needs must exist (an error names the first that does not); a test sample
    /// whose neighbour is missing (a drive's first or last frame) uses its target in its
    /// place, as only the target's depth is scored.
    pub fn open(
        root: &Path,
        split_dir: &Path,
        split: Split,
        stride: usize,
        offsets: &[i32],
        width: usize,
        height: usize,
    ) -> Result<Self, DataError> {
        super::check_sampling(offsets, stride, width, height)?;
        if split_dir.as_os_str().is_empty() {
            return Err(DataError::Invalid {
                arg: "data.split_dir",
                reason: "KITTI needs a folder of Monodepth2 split lists (train_files.txt, val_files.txt, \
                         test_files.txt), e.g. a copy of Monodepth2's splits/eigen_zhou"
                    .into(),
            });
        }
        let raw = RawRoot::new(root)?;
        let list = split_file(split_dir, split);
        let entries = allday_kitti::read_split(&list)?;
        let mut cameras = BTreeMap::new();
        let mut paths = Vec::with_capacity(entries.len());
        for entry in &entries {
            if let std::collections::btree_map::Entry::Vacant(slot) =
                cameras.entry((entry.date().to_string(), entry.camera))
            {
                let cam = raw.camera(entry)?;
                let (fx, fy, cx, cy) = cam.intrinsics();
                let k = Intrinsics::new(fx, fy, cx, cy, cam.size.0, cam.size.1)
                    .map_err(|e| DataError::Invalid { arg: "data", reason: format!("{}: {e}", entry.date()) })?;
                slot.insert(k);
            }
            let target = raw.image(entry, 0)?;
            let frame_paths = offsets
                .iter()
                .map(|&o| match (o, raw.image(entry, o * stride as i32)) {
                    (0, _) => Ok(target.clone()),
                    (_, Ok(p)) => Ok(p),
                    (_, Err(_)) if split == Split::Test => Ok(target.clone()),
                    (_, Err(e)) => Err(DataError::from(e)),
                })
                .collect::<Result<Vec<_>, _>>()?;
            paths.push(frame_paths);
        }
        Ok(KittiDataset {
            raw,
            entries,
            paths,
            cameras,
            offsets: offsets.to_vec(),
            size: (width, height),
            ground_truth: ground_truth_dir(split_dir),
        })
    }

    /// The split's entries, in the list's order.
    pub fn entries(&self) -> &[SplitEntry] {
        &self.entries
    }

    /// The raw root.
    pub fn raw(&self) -> &RawRoot {
        &self.raw
    }

    /// The ground truth of sample `index` at its own (the image's) resolution, and which
    /// protocol it takes; None where `allday kitti ground-truth` wrote none for it.
    pub fn native_ground_truth(
        &self,
        index: usize,
    ) -> Result<Option<(allday_kitti::DepthImage, KittiGroundTruth)>, DataError> {
        let entry = self.entry(index)?;
        let path = ground_truth_file(&self.ground_truth, entry);
        if !path.is_file() {
            return Ok(None);
        }
        let kind = ground_truth_kind(&self.ground_truth)?;
        let (shape, data) = allday_geometry::npy::read_npy(&path).map_err(|e| DataError::file(&path, None, e))?;
        let camera = &self.cameras[&(entry.date().to_string(), entry.camera)];
        if shape != [camera.height, camera.width] {
            return Err(DataError::file(
                &path,
                None,
                format!("depth of shape {shape:?}, the calibrated image is [{}, {}]", camera.height, camera.width),
            ));
        }
        if let Some(bad) = data.iter().position(|d| !d.is_finite() || *d < 0.0) {
            return Err(DataError::file(
                &path,
                None,
                format!("value {} at index {bad} (must be finite, >= 0)", data[bad]),
            ));
        }
        Ok(Some((allday_kitti::DepthImage { width: camera.width, height: camera.height, data }, kind)))
    }

    fn entry(&self, index: usize) -> Result<&SplitEntry, DataError> {
        self.entries.get(index).ok_or_else(|| DataError::Invalid {
            arg: "index",
            reason: format!("{index} is out of range for {} samples", self.entries.len()),
        })
    }
}

impl Dataset for KittiDataset {
    fn len(&self) -> usize {
        self.entries.len()
    }

    fn sample(&self, index: usize) -> Result<Sample, DataError> {
        let entry = self.entry(index)?;
        let camera = &self.cameras[&(entry.date().to_string(), entry.camera)];
        let load = |p: &Path| {
            let dims = image::image_dimensions(p).map_err(|e| DataError::file(p, None, e))?;
            if dims != (camera.width as u32, camera.height as u32) {
                return Err(DataError::file(
                    p,
                    None,
                    format!(
                        "image is {}x{}, its calibration (S_rect) says {}x{}",
                        dims.0, dims.1, camera.width, camera.height
                    ),
                ));
            }
            super::load_frame(p, self.size)
        };
        super::sample_from_files(self.paths[index].clone(), load, camera, self.size, &self.offsets, entry.frame as u64)
    }

    fn image_files(&self) -> Vec<PathBuf> {
        super::unique_sorted(self.paths.iter().flatten().cloned())
    }

    /// The ground truth median-downsampled to the dataset's size (for the layout prior and
    /// the paper's protocols); `allday eval` scores KITTI at the truth's own size instead.
    fn depth_truth(&self, index: usize) -> Result<Option<Vec<f32>>, DataError> {
        Ok(self
            .native_ground_truth(index)?
            .map(|(d, _)| super::folder::median_downsample(&d.data, d.width, d.height, self.size.0, self.size.1)))
    }
}
