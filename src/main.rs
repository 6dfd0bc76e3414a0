//! The `allday` command line. Today: `synth` (render a synthetic sequence to disk) and
//! `denoise train | apply` (Neighbor2Neighbor); the training subcommands follow.

use allday::denoise::{Denoiser, Noise, TrainConfig, Trainer, Unet, denoise_folder, image::load_folder};
use allday::synth::{Condition, Sequence, SynthConfig, write::write_sequence};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "allday", version, about = "Self-supervised monocular depth by day and by night")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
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
        /// The model.
        #[arg(long)]
        model: PathBuf,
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

fn run(cli: Cli) -> Result<(), Box<dyn std::error::Error>> {
    match cli.command {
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
            let net = Unet::load(&model, &device)?;
            let n = denoise_folder(&Denoiser::new(&net), &input, &output, batch, &device)?;
            eprintln!("denoised {n} images into {}", output.display());
        }
    }
    Ok(())
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
