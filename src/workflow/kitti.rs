//! `allday kitti ground-truth`: the depth ground truth of a KITTI split list, written as
//! one `.npy` per frame (float32 metres at the image's size, 0 = none) under the split's
//! folder, `ground_truth/<date>/<drive>/image_0N/<frame>.npy` (where the KITTI data source
//! reads it), with `kind.txt` saying which ground truth it is.

use crate::data::{ground_truth_file, ground_truth_kind, write_ground_truth_kind};
use crate::error::{AlldayError, Result};
use allday_eval::KittiGroundTruth;
use allday_kitti::{RawRoot, read_depth_png, read_split, read_velodyne, velodyne_depth};
use std::path::Path;

/// What [`write_ground_truth`] wrote.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundTruthSummary {
    /// Frames written.
    pub frames: usize,
    /// Mean pixels with a value per frame.
    pub mean_valid_pixels: f64,
    /// Frames with no value at all.
    pub empty_frames: usize,
}

/// Writes the ground truth of every frame of the split list `split` (Monodepth2's format)
/// of the raw root `root` into `out`: the Velodyne scan projected as Monodepth2's
/// `export_gt_depth.py` does for the Eigen split, or the depth benchmark's annotated maps
/// (the improved ground truth) read from `proj_depth/groundtruth/`. A folder that already
/// holds the other kind is an error (the two are never mixed); the same kind is rewritten.
pub fn write_ground_truth(
    root: &Path,
    split: &Path,
    kind: KittiGroundTruth,
    out: &Path,
    mut on_progress: impl FnMut(usize, usize),
) -> Result<GroundTruthSummary> {
    let raw = RawRoot::new(root)?;
    let entries = read_split(split)?;
    if out.join("kind.txt").is_file() {
        let existing = ground_truth_kind(out)?;
        if existing != kind {
            return Err(AlldayError::Invalid {
                arg: "--out",
                reason: format!(
                    "{} already holds the {existing:?} ground truth; choose another folder for {kind:?}",
                    out.display()
                ),
            });
        }
    }
    std::fs::create_dir_all(out).map_err(|source| AlldayError::Write { path: out.to_path_buf(), source })?;
    write_ground_truth_kind(out, kind)?;
    let (mut valid, mut empty) = (0usize, 0usize);
    for (i, entry) in entries.iter().enumerate() {
        let camera = raw.camera(entry)?;
        let depth = match kind {
            KittiGroundTruth::Eigen => {
                let (camera, velo) = raw.calibration(entry)?;
                velodyne_depth(&camera, &velo, &read_velodyne(&raw.velodyne(entry))?)
            }
            KittiGroundTruth::Improved => {
                let path = raw.improved_depth(entry);
                let d = read_depth_png(&path)?;
                if (d.width, d.height) != camera.size {
                    return Err(AlldayError::Invalid {
                        arg: "--improved",
                        reason: format!(
                            "{}: {}x{}, the calibrated image is {}x{}",
                            path.display(),
                            d.width,
                            d.height,
                            camera.size.0,
                            camera.size.1
                        ),
                    });
                }
                d
            }
        };
        let n = depth.data.iter().filter(|&&d| d > 0.0).count();
        valid += n;
        empty += (n == 0) as usize;
        let path = ground_truth_file(out, entry);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|source| AlldayError::Write { path: dir.to_path_buf(), source })?;
        }
        allday_geometry::npy::write_npy(&path, &[depth.height, depth.width], &depth.data)?;
        on_progress(i + 1, entries.len());
    }
    Ok(GroundTruthSummary {
        frames: entries.len(),
        mean_valid_pixels: valid as f64 / entries.len() as f64,
        empty_frames: empty,
    })
}
