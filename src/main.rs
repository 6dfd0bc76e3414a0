//! The `allday` command line: `quickstart`, `train`, `eval`, `predict`, `ablate`, `synth`,
//! `denoise train | apply` and `robotcar prepare | ground-truth | splits | vo-report`
//! (README.md has the reference).

use allday::config::Config;
use allday::denoise::{Denoiser, Noise, TrainConfig, Trainer, Unet, denoise_folder, image::load_folder};
use allday::predict::{Colormap, Fit};
use allday::run::Event;
use allday::session::Preparation;
use allday::synth::{Condition, Sequence, SynthConfig, write::write_sequence};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// Raised by Ctrl-C: runs save a checkpoint and exit cleanly.
static STOP: AtomicBool = AtomicBool::new(false);

#[derive(Parser)]
#[command(name = "allday", version, about = "Self-supervised monocular depth by day and by night")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a small synthetic day + night street, train the full model for a bounded
    /// time, evaluate it and write runs/quickstart/report.md (+ .html). Run it again to
    /// continue training.
    Quickstart {
        /// Wall-clock budget of this invocation in minutes (everything included).
        #[arg(long, default_value_t = 10.0)]
        minutes: f64,
        /// Output folder.
        #[arg(long, default_value = "runs/quickstart")]
        dir: PathBuf,
        /// Frames rendered per condition.
        #[arg(long, default_value_t = 300)]
        frames: usize,
    },
    /// Train depth and motion networks from a configuration.
    Train {
        /// TOML configuration (every key: README.md); default: the preset alone.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Preset when no file is given.
        #[arg(long, default_value = "full", value_parser = clap::builder::PossibleValuesParser::new(allday::config::PRESETS))]
        preset: String,
        /// Overrides `data.path`.
        #[arg(long)]
        data: Option<PathBuf>,
        /// Overrides `run.dir`.
        #[arg(long)]
        dir: Option<PathBuf>,
        /// Overrides `run.max_steps`.
        #[arg(long)]
        max_steps: Option<usize>,
        /// Overrides `run.max_minutes`.
        #[arg(long)]
        minutes: Option<f64>,
        /// Continue from the newest checkpoint in the run folder.
        #[arg(long)]
        resume: bool,
        /// Override any configuration key, after the file and the flags above (repeatable):
        /// `--set optim.learning_rate=3e-4 --set model.init=runs/a/checkpoints/best`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Evaluate a checkpoint on a split of its data (synthetic, RobotCar with LiDAR truth, or a
    /// folder dataset with depth/): depth per condition (four protocols), on synthetic data the
    /// heads against truth, beside constant depth and the layout prior; Markdown + JSON.
    Eval {
        /// Checkpoint folder (runs/<run>/checkpoints/step-* or best); optional with
        /// --predictions (then --data and --set describe the data).
        #[arg(long, required_unless_present = "predictions")]
        checkpoint: Option<PathBuf>,
        /// Score another method's maps instead of the checkpoint's networks: one .npy of
        /// [N, H, W] (Monodepth2's --ext_disp_to_eval habit) or a folder of [H, W] .npy files
        /// in name order, one per sample of the split in its order.
        #[arg(long)]
        predictions: Option<PathBuf>,
        /// What --predictions holds.
        #[arg(long, value_enum, default_value_t = allday::evaluate::MapKind::Depth)]
        kind: allday::evaluate::MapKind,
        /// Override a configuration key (repeatable), e.g. `--set data.source=folder`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Dataset folder; default: the checkpoint's `data.path`.
        #[arg(long)]
        data: Option<PathBuf>,
        /// Which split.
        #[arg(long, value_enum, default_value_t = SplitArg::Test)]
        split: SplitArg,
        /// Output Markdown file (JSON beside it).
        #[arg(long, default_value = "eval.md")]
        out: PathBuf,
    },
    /// Depth for images, folders of images or list files (.txt, one path per line).
    Predict {
        /// Checkpoint folder.
        #[arg(long)]
        checkpoint: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// resize (to the training resolution) or pad (to a multiple of 32).
        #[arg(long, value_enum, default_value_t = Fit::Resize)]
        fit: Fit,
        /// Colour map of the depth image.
        #[arg(long, value_enum, default_value_t = Colormap::Magma)]
        colormap: Colormap,
        /// Metres of the camera above a flat road: makes the depth metric.
        #[arg(long)]
        camera_height: Option<f64>,
        /// Intrinsics TOML (fx fy cx cy width height) for --camera-height; without it, the
        /// image's folder-dataset sequence's, or for a checkpoint trained on RobotCar or the
        /// synthetic street the RobotCar camera; otherwise --camera-height is an error.
        #[arg(long)]
        intrinsics: Option<PathBuf>,
        /// Also write the lighting maps C, B and the residual flow of consecutive frames.
        #[arg(long)]
        pairs: bool,
        /// Images (PNG, JPEG; 8 or 16 bit), folders (walked recursively: outputs mirror the
        /// images' paths under them) or .txt lists.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
    },
    /// The paper's Table 2 on the synthetic night street (resumable; finished runs are skipped).
    Ablate {
        /// Optimiser steps per run.
        #[arg(long, default_value_t = 250)]
        steps: usize,
        /// Output folder.
        #[arg(long, default_value = "runs/ablate")]
        dir: PathBuf,
        /// Night frames rendered.
        #[arg(long, default_value_t = 400)]
        frames: usize,
    },
    /// Render a synthetic sequence (images and exact ground truth) to a folder.
    Synth {
        /// Output folder (docs/data-formats.md).
        #[arg(long)]
        out: PathBuf,
        /// A TOML file of `allday_synth::SynthConfig` keys; flags below override it.
        #[arg(long)]
        config: Option<PathBuf>,
        /// day, dusk or night.
        #[arg(long)]
        condition: Option<Condition>,
        /// Street seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Number of frames.
        #[arg(long)]
        frames: Option<usize>,
        /// Image width.
        #[arg(long)]
        width: Option<usize>,
        /// Image height.
        #[arg(long)]
        height: Option<usize>,
    },
    /// Neighbor2Neighbor denoising.
    Denoise {
        #[command(subcommand)]
        command: DenoiseCommand,
    },
    /// Oxford RobotCar: prepare images, write LiDAR ground truth, rebuild splits, report VO
    /// (docs/robotcar.md is the guide).
    Robotcar {
        #[command(subcommand)]
        command: RobotcarCommand,
    },
    /// KITTI raw: depth ground truth for a split list, as Monodepth2 exports it
    /// (docs/kitti.md is the guide).
    Kitti {
        #[command(subcommand)]
        command: KittiCommand,
    },
}

#[derive(Subcommand)]
enum KittiCommand {
    /// Depth ground truth for every frame of a split list (e.g. Monodepth2's
    /// splits/eigen/test_files.txt): the Velodyne projected as its export_gt_depth.py does,
    /// or with --improved the depth benchmark's annotated maps.
    GroundTruth {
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
    },
}

/// `eval --split`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum SplitArg {
    /// The test split.
    Test,
    /// The validation split.
    Val,
}

impl SplitArg {
    fn name(self) -> &'static str {
        match self {
            SplitArg::Test => "test",
            SplitArg::Val => "val",
        }
    }
}

/// `robotcar prepare --demosaic`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum DemosaicArg {
    /// Edge-directed green, colour-difference red and blue (the default).
    EdgeAware,
    /// The SDK's bilinear kernels.
    Bilinear,
}

/// `robotcar ground-truth --poses`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum PosesArg {
    /// `vo/vo.csv`.
    Vo,
    /// `gps/ins.csv`.
    Ins,
    /// `rtk.csv` (the RTK release).
    Rtk,
}

/// `robotcar ground-truth --mode`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum ModeArg {
    /// Interpolated poses, no chaining across VO gaps, each scan with its own time.
    Corrected,
    /// The Python SDK's behaviour, for cross-checks.
    Sdk,
}

/// How prepared images are made (shared by `prepare` and `ground-truth`, whose intrinsics follow them).
#[derive(clap::Args, Clone)]
struct PrepareArgs {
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

impl PrepareArgs {
    fn config(
        &self,
        demosaic: allday::robotcar_data::Demosaic,
    ) -> Result<allday::robotcar_data::PrepareConfig, Box<dyn std::error::Error>> {
        Ok(allday::robotcar_data::PrepareConfig {
            camera: allday::robotcar_data::Camera::from_name(&self.camera)?,
            width: self.width,
            height: self.height,
            crop_bottom: self.crop_bottom,
            demosaic,
        })
    }
}

#[derive(Subcommand)]
enum RobotcarCommand {
    /// Demosaic, undistort, crop and resize a traversal's images (resumable, idempotent).
    Prepare {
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
        image: PrepareArgs,
        /// Demosaicing: edge-aware, or bilinear (the SDK's).
        #[arg(long, value_enum, default_value_t = DemosaicArg::EdgeAware)]
        demosaic: DemosaicArg,
        /// Frames: all, paper-test, or a file of timestamps.
        #[arg(long, default_value = "all")]
        frames: String,
    },
    /// LiDAR depth ground truth (`lms_front`) for frames of a traversal.
    GroundTruth {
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
        image: PrepareArgs,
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
    },
    /// Rebuild the paper's splits from a traversal's metadata and compare with the paper's.
    Splits {
        /// The traversal folder (stereo.timestamps, vo/vo.csv, gps/gps.csv; gps/ins.csv if present).
        #[arg(long)]
        traversal: PathBuf,
        /// Where to write the rebuilt split files.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Triplet stride.
        #[arg(long, default_value_t = 1)]
        stride: usize,
    },
    /// VO gaps and drift against GPS.
    VoReport {
        /// The traversal folder.
        #[arg(long)]
        traversal: PathBuf,
        /// Also draw the aligned VO and GPS tracks into <PLOT>.svg and <PLOT>.png.
        #[arg(long)]
        plot: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum DenoiseCommand {
    /// Train on a folder of noisy images (no clean images needed).
    Train {
        /// Folder of noisy PNG / JPEG images.
        #[arg(long)]
        images: PathBuf,
        /// Where to write the model (safetensors).
        #[arg(long)]
        out: PathBuf,
        /// Optimiser steps.
        #[arg(long, default_value_t = 1500)]
        steps: usize,
        /// Crop side (a multiple of 64).
        #[arg(long, default_value_t = 64)]
        crop: usize,
        /// Crops per step.
        #[arg(long, default_value_t = 8)]
        batch: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Denoise every image of a folder into another (already written files are kept).
    Apply {
        /// The model; default: the one shipped with allday (docs/denoising.md).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Input folder.
        #[arg(long)]
        input: PathBuf,
        /// Output folder.
        #[arg(long)]
        output: PathBuf,
        /// Images per batch.
        #[arg(long, default_value_t = 4)]
        batch: usize,
    },
}

fn bar(total: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(total);
    let style = ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({per_sec}, eta {eta})")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    bar.set_style(style);
    bar.set_message(what.to_string());
    bar
}

/// A progress bar for training runs, fed by the run's events.
struct TrainBar {
    bar: ProgressBar,
}

impl TrainBar {
    fn new() -> Self {
        TrainBar { bar: ProgressBar::hidden() }
    }

    fn on(&mut self, event: &Event<'_>) {
        match event {
            Event::Start { first_step, total_steps, .. } => {
                self.bar = bar(*total_steps as u64, "training");
                self.bar.set_position(*first_step as u64);
            }
            Event::Step { report, samples_per_s, .. } => {
                self.bar.set_position(report.step as u64 + 1);
                self.bar.set_message(format!("loss {:.4}, {samples_per_s:.2} samples/s", report.loss));
            }
            Event::Validated(v) => {
                let depth = v.depth.map_or(String::new(), |d| format!(", Abs Rel {:.3}", d.abs_rel));
                self.bar.println(format!("step {}: validation photometric {:.4}{depth}", v.step, v.photometric));
            }
            Event::Checkpointed(path) => self.bar.set_message(format!("saved {}", path.display())),
        }
    }

    fn prepare(&mut self, p: &Preparation) {
        match p {
            Preparation::DenoiserStep(step, loss) => {
                self.bar.set_message(format!("denoiser fine-tuning step {} loss {loss:.5}", step + 1));
                self.bar.tick();
            }
            Preparation::Denoised(done, total) => {
                if *done == 1 {
                    self.bar = bar(*total as u64, "preparing the loss images");
                }
                self.bar.set_position(*done as u64);
            }
        }
    }
}

fn checkpoint_config(checkpoint: &Path) -> Result<Config, Box<dyn std::error::Error>> {
    let state = allday::checkpoint::read_state(checkpoint)?;
    Ok(Config::from_toml(&state.config, Some(&checkpoint.join("state.json")))?)
}

fn frame_selection(frames: &str) -> allday::robotcar::FrameSelection {
    use allday::robotcar::FrameSelection;
    match frames {
        "all" => FrameSelection::All,
        "paper-test" => FrameSelection::PaperTest,
        file => FrameSelection::File(PathBuf::from(file)),
    }
}

fn robotcar(command: RobotcarCommand) -> Result<(), Box<dyn std::error::Error>> {
    use allday::robotcar_data::{
        CameraModel, Demosaic, GroundTruthConfig, Lut, PixelRule, PoseFile, PoseMode, Traversal,
    };
    match command {
        RobotcarCommand::Prepare { traversal, lut, out, image, demosaic, frames } => {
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
            let wanted = allday::robotcar::select_frames(&traversal, config.camera, &frame_selection(&frames))?;
            let all = traversal.camera_timestamps(config.camera)?;
            let entries: Vec<_> = all.into_iter().filter(|e| wanted.binary_search(&e.timestamp).is_ok()).collect();
            let progress = bar(entries.len() as u64, "preparing");
            let report =
                allday::robotcar_data::prepare(&traversal, &lut, &model, &config, Some(&entries), &out, &|p| {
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
        }
        RobotcarCommand::GroundTruth {
            traversal,
            out,
            prepared,
            image,
            frames,
            poses,
            mode,
            before,
            after,
            occlusion_filter,
        } => {
            let config = image.config(Demosaic::EdgeAware)?;
            let traversal = Traversal::open(&traversal)?;
            let (mode, pixels) = match mode {
                ModeArg::Corrected => (PoseMode::Corrected, PixelRule::Corrected),
                ModeArg::Sdk => (PoseMode::SdkCompat, PixelRule::SdkCompat),
            };
            if !(before.is_finite() && after.is_finite() && before >= 0.0 && after >= 0.0) {
                return Err("--before / --after: must be non-negative seconds".into());
            }
            let recipe = GroundTruthConfig {
                before_us: (before * 1e6) as i64,
                after_us: (after * 1e6) as i64,
                mode,
                pixels,
                occlusion: occlusion_filter.then(allday::robotcar_data::lidar::OcclusionFilter::default),
            };
            let frames = allday::robotcar::select_frames(&traversal, config.camera, &frame_selection(&frames))?;
            let progress = bar(frames.len() as u64, "ground truth");
            let summary = allday::robotcar::write_ground_truth(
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
        }
        RobotcarCommand::Splits { traversal, out, stride } => {
            let report = allday::robotcar::rebuild(&Traversal::open(&traversal)?, stride, out.as_deref())?;
            println!("{}", report.markdown);
        }
        RobotcarCommand::VoReport { traversal, plot } => {
            println!("{}", allday::robotcar::vo_report(&Traversal::open(&traversal)?, plot.as_deref())?);
        }
    }
    Ok(())
}

fn run(cli: Cli) -> Result<(), Box<dyn std::error::Error>> {
    let device = candle_core::Device::Cpu;
    match cli.command {
        Command::Robotcar { command } => robotcar(command)?,
        Command::Kitti { command: KittiCommand::GroundTruth { data, split, improved, out } } => {
            let kind =
                if improved { allday_eval::KittiGroundTruth::Improved } else { allday_eval::KittiGroundTruth::Eigen };
            let out = match out {
                Some(o) => o,
                None => allday::data::ground_truth_dir(split.parent().unwrap_or(std::path::Path::new("."))),
            };
            let progress = bar(0, "ground truth");
            let summary = allday::kitti::write_ground_truth(&data, &split, kind, &out, |done, total| {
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
        }
        Command::Quickstart { minutes, dir, frames } => {
            let options = allday::quickstart::QuickstartOptions { dir, minutes, frames, ..Default::default() };
            let mut train_bar = TrainBar::new();
            let mut render_bar = ProgressBar::hidden();
            let report = allday::quickstart::quickstart(&options, &STOP, &device, |event| {
                use allday::quickstart::QuickstartEvent as Q;
                match event {
                    Q::Phase(what) => eprintln!("== {what}"),
                    Q::Rendered(done, total) => {
                        if done == 1 {
                            render_bar = bar(total as u64, "rendering");
                        }
                        render_bar.set_position(done as u64);
                    }
                    Q::Preparing(p) => train_bar.prepare(p),
                    Q::Training(e) => train_bar.on(e),
                    Q::Progress(row) => train_bar.bar.println(format!(
                        "after {} steps ({:.1} min): night Abs Rel {}",
                        row.steps,
                        row.minutes,
                        row.night_abs_rel.map_or("–".into(), |a| format!("{a:.3}"))
                    )),
                }
            })?;
            train_bar.bar.finish_and_clear();
            eprintln!("report: {}", report.display());
        }
        Command::Train { config, preset, data, dir, max_steps, minutes, resume, set } => {
            let mut c = match config {
                Some(path) => Config::from_file(&path)?,
                None => Config::preset(&preset)?,
            };
            if let Some(d) = data {
                c.data.path = d;
            }
            if let Some(d) = dir {
                c.run.dir = d;
            }
            c.run.max_steps = max_steps.unwrap_or(c.run.max_steps);
            c.run.max_minutes = minutes.unwrap_or(c.run.max_minutes);
            c.validate().map_err(|(key, reason)| format!("`{key}`: {reason}"))?;
            let c = c.with_overrides(&set)?;
            let bar = std::cell::RefCell::new(TrainBar::new());
            let summary = allday::session::train_session(
                &c,
                resume,
                &STOP,
                &device,
                |p| bar.borrow_mut().prepare(&p),
                |e| bar.borrow_mut().on(&e),
            )?;
            bar.borrow().bar.finish_and_clear();
            eprintln!(
                "{:?} after {} steps ({:.1} min, {} skipped); last checkpoint {}; log {}",
                summary.stop,
                summary.steps,
                summary.elapsed_s / 60.0,
                summary.skipped_steps,
                summary.last_checkpoint.map_or("none".into(), |p| p.display().to_string()),
                c.run.dir.join("log.jsonl").display()
            );
        }
        Command::Eval { checkpoint, predictions, kind, set, data, split, out } => {
            let mut c = match &checkpoint {
                Some(dir) => checkpoint_config(dir)?,
                None if data.is_none() => {
                    return Err(
                        "--predictions without --checkpoint needs --data (and --set for its size and source)".into()
                    );
                }
                None => Config::preset("full")?,
            };
            if let Some(d) = data {
                c.data.path = d;
            }
            let c = c.with_overrides(&set)?;
            let which = match split {
                SplitArg::Test => allday::data::SynthSplit::Test,
                SplitArg::Val => allday::data::SynthSplit::Val,
            };
            use allday::data::Dataset;
            use allday::evaluate::{
                ExternalMaps, Predictor, evaluate_dataset, evaluate_kitti, evaluate_synth, layout_prior, markdown,
            };
            let offsets = allday::session::offsets(&c);
            let session_split = match which {
                allday::data::SynthSplit::Test => allday::session::Split::Test,
                _ => allday::session::Split::Val,
            };
            let kitti_data = if c.data.source == allday::config::DataSource::Kitti {
                let d = &c.data;
                Some(allday::data::KittiDataset::open(
                    &d.path,
                    &d.split_dir,
                    session_split,
                    1,
                    &offsets,
                    d.width,
                    d.height,
                )?)
            } else {
                None
            };
            let (synth_data, other_data) = if c.data.source == allday::config::DataSource::Synth {
                let d =
                    allday::data::SynthDataset::open(&c.data.path, which, 1, &offsets, c.data.width, c.data.height)?;
                (Some(d), None)
            } else if kitti_data.is_some() {
                (None, None)
            } else {
                // Prepared RobotCar with LiDAR ground truth under <data.path>/ground_truth, or
                // a folder dataset with depth/ beside images/.
                (None, Some(allday::session::open_dataset(&c, session_split)?))
            };
            let label = if c.data.source == allday::config::DataSource::Robotcar { "robotcar" } else { "folder" };
            let samples = synth_data
                .as_ref()
                .map(|d| d.len())
                .or(other_data.as_ref().map(|d| d.len()))
                .or(kitti_data.as_ref().map(|d| d.len()))
                .unwrap_or(0);
            let score = |predictor: Predictor<'_>| -> allday::Result<allday::evaluate::Evaluation> {
                match (&synth_data, &other_data, &kitti_data) {
                    (Some(d), _, _) => evaluate_synth(predictor, &c, d, &device),
                    (None, Some(d), _) => evaluate_dataset(predictor, &c, d.as_ref(), label, &device),
                    (None, None, Some(d)) => evaluate_kitti(predictor, &c, d, &device),
                    (None, None, None) => {
                        Err(allday::AlldayError::Invalid { arg: "data", reason: "no dataset opened".into() })
                    }
                }
            };
            let (subject, model) = match (&predictions, &checkpoint) {
                (Some(path), _) => {
                    let maps = ExternalMaps::read(path, kind, samples)?;
                    (path.clone(), score(Predictor::Maps(&maps))?)
                }
                (None, Some(dir)) => {
                    let trainer = allday::train::Trainer::new(&c, &device)?;
                    allday::checkpoint::load_networks(dir, &trainer.depth, &trainer.motion)?;
                    (dir.clone(), score(Predictor::Networks { depth: &trainer.depth, motion: &trainer.motion })?)
                }
                (None, None) => return Err("--checkpoint or --predictions is required".into()),
            };
            let constant = score(Predictor::ConstantDepth)?;
            // The layout prior needs the training split's truth; without it, the table has none.
            let prior = allday::session::open_dataset(&c, allday::session::Split::Train)
                .and_then(|train| layout_prior(train.as_ref()))
                .ok();
            let layout = prior.as_deref().map(|p| score(Predictor::LayoutPrior(p))).transpose()?;
            let label = if predictions.is_some() { "predictions" } else { "model" };
            let mut rows = vec![(label, &model), ("constant depth", &constant)];
            if let Some(l) = &layout {
                rows.push(("layout prior (training truth)", l));
            }
            let md = format!(
                "# Evaluation of {}\n\nSplit `{}` of {}.\n\n{}",
                subject.display(),
                split.name(),
                c.data.path.display(),
                markdown(&rows)
            );
            std::fs::write(&out, &md).map_err(|e| format!("{}: {e}", out.display()))?;
            let json = out.with_extension("json");
            let body = serde_json::json!({ "checkpoint": checkpoint, "predictions": predictions, "split": split.name(), "model": model, "constant_depth": constant, "layout_prior": layout });
            std::fs::write(&json, serde_json::to_string_pretty(&body)?)
                .map_err(|e| format!("{}: {e}", json.display()))?;
            println!("{md}");
            eprintln!("wrote {} and {}", out.display(), json.display());
        }
        Command::Predict { checkpoint, out, fit, colormap, camera_height, intrinsics, pairs, inputs } => {
            let c = checkpoint_config(&checkpoint)?;
            let trainer = allday::train::Trainer::new(&c, &device)?;
            allday::checkpoint::load_networks(&checkpoint, &trainer.depth, &trainer.motion)?;
            let images = allday::predict::input_images(&inputs)?;
            let camera_file = intrinsics.map(|p| allday::data::read_intrinsics_file(&p)).transpose()?;
            let progress = bar(images.len() as u64, "predicting");
            let mut previous: Option<(String, allday::data::Frame)> = None;
            for input in &images {
                let file = &input.path;
                let image = allday::denoise::image::Image::open(file)?;
                let frame = allday::data::Frame { width: image.width, height: image.height, pixels: image.pixels };
                let stem = input.name.to_string_lossy().into_owned();
                let mut depth = allday::predict::predict_frame(&trainer.depth, &c, &frame, fit, &device)?;
                if let Some(h) = camera_height {
                    let camera = match &camera_file {
                        Some(k) => k.resized(frame.width, frame.height)?,
                        None => allday::predict::camera_of(file, &c)?.resized(frame.width, frame.height)?,
                    };
                    let scale = allday::predict::scale_from_camera_height(&depth, &camera, h)
                        .ok_or_else(|| format!("{}: no ground plane found for --camera-height", file.display()))?;
                    depth.iter_mut().for_each(|d| *d *= scale as f32);
                }
                allday::predict::write_depth(&out, &stem, &depth, frame.width, frame.height, colormap)?;
                if pairs {
                    if let Some((prev_stem, prev)) = &previous {
                        let (cm, bm, fm) = allday::predict::pair_maps(&trainer.motion, &c, prev, &frame, fit, &device)?;
                        for (name, img) in [("lighting_c", cm), ("lighting_b", bm), ("flow", fm)] {
                            if let Some(img) = img {
                                let path = out.join(format!("{prev_stem}_{name}.png"));
                                img.save(&path).map_err(|e| format!("{}: {e}", path.display()))?;
                            }
                        }
                    }
                    previous = Some((stem, frame));
                }
                progress.inc(1);
            }
            progress.finish();
            eprintln!("wrote depth for {} images to {}", images.len(), out.display());
        }
        Command::Ablate { steps, dir, frames } => {
            let options = allday::ablate::AblateOptions { dir, steps, frames, ..Default::default() };
            let mut train_bar = TrainBar::new();
            let table = allday::ablate::ablate(&options, &STOP, &device, |event| {
                use allday::ablate::AblateEvent as A;
                match event {
                    A::Run(v, done) => eprintln!("== {}{}", v.label, if done { " (finished, skipped)" } else { "" }),
                    A::Preparing(p) => train_bar.prepare(p),
                    A::Training(e) => train_bar.on(e),
                }
            })?;
            train_bar.bar.finish_and_clear();
            println!("{}", std::fs::read_to_string(&table)?);
            eprintln!("table: {}", table.display());
        }
        Command::Synth { out, config, condition, seed, frames, width, height } => {
            let mut c = match config {
                Some(path) => SynthConfig::from_file(&path)?,
                None => SynthConfig::default(),
            };
            c.condition = condition.unwrap_or(c.condition);
            c.seed = seed.unwrap_or(c.seed);
            c.frames = frames.unwrap_or(c.frames);
            c.width = width.unwrap_or(c.width);
            c.height = height.unwrap_or(c.height);
            let sequence = Sequence::new(&c)?;
            let progress = bar(c.frames as u64, "rendering");
            let written = write_sequence(&sequence, &out, |done, _| progress.set_position(done as u64))?;
            progress.finish();
            eprintln!(
                "wrote {} frames to {} ({} / {} / {} train / val / test triplets)",
                written.frames,
                out.display(),
                written.splits.train_stride_1.len(),
                written.splits.val.len(),
                written.splits.test.len()
            );
        }
        Command::Denoise { command: DenoiseCommand::Train { images, out, steps, crop, batch, seed } } => {
            let images = load_folder(&images)?;
            let device = candle_core::Device::Cpu;
            let net = Unet::initialised_scaled(seed, 1.0, &device)?;
            let config = TrainConfig { steps, batch, crop, seed, ..Default::default() };
            let progress = bar(steps as u64, "training");
            Trainer::new(&net, config, Noise::AsIs)?.run(&images, |log| {
                progress.set_position(log.step as u64 + 1);
                progress.set_message(format!("training, loss {:.5}", log.loss));
            })?;
            progress.finish();
            net.save(&out)?;
            eprintln!("wrote {}", out.display());
        }
        Command::Denoise { command: DenoiseCommand::Apply { model, input, output, batch } } => {
            let device = candle_core::Device::Cpu;
            let net = match model {
                Some(path) => Unet::load(&path, &device)?,
                None => Unet::shipped(&device)?,
            };
            let n = denoise_folder(&Denoiser::new(&net), &input, &output, batch, &device)?;
            eprintln!("denoised {n} images into {}", output.display());
        }
    }
    Ok(())
}

fn main() {
    if std::env::var_os(allday::threads::CANDLE_SPIN_LIMIT_VAR).is_some() {
        // The user chose candle's spin limit: keep it, set the rest.
        allday::allocator::retain_freed_memory();
    } else {
        // SAFETY: first thing in the process, before any thread exists.
        #[allow(unsafe_code)]
        unsafe {
            allday::threads::configure_cpu_process()
        };
    }
    let cli = Cli::parse();
    if let Err(e) = ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("\nstopping after this step (Ctrl-C again to quit at once)");
    }) {
        eprintln!("warning: no Ctrl-C handler: {e}");
    }
    if let Err(e) = run(cli) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
