//! `allday kitti ground-truth`.

use crate::progress::bar;
use allday::metrics::KittiGroundTruth;
use std::path::{Path, PathBuf};

#[derive(clap::Subcommand)]
pub enum KittiCommand {
    /// Depth ground truth for every frame of a split list (e.g. Monodepth2's
    /// splits/eigen/test_files.txt): the Velodyne projected as its export_gt_depth.py does,
    /// or with --improved the depth benchmark's annotated maps.
    GroundTruth(GroundTruthArgs),
}

#[derive(clap::Args)]
pub struct GroundTruthArgs {
    /// The KITTI raw root (the date folders).
    #[arg(long)]
    data: PathBuf,
    /// The split list.
    #[arg(long)]
    split: PathBuf,
    /// Read the annotated maps (`<drive>/proj_depth/groundtruth/image_02/`) instead of
    /// projecting the Velodyne.
    #[arg(long)]
    improved: bool,
    /// Output folder; default: `ground_truth/` beside the split list (where
    /// `data.source = "kitti"` with `data.split_dir` set to that folder reads it).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(command: KittiCommand) -> anyhow::Result<()> {
    let KittiCommand::GroundTruth(GroundTruthArgs { data, split, improved, out }) = command;
    let kind = if improved { KittiGroundTruth::Improved } else { KittiGroundTruth::Eigen };
    let out = out.unwrap_or_else(|| allday::data::ground_truth_dir(split.parent().unwrap_or(Path::new("."))));
    let progress = bar(0, "ground truth");
    let summary = allday::workflow::kitti::write_ground_truth(&data, &split, kind, &out, |done, total| {
        progress.set_length(total as u64);
        progress.set_position(done as u64);
    })?;
    progress.finish_and_clear();
    eprintln!(
        "{} frames, {:.0} pixels with depth on average, {} empty; {}",
        summary.frames,
        summary.mean_valid_pixels,
        summary.empty_frames,
        out.display()
    );
    Ok(())
}
