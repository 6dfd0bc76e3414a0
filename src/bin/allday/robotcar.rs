//! `allday robotcar prepare | ground-truth | splits | vo-report`.

use crate::progress::bar;
use allday::robotcar::{
    Camera, CameraModel, Demosaic, GroundTruthConfig, Lut, PixelRule, PoseFile, PoseMode, PrepareConfig, Traversal,
    lidar::OcclusionFilter,
};
use allday::workflow::robotcar::{FrameSelection, rebuild, select_frames, vo_report, write_ground_truth};
use anyhow::bail;
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum RobotcarCommand {
    /// Demosaic, undistort, crop and resize a traversal's images (resumable, idempotent).
    Prepare(PrepareArgs),
    /// LiDAR depth ground truth (`lms_front`) for frames of a traversal.
    GroundTruth(GroundTruthArgs),
    /// Rebuild the paper's splits from a traversal's metadata and compare with the paper's.
    Splits(SplitsArgs),
    /// VO gaps and drift against GPS.
    VoReport(VoReportArgs),
}

/// How prepared images are made (shared by `prepare` and `ground-truth`, whose intrinsics follow them).
#[derive(clap::Args, Clone)]
pub struct ImageArgs {
    /// Camera directory: stereo/left, stereo/centre, stereo/right, mono_left, mono_right, mono_rear.
    #[arg(long, default_value = "stereo/left")]
    camera: String,
    /// Output width (640; 320 for CPU training).
    #[arg(long, default_value_t = 640)]
    width: usize,
    /// Output height (384; 192 for CPU training).
    #[arg(long, default_value_t = 384)]
    height: usize,
    /// Fraction of rows removed at the bottom (the bonnet).
    #[arg(long, default_value_t = 0.2)]
    crop_bottom: f64,
}

impl ImageArgs {
    fn config(&self, demosaic: Demosaic) -> anyhow::Result<PrepareConfig> {
        Ok(PrepareConfig {
            camera: Camera::from_name(&self.camera)?,
            width: self.width,
            height: self.height,
            crop_bottom: self.crop_bottom,
            demosaic,
        })
    }
}

#[derive(clap::Args)]
pub struct PrepareArgs {
    /// The traversal folder (all chunks extracted into it).
    #[arg(long)]
    traversal: PathBuf,
    /// The SDK's `<model>_distortion_lut.bin` for the camera (checked by length and SHA-256).
    #[arg(long)]
    lut: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    image: ImageArgs,
    /// Demosaicing: edge-aware, or bilinear (the SDK's).
    #[arg(long, value_enum, default_value_t = DemosaicArg::EdgeAware)]
    demosaic: DemosaicArg,
    /// Frames: all, paper-test, or a file of timestamps.
    #[arg(long, default_value = "all")]
    frames: String,
}

#[derive(clap::Args)]
pub struct GroundTruthArgs {
    /// The traversal folder.
    #[arg(long)]
    traversal: PathBuf,
    /// Output folder (depth/, depth_full/, overlay/).
    #[arg(long)]
    out: PathBuf,
    /// A prepared folder (from `prepare`), for overlays.
    #[arg(long)]
    prepared: Option<PathBuf>,
    #[command(flatten)]
    image: ImageArgs,
    /// Frames: paper-test (default), all, or a file of timestamps.
    #[arg(long, default_value = "paper-test")]
    frames: String,
    /// Pose source.
    #[arg(long, value_enum, default_value_t = PosesArg::Vo)]
    poses: PosesArg,
    /// corrected, or sdk (zero-order hold, scan/pose off-by-one, the SDK's bounds).
    #[arg(long, value_enum, default_value_t = ModeArg::Corrected)]
    mode: ModeArg,
    /// Seconds of scans before the image.
    #[arg(long, default_value_t = 10.0)]
    before: f64,
    /// Seconds of scans after the image.
    #[arg(long, default_value_t = 10.0)]
    after: f64,
    /// Drop returns seen through gaps in nearer surfaces (8 px window at 1280 wide, 10 %).
    #[arg(long)]
    occlusion_filter: bool,
}

#[derive(clap::Args)]
pub struct SplitsArgs {
    /// The traversal folder (stereo.timestamps, vo/vo.csv, gps/gps.csv; gps/ins.csv if present).
    #[arg(long)]
    traversal: PathBuf,
    /// Where to write the rebuilt split files.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Triplet stride.
    #[arg(long, default_value_t = 1)]
    stride: usize,
}

#[derive(clap::Args)]
pub struct VoReportArgs {
    /// The traversal folder.
    #[arg(long)]
    traversal: PathBuf,
    /// Also draw the aligned VO and GPS tracks into <PLOT>.svg and <PLOT>.png.
    #[arg(long)]
    plot: Option<PathBuf>,
}

/// `prepare --demosaic`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum DemosaicArg {
    /// Edge-directed green, colour-difference red and blue (the default).
    EdgeAware,
    /// The SDK's bilinear kernels.
    Bilinear,
}

/// `ground-truth --poses`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum PosesArg {
    /// `vo/vo.csv`.
    Vo,
    /// `gps/ins.csv`.
    Ins,
    /// `rtk.csv` (the RTK release).
    Rtk,
}

/// `ground-truth --mode`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum ModeArg {
    /// Interpolated poses, no chaining across VO gaps, each scan with its own time.
    Corrected,
    /// The Python SDK's behaviour, for cross-checks.
    Sdk,
}

fn frame_selection(frames: &str) -> FrameSelection {
    match frames {
        "all" => FrameSelection::All,
        "paper-test" => FrameSelection::PaperTest,
        file => FrameSelection::File(PathBuf::from(file)),
    }
}

pub fn run(command: RobotcarCommand) -> anyhow::Result<()> {
    match command {
        RobotcarCommand::Prepare(args) => prepare(args),
        RobotcarCommand::GroundTruth(args) => ground_truth(args),
        RobotcarCommand::Splits(SplitsArgs { traversal, out, stride }) => {
            let report = rebuild(&Traversal::open(&traversal)?, stride, out.as_deref())?;
            println!("{}", report.markdown);
            Ok(())
        }
        RobotcarCommand::VoReport(VoReportArgs { traversal, plot }) => {
            println!("{}", vo_report(&Traversal::open(&traversal)?, plot.as_deref())?);
            Ok(())
        }
    }
}

fn prepare(args: PrepareArgs) -> anyhow::Result<()> {
    let PrepareArgs { traversal, lut, out, image, demosaic, frames } = args;
    let demosaic = match demosaic {
        DemosaicArg::EdgeAware => Demosaic::EdgeAware,
        DemosaicArg::Bilinear => Demosaic::Bilinear,
    };
    let config = image.config(demosaic)?;
    let traversal = Traversal::open(&traversal)?;
    let model = CameraModel::for_camera(config.camera);
    let (w, h) = config.camera.image_size();
    let (lut, check) = Lut::read(&lut, &model.name, w, h)?;
    eprintln!("distortion table: {check:?}");
    let wanted = select_frames(&traversal, config.camera, &frame_selection(&frames))?;
    let all = traversal.camera_timestamps(config.camera)?;
    let entries: Vec<_> = all.into_iter().filter(|e| wanted.binary_search(&e.timestamp).is_ok()).collect();
    let progress = bar(entries.len() as u64, "preparing");
    let report = allday::robotcar::prepare(&traversal, &lut, &model, &config, Some(&entries), &out, &|p| {
        progress.set_position(p.done as u64)
    })?;
    progress.finish_and_clear();
    let k = report.intrinsics;
    eprintln!(
        "{} written, {} kept, {} missing (chunk not downloaded); fx {:.3} fy {:.3} cx {:.3} cy {:.3}; index {}",
        report.written,
        report.kept,
        report.missing.len(),
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        report.index.display()
    );
    Ok(())
}

fn ground_truth(args: GroundTruthArgs) -> anyhow::Result<()> {
    let GroundTruthArgs { traversal, out, prepared, image, frames, poses, mode, before, after, occlusion_filter } =
        args;
    let config = image.config(Demosaic::EdgeAware)?;
    let traversal = Traversal::open(&traversal)?;
    let (mode, pixels) = match mode {
        ModeArg::Corrected => (PoseMode::Corrected, PixelRule::Corrected),
        ModeArg::Sdk => (PoseMode::SdkCompat, PixelRule::SdkCompat),
    };
    if !(before.is_finite() && after.is_finite() && before >= 0.0 && after >= 0.0) {
        bail!("--before / --after: must be non-negative seconds");
    }
    let recipe = GroundTruthConfig {
        before_us: (before * 1e6) as i64,
        after_us: (after * 1e6) as i64,
        mode,
        pixels,
        occlusion: occlusion_filter.then(OcclusionFilter::default),
    };
    let frames = select_frames(&traversal, config.camera, &frame_selection(&frames))?;
    let progress = bar(frames.len() as u64, "ground truth");
    let summary = write_ground_truth(
        &traversal,
        config.camera,
        &CameraModel::for_camera(config.camera),
        config.camera.image_size(),
        &frames,
        match poses {
            PosesArg::Vo => PoseFile::Vo,
            PosesArg::Ins => PoseFile::Ins,
            PosesArg::Rtk => PoseFile::Rtk,
        },
        recipe,
        &config,
        prepared.as_deref(),
        &out,
        |done, _| progress.set_position(done as u64),
    )?;
    progress.finish_and_clear();
    eprintln!(
        "{} frames, {:.0} pixels with LiDAR on average, {} empty, {} scans left out at VO gaps; {}",
        summary.frames,
        summary.mean_valid_pixels,
        summary.empty_frames,
        summary.unposed_scans,
        out.display()
    );
    Ok(())
}
