//! Writing LiDAR depth ground truth for a list of frames: the sparse depth at the prepared
//! (network) resolution and at full resolution, as `.npy` and KITTI-style 16-bit PNG, plus
//! an overlay on the prepared image where one exists.

use crate::error::{Result, RobotcarError};
use crate::lidar::{AccumulationStats, LidarAccumulator, LmsScan, SparseDepth};
use crate::traversal::Traversal;
use allday_base::Intrinsics;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One frame's ground truth.
#[derive(Clone, Debug)]
pub struct FrameGroundTruth {
    /// The image time, µs.
    pub timestamp: i64,
    /// At the prepared resolution.
    pub network: SparseDepth,
    /// At the undistorted, cropped full resolution.
    pub full: SparseDepth,
    /// What was accumulated.
    pub stats: AccumulationStats,
}

/// Computes ground truth for `frames` (in any order) in batches that share their scans:
/// each scan file is read once per batch, and frames within a batch run in parallel.
pub fn ground_truth(
    traversal: &Traversal,
    accumulator: &LidarAccumulator,
    frames: &[i64],
    network: &Intrinsics,
    full: &Intrinsics,
    mut each: impl FnMut(FrameGroundTruth) -> Result<()>,
) -> Result<()> {
    let rule = accumulator.config().pixels;
    let mut sorted = frames.to_vec();
    sorted.sort_unstable();
    let mut cache: BTreeMap<i64, Option<Arc<LmsScan>>> = BTreeMap::new();
    for batch in sorted.chunks(16) {
        // Load every scan of the batch's windows that is not cached, and drop older ones.
        let first = accumulator.window(batch[0]).first().map_or(i64::MAX, |s| s.timestamp);
        cache = cache.split_off(&first);
        let needed: Vec<i64> = batch
            .iter()
            .flat_map(|&t| accumulator.window(t).iter().map(|s| s.timestamp))
            .chain(batch.iter().copied())
            .filter(|t| !cache.contains_key(t))
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        let loaded: Vec<(i64, Option<Arc<LmsScan>>)> = needed
            .par_iter()
            .map(|&t| Ok((t, traversal.read_scan("lms_front", t)?.map(Arc::new))))
            .collect::<Result<_>>()?;
        cache.extend(loaded);
        let results: Vec<FrameGroundTruth> = batch
            .par_iter()
            .map(|&t0| {
                let (points, stats) = accumulator.points(t0, |t| Ok(cache.get(&t).cloned().flatten()))?;
                let mut full_depth = SparseDepth::rasterise(&points, full, rule);
                let network_depth = match accumulator.config().occlusion {
                    None => SparseDepth::rasterise(&points, network, rule),
                    Some(filter) => {
                        // Decide at full resolution; keep at the network resolution only the
                        // points whose full-resolution pixel survived.
                        filter.apply(&mut full_depth)?;
                        let kept: Vec<[f64; 3]> = points
                            .iter()
                            .filter(|p| full_depth.keeps(p, full, rule, filter.tolerance))
                            .copied()
                            .collect();
                        SparseDepth::rasterise(&kept, network, rule)
                    }
                };
                Ok(FrameGroundTruth { timestamp: t0, network: network_depth, full: full_depth, stats })
            })
            .collect::<Result<_>>()?;
        for r in results {
            each(r)?;
        }
    }
    Ok(())
}

/// Where ground-truth files go: `<out>/depth/<t>.npy` and `.png` at the network resolution,
/// `<out>/depth_full/...` at full resolution, `<out>/overlay/<t>.png`.
#[derive(Clone, Debug)]
pub struct GroundTruthWriter {
    /// The output folder.
    pub out: PathBuf,
    /// Folder of prepared images (`<t>.png`), for overlays.
    pub images: Option<PathBuf>,
}

impl GroundTruthWriter {
    /// Writes one frame's files.
    pub fn write(&self, gt: &FrameGroundTruth) -> Result<()> {
        let t = gt.timestamp;
        for (dir, depth) in [("depth", &gt.network), ("depth_full", &gt.full)] {
            let d = self.out.join(dir);
            std::fs::create_dir_all(&d).map_err(|e| RobotcarError::io(&d, e))?;
            depth.write_npy(&d.join(format!("{t}.npy")))?;
            depth.write_png16(&d.join(format!("{t}.png")))?;
        }
        if let Some(images) = &self.images {
            let path = images.join(format!("{t}.png"));
            if path.exists() {
                let img = image::open(&path)
                    .map_err(|e| RobotcarError::parse(&path, 0, format!("not a readable PNG: {e}")))?
                    .into_rgb8();
                if (img.width() as usize, img.height() as usize) == (gt.network.width, gt.network.height) {
                    let overlay = gt.network.overlay(img.as_raw())?;
                    crate::image::write_png(
                        &self.out.join("overlay").join(format!("{t}.png")),
                        &overlay,
                        gt.network.width,
                        gt.network.height,
                        image::ColorType::Rgb8,
                    )?;
                }
            }
        }
        Ok(())
    }
}

/// The path of a frame's network-resolution `.npy`.
pub fn depth_npy_path(out: &Path, timestamp: i64) -> PathBuf {
    out.join("depth").join(format!("{timestamp}.npy"))
}
