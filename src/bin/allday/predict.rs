//! `allday predict`: depth (and with --pairs the lighting maps and residual flow) for
//! images, folders and lists.

use crate::progress::bar;
use crate::train::checkpoint_config;
use allday::data::Frame;
use allday::predict::{Colormap, Fit};
use anyhow::{Context, anyhow};
use candle_core::Device;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct PredictArgs {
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
    #[command(flatten)]
    pub device: crate::DeviceArg,
}

pub fn run(args: PredictArgs, device: &Device) -> anyhow::Result<()> {
    let PredictArgs { checkpoint, out, fit, colormap, camera_height, intrinsics, pairs, inputs, .. } = args;
    let c = checkpoint_config(&checkpoint)?;
    let trainer = allday::train::Trainer::new(&c, device)?;
    allday::checkpoint::load_networks(&checkpoint, &trainer.depth, &trainer.motion)?;
    let images = allday::predict::input_images(&inputs)?;
    let camera_file = intrinsics.map(|p| allday::data::read_intrinsics_file(&p)).transpose()?;
    let progress = bar(images.len() as u64, "predicting");
    let mut previous: Option<(String, Frame)> = None;
    for input in &images {
        let file = &input.path;
        let frame = Frame::open(file)?;
        let stem = input.name.to_string_lossy().into_owned();
        let mut depth = allday::predict::predict_frame(&trainer.depth, &c, &frame, fit, device)?;
        if let Some(h) = camera_height {
            let camera = match &camera_file {
                Some(k) => k.resized(frame.width, frame.height)?,
                None => allday::predict::camera_of(file, &c)?.resized(frame.width, frame.height)?,
            };
            let scale = allday::predict::scale_from_camera_height(&depth, &camera, h)
                .ok_or_else(|| anyhow!("{}: no ground plane found for --camera-height", file.display()))?;
            depth.iter_mut().for_each(|d| *d *= scale as f32);
        }
        allday::predict::write_depth(&out, &stem, &depth, frame.width, frame.height, colormap)?;
        if pairs {
            if let Some((prev_stem, prev)) = &previous {
                let (cm, bm, fm) = allday::predict::pair_maps(&trainer.motion, &c, prev, &frame, fit, device)?;
                for (name, img) in [("lighting_c", cm), ("lighting_b", bm), ("flow", fm)] {
                    if let Some(img) = img {
                        let path = out.join(format!("{prev_stem}_{name}.png"));
                        img.save(&path).with_context(|| format!("writing {}", path.display()))?;
                    }
                }
            }
            previous = Some((stem, frame));
        }
        progress.inc(1);
    }
    progress.finish();
    eprintln!("wrote depth for {} images to {}", images.len(), out.display());
    Ok(())
}
