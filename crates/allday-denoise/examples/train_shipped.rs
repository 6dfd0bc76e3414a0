//! Trains the denoiser that ships with allday (`models/n2n-synth.safetensors`): the stand-in
//! for the paper's ImageNet-trained Neighbor2Neighbor model, trained with this crate's own
//! code on noisy synthetic frames only (no clean image is ever seen), so that a training run
//! does not spend its minutes training a denoiser. See docs/denoising.md.
//!
//! `cargo run --release -p allday-denoise --example train_shipped -- <out.safetensors> [steps] [init.safetensors lr]`
//!
//! Frames: streets 101-104 (48 frames each, every 4th), dusk and night, at the sizes the
//! presets train at (128x64, 192x96, 320x192), with the renderer's own camera noise at its
//! default gain and, at night, at half and four times that gain (other cameras). The held-out
//! streets of `denoiser_table` (201, 301, 302) are never rendered here. Writes the model and
//! `<out>.loss.csv`.

use allday_denoise::{Image, TrainConfig, Unet};
use allday_ops::SeededRng;
use allday_synth::color::response;
use allday_synth::config::NoiseConfig;
use allday_synth::sensor::NoiseModel;
use allday_synth::{Condition, Sequence, SynthConfig};
use candle_core::Device;
use std::path::PathBuf;
use std::time::Instant;

mod common;

/// (condition, width, height, gain multipliers) of the training frames.
const SETS: [(Condition, usize, usize, &[f64]); 6] = [
    (Condition::Dusk, 128, 64, &[1.0]),
    (Condition::Night, 128, 64, &[1.0, 0.5, 4.0]),
    (Condition::Dusk, 192, 96, &[1.0]),
    (Condition::Night, 192, 96, &[1.0]),
    (Condition::Dusk, 320, 192, &[1.0]),
    (Condition::Night, 320, 192, &[1.0, 0.5, 4.0]),
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().unwrap_or_else(|| "models/n2n-synth.safetensors".into()));
    let steps: usize = args.next().map_or(Ok(2000), |s| s.parse())?;
    let init = args.next().map(PathBuf::from);
    let learning_rate: f64 = args.next().map_or(Ok(3e-4), |s| s.parse())?;
    let start = Instant::now();
    let mut images = Vec::new();
    for (set, (condition, width, height, gains)) in SETS.iter().enumerate() {
        for street in [101u64, 102, 103, 104] {
            let config = SynthConfig {
                seed: street,
                condition: *condition,
                width: *width,
                height: *height,
                frames: 48,
                ..Default::default()
            };
            for frame in Sequence::new(&config)?.frames().filter(|f| f.index % 4 == 0) {
                for (g, &gain_multiplier) in gains.iter().enumerate() {
                    let model =
                        NoiseModel::new(&NoiseConfig { gain_multiplier, ..Default::default() }, frame.exposure.gain);
                    let mut rng =
                        SeededRng::new(7).fork(((set * 10 + g) * 1000) as u64 + street * 64 + frame.index as u64);
                    let pixels =
                        frame.signal.data.iter().map(|s| s.map(|v| response(model.sample(v, &mut rng)))).collect();
                    images.push(Image::new(*width, *height, pixels)?);
                }
            }
        }
        eprintln!(
            "rendered set {set} ({condition} {width}x{height}): {} images so far, {:.0} s",
            images.len(),
            start.elapsed().as_secs_f64()
        );
    }
    let device = Device::Cpu;
    let net = match &init {
        Some(path) => Unet::load(path, &device)?,
        None => Unet::initialised_scaled(0, 1.0, &device)?,
    };
    let seed = if init.is_some() { 2 } else { 1 };
    let config = TrainConfig { steps, batch: 8, crop: 64, seed, learning_rate, ..Default::default() };
    if let Some(parent) = out.parent() {
        std::fs::create_dir_all(parent)?;
    }
    let train_s = common::train_logged(&net, config, &images, &out.with_extension("loss.csv"))?;
    net.save(&out)?;
    eprintln!("trained {steps} steps on {} images in {:.0} s; wrote {}", images.len(), train_s, out.display());
    Ok(())
}
