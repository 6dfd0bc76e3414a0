//! The denoising experiment of docs/denoising.md: Neighbor2Neighbor trained only on noisy
//! synthetic night frames, against the noisy input and tuned classical baselines, on
//! held-out frames with clean truth, at three noise levels.
//!
//! `cargo run --release -p allday-denoise --example night_denoising -- <out-dir> [steps] [init.safetensors lr]`
//! With a checkpoint, training continues from it (at learning rate `lr`).
//! Writes the model, a loss log and a before/after image to <out-dir>, and prints the
//! Markdown table.

use allday_denoise::quality::{bilateral, gaussian_blur, psnr, ssim};
use allday_denoise::{Denoiser, Image, ImageTensors, TrainConfig, Unet};
use allday_ops::SeededRng;
use allday_synth::color::response;
use allday_synth::config::NoiseConfig;
use allday_synth::sensor::NoiseModel;
use allday_synth::{Condition, Sequence, SynthConfig};
use candle_core::Device;
use std::path::PathBuf;
use std::time::Instant;

mod common;

const W: usize = 320;
const H: usize = 192;

/// A rendered night frame: clean truth, linear signal and the gain its noise depends on.
struct Truth {
    clean: Image,
    signal: Vec<[f32; 3]>,
    gain: f64,
}

fn render(seed: u64, frames: usize, every: usize) -> Vec<Truth> {
    let config = SynthConfig { seed, condition: Condition::Night, width: W, height: H, frames, ..Default::default() };
    Sequence::new(&config)
        .expect("valid config")
        .frames()
        .filter(|f| f.index % every == 0)
        .map(|f| Truth {
            clean: Image::new(W, H, f.clean.data.clone()).expect("size"),
            signal: f.signal.data.clone(),
            gain: f.exposure.gain,
        })
        .collect()
}

/// The renderer's noise model at `gain_multiplier`, applied to the clean signal.
fn noisy(t: &Truth, gain_multiplier: f64, stream: u64) -> Image {
    let config = NoiseConfig { gain_multiplier, ..Default::default() };
    let model = NoiseModel::new(&config, t.gain);
    let mut rng = SeededRng::new(99).fork(stream);
    let pixels = t.signal.iter().map(|s| s.map(|v| response(model.sample(v, &mut rng)))).collect();
    Image::new(W, H, pixels).expect("size")
}

fn mean_psnr(pairs: &[(Image, &Image)]) -> f64 {
    pairs.iter().map(|(a, b)| psnr(a, b).expect("sizes")).sum::<f64>() / pairs.len() as f64
}

fn noisy_psnr(frames: &[Truth], gm: f64) -> f64 {
    let pairs: Vec<(Image, &Image)> =
        frames.iter().enumerate().map(|(i, t)| (noisy(t, gm, 1000 + i as u64), &t.clean)).collect();
    mean_psnr(&pairs)
}

/// The gain multiplier that puts the noisy input at `target` dB on `frames` (bisection in log).
fn multiplier_for(frames: &[Truth], target: f64) -> f64 {
    let (mut lo, mut hi) = (-6.0f64, 8.0f64); // log2 of the multiplier; more gain, lower PSNR
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if noisy_psnr(frames, mid.exp2()) > target { lo = mid } else { hi = mid }
    }
    (0.5 * (lo + hi)).exp2()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().unwrap_or_else(|| "runs/denoise".into()));
    let steps: usize = args.next().map_or(Ok(1200), |s| s.parse())?;
    let init = args.next().map(PathBuf::from);
    let learning_rate: f64 = args.next().map_or(Ok(3e-4), |s| s.parse())?;
    std::fs::create_dir_all(&out)?;
    let start = Instant::now();
    // Geographically distinct streets: train on four, tune on one, test on two.
    let train: Vec<Truth> = [101u64, 102, 103, 104].iter().flat_map(|&s| render(s, 48, 4)).collect();
    let val = render(201, 32, 4);
    let test: Vec<Truth> = [301u64, 302].iter().flat_map(|&s| render(s, 48, 8)).collect();
    eprintln!(
        "rendered {} / {} / {} frames in {:.0} s",
        train.len(),
        val.len(),
        test.len(),
        start.elapsed().as_secs_f64()
    );

    let levels =
        [("renderer default", 1.0), ("~30 dB", multiplier_for(&val, 30.0)), ("~20 dB", multiplier_for(&val, 20.0))];
    for (name, gm) in levels {
        eprintln!("level {name}: gain multiplier {gm:.3}, val noisy PSNR {:.2} dB", noisy_psnr(&val, gm));
    }

    // Tune the classical baselines on the validation frames, per level.
    let sigmas = [0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0];
    let bilateral_grid: Vec<(f64, f64)> =
        [1.0, 1.5, 2.0, 3.0].iter().flat_map(|&s| [0.03, 0.06, 0.1, 0.15, 0.2, 0.3, 0.5].map(|r| (s, r))).collect();
    let mut tuned = Vec::new();
    for (li, (_, gm)) in levels.iter().enumerate() {
        let inputs: Vec<Image> =
            val.iter().enumerate().map(|(i, t)| noisy(t, *gm, 2000 + 100 * li as u64 + i as u64)).collect();
        let score = |f: &dyn Fn(&Image) -> Image| {
            let pairs: Vec<(Image, &Image)> = inputs.iter().zip(&val).map(|(n, t)| (f(n), &t.clean)).collect();
            mean_psnr(&pairs)
        };
        let best_sigma = sigmas
            .iter()
            .copied()
            .max_by(|a, b| score(&|n| gaussian_blur(n, *a)).total_cmp(&score(&|n| gaussian_blur(n, *b))))
            .unwrap();
        let best_bilateral = bilateral_grid
            .iter()
            .copied()
            .max_by(|a, b| score(&|n| bilateral(n, a.0, a.1)).total_cmp(&score(&|n| bilateral(n, b.0, b.1))))
            .unwrap();
        eprintln!("level {li}: gaussian sigma {best_sigma}, bilateral {best_bilateral:?}");
        tuned.push((best_sigma, best_bilateral));
    }

    // Train one network on the noisy training frames of all three levels: noisy images only.
    let images: Vec<Image> = levels
        .iter()
        .enumerate()
        .flat_map(|(li, (_, gm))| {
            train.iter().enumerate().map(move |(i, t)| noisy(t, *gm, 3000 + 1000 * li as u64 + i as u64))
        })
        .collect();
    let dev = Device::Cpu;
    let net = match &init {
        Some(path) => Unet::load(path, &dev)?,
        None => Unet::initialised_scaled(0, 1.0, &dev)?,
    };
    let seed = if init.is_some() { 2 } else { 1 };
    let config = TrainConfig { steps, batch: 8, crop: 64, seed, learning_rate, ..Default::default() };
    let train_s = common::train_logged(&net, config, &images, &out.join("loss.csv"))?;
    net.save(out.join("n2n-synth-night.safetensors"))?;

    // Evaluate on the held-out streets.
    let denoiser = Denoiser::new(&net);
    println!(
        "| noise level | noisy input PSNR / SSIM | Gaussian blur (tuned) | bilateral (tuned) | N2N (ours) | N2N - input | N2N - best classical |"
    );
    println!("|---|---|---|---|---|---:|---:|");
    let mut sheet = Vec::new();
    let mut infer_s = 0.0;
    for (li, (name, gm)) in levels.iter().enumerate() {
        let (sigma, (ss, sr)) = tuned[li];
        let mut sums = [[0.0f64; 2]; 4];
        for (i, t) in test.iter().enumerate() {
            let n = noisy(t, *gm, 5000 + 100 * li as u64 + i as u64);
            let t0 = Instant::now();
            let d = Image::from_tensor(&denoiser.denoise(&n.to_tensor(&dev)?)?, 0)?;
            infer_s += t0.elapsed().as_secs_f64();
            let outputs = [n.clone(), gaussian_blur(&n, sigma), bilateral(&n, ss, sr), d.clone()];
            for (k, o) in outputs.iter().enumerate() {
                sums[k][0] += psnr(o, &t.clean)?;
                sums[k][1] += ssim(o, &t.clean)?;
            }
            if i == 3 && li != 1 {
                sheet.push([n, outputs[2].clone(), d, t.clean.clone()]);
            }
        }
        let m = |k: usize, j: usize| sums[k][j] / test.len() as f64;
        let cell = |k: usize| format!("{:.2} dB / {:.3}", m(k, 0), m(k, 1));
        println!(
            "| {name} (gain x{gm:.2}) | {} | {} (sigma {sigma}) | {} (sigma_s {ss}, sigma_r {sr}) | {} | {:+.2} dB | {:+.2} dB |",
            cell(0),
            cell(1),
            cell(2),
            cell(3),
            m(3, 0) - m(0, 0),
            m(3, 0) - m(1, 0).max(m(2, 0))
        );
    }
    // Before / after: a crop of one test frame per shown level, columns noisy | bilateral | N2N | clean.
    let sheet: Vec<Vec<Image>> = sheet.into_iter().map(Vec::from).collect();
    let img = common::crop_sheet(&sheet);
    img.save(out.join("denoise-night.png"))?;
    eprintln!(
        "trained {steps} steps in {train_s:.0} s ({:.2} s/step); inference {:.2} s per 320x192 frame; total {:.0} s",
        train_s / steps as f64,
        infer_s / (3 * test.len()) as f64,
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
