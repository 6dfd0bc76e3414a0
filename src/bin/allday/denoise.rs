//! `allday denoise train | apply`.

use crate::progress::bar;
use allday::denoise::{Denoiser, DenoiserTrainer, Noise, TrainConfig, Unet, denoise_folder, image::load_folder};
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum DenoiseCommand {
    /// Train on a folder of noisy images (no clean images needed).
    Train(TrainArgs),
    /// Denoise every image of a folder into another (already written files are kept).
    Apply(ApplyArgs),
}

#[derive(clap::Args)]
pub struct TrainArgs {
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
    #[command(flatten)]
    pub device: crate::DeviceArg,
}

#[derive(clap::Args)]
pub struct ApplyArgs {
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
    #[command(flatten)]
    pub device: crate::DeviceArg,
}

pub fn run(command: DenoiseCommand) -> anyhow::Result<()> {
    match command {
        DenoiseCommand::Train(TrainArgs { images, out, steps, crop, batch, seed, device }) => {
            let device = &device.open()?;
            let images = load_folder(&images)?;
            let net = Unet::initialised_scaled(seed, 1.0, device)?;
            let config = TrainConfig { steps, batch, crop, seed, ..Default::default() };
            let progress = bar(steps as u64, "training");
            DenoiserTrainer::new(&net, config, Noise::AsIs)?.run(&images, |log| {
                progress.set_position(log.step as u64 + 1);
                progress.set_message(format!("training, loss {:.5}", log.loss));
            })?;
            progress.finish();
            net.save(&out)?;
            eprintln!("wrote {}", out.display());
        }
        DenoiseCommand::Apply(ApplyArgs { model, input, output, batch, device }) => {
            let device = &device.open()?;
            let net = match model {
                Some(path) => Unet::load(&path, device)?,
                None => Unet::shipped(device)?,
            };
            let n = denoise_folder(&Denoiser::new(&net), &input, &output, batch, device)?;
            eprintln!("denoised {n} images into {}", output.display());
        }
    }
    Ok(())
}
