//! The loss images' PSNR table of docs/denoising.md: for each denoiser given (the shipped
//! one by default), the noisy frame, the denoised frame and the guarded loss image
//! ([`Guard::SHIPPED`]) against the renderer's clean truth, by day, at dusk and at night,
//! at the presets' sizes, on held-out streets (301 and 302) never used in training. The
//! guard's thresholds are calibrated on validation street 201 (printed beside the shipped
//! ones); the test streets only score them.
//!
//! `cargo run --release -p allday-denoise --example denoiser_table -- [out-dir] [label=model.safetensors ...]`
//!
//! Writes `table.md` and `loss-images.png` (crops at 320x192: noisy, denoised, guarded,
//! clean; rows day, dusk, night) to out-dir (default `runs/denoiser-table`).

use allday_denoise::quality::psnr;
use allday_denoise::{Denoiser, Guard, Image, ImageTensors, Unet, noise_sigma};
use allday_synth::{Condition, Sequence, SynthConfig};
use candle_core::Device;
use std::fmt::Write as _;
use std::path::PathBuf;

mod common;

const SIZES: [(usize, usize); 3] = [(128, 64), (192, 96), (320, 192)];

/// A held-out frame: noisy render, clean truth.
struct Pair {
    noisy: Image,
    clean: Image,
}

fn render(
    seed: u64,
    condition: Condition,
    (width, height): (usize, usize),
    frames: usize,
    every: usize,
) -> Result<Vec<Pair>, Box<dyn std::error::Error>> {
    let config = SynthConfig { seed, condition, width, height, frames, ..Default::default() };
    let mut pairs = Vec::new();
    for f in Sequence::new(&config)?.frames().filter(|f| f.index % every == 0) {
        pairs.push(Pair {
            noisy: Image::new(width, height, f.rgb.data.clone())?,
            clean: Image::new(width, height, f.clean.data.clone())?,
        });
    }
    Ok(pairs)
}

/// Per frame: noisy and denoised PSNR, estimated sigma, the denoised copy, and the loss
/// image's squared error as a function of the denoised weight w (the blend of two images in
/// [0, 1] stays in [0, 1], so it is exactly `quad[0] w^2 + 2 quad[1] w + quad[2]`).
struct Scored {
    noisy_db: f64,
    denoised_db: f64,
    sigma: f64,
    denoised: Image,
    quad: [f64; 3],
}

impl Scored {
    /// PSNR of the loss image with denoised weight `w`.
    fn db_at(&self, w: f64) -> f64 {
        let [a, b, c] = self.quad;
        10.0 * (1.0 / (a * w * w + 2.0 * b * w + c).max(1e-20)).log10()
    }

    /// The weight that would be best for this frame (needs the clean truth: an oracle).
    fn oracle_weight(&self) -> f64 {
        if self.quad[0] > 0.0 { (-self.quad[1] / self.quad[0]).clamp(0.0, 1.0) } else { 0.0 }
    }
}

fn score(denoiser: &Denoiser, pairs: &[Pair]) -> Result<Vec<Scored>, Box<dyn std::error::Error>> {
    let dev = Device::Cpu;
    pairs
        .iter()
        .map(|p| {
            let denoised = Image::from_tensor(&denoiser.denoise(&p.noisy.to_tensor(&dev)?)?, 0)?;
            let mut quad = [0.0f64; 3];
            for ((r, d), c) in p.noisy.pixels.iter().zip(&denoised.pixels).zip(&p.clean.pixels) {
                for k in 0..3 {
                    let (r, d, c) = (r[k].clamp(0.0, 1.0) as f64, d[k].clamp(0.0, 1.0) as f64, c[k] as f64);
                    quad[0] += (d - r) * (d - r);
                    quad[1] += (d - r) * (r - c);
                    quad[2] += (r - c) * (r - c);
                }
            }
            let n = 3.0 * p.noisy.pixels.len() as f64;
            Ok(Scored {
                noisy_db: psnr(&p.noisy, &p.clean)?,
                denoised_db: psnr(&denoised, &p.clean)?,
                sigma: noise_sigma(&p.noisy)?,
                denoised,
                quad: quad.map(|q| q / n),
            })
        })
        .collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().unwrap_or_else(|| "runs/denoiser-table".into()));
    let mut models: Vec<(String, Option<PathBuf>)> = args
        .map(|a| match a.split_once('=') {
            Some((label, path)) => (label.to_string(), Some(PathBuf::from(path))),
            None => (a.clone(), Some(PathBuf::from(a))),
        })
        .collect();
    if models.is_empty() {
        models.push(("shipped".into(), None));
    }
    std::fs::create_dir_all(&out)?;
    let dev = Device::Cpu;
    let mut md = String::new();
    let mut sheet: Vec<[Image; 4]> = Vec::new();
    for (label, path) in &models {
        let net = match path {
            Some(p) => Unet::load(p, &dev)?,
            None => Unet::shipped(&dev)?,
        };
        let denoiser = Denoiser::new(&net);
        // Calibration on the validation street: every (raw_below, denoised_above) pair of a
        // grid, kept when no frame of any condition and size loses more than 0.2 dB against
        // its noisy input; the best mean night gain wins.
        let mut val = Vec::new();
        for condition in Condition::ALL {
            for size in SIZES {
                let scored = score(&denoiser, &render(201, condition, size, 32, 4)?)?;
                val.push((condition, scored));
            }
        }
        let grid: Vec<f64> = (1..=40).map(|i| 0.001 * i as f64).collect();
        let mut best: Option<(f64, Guard)> = None;
        for (i, &lo) in grid.iter().enumerate() {
            for &hi in &grid[i + 1..] {
                let guard = Guard { raw_below: lo, denoised_above: hi };
                let (mut ok, mut night_gain, mut n) = (true, 0.0, 0);
                for (condition, scored) in &val {
                    for s in scored {
                        let gain = s.db_at(guard.weight(s.sigma)) - s.noisy_db;
                        ok &= gain >= -0.2;
                        if *condition == Condition::Night {
                            night_gain += gain;
                            n += 1;
                        }
                    }
                }
                let night_gain = night_gain / n as f64;
                if ok && best.is_none_or(|(g, _)| night_gain > g) {
                    best = Some((night_gain, guard));
                }
            }
        }
        writeln!(md, "## {label}\n")?;
        match best {
            Some((g, guard)) => writeln!(
                md,
                "Calibrated on validation street 201: raw below sigma {:.3}, denoised above {:.3} \
                 (mean night gain {g:+.2} dB); shipped guard: {:.3} / {:.3}.\n",
                guard.raw_below,
                guard.denoised_above,
                Guard::SHIPPED.raw_below,
                Guard::SHIPPED.denoised_above
            )?,
            None => writeln!(md, "Calibration: no guard of the grid keeps every validation frame within 0.2 dB.\n")?,
        }
        writeln!(
            md,
            "| condition | size | noisy input | denoised | guarded (shipped guard) | guarded - noisy (mean / worst frame) | estimated sigma (min-max) | denoised weight (min-max) | oracle weight (mean) |"
        )?;
        writeln!(md, "|---|---|---:|---:|---:|---:|---|---|---:|")?;
        for condition in Condition::ALL {
            for size in SIZES {
                let mut pairs: Vec<Pair> = render(301, condition, size, 48, 8)?;
                pairs.extend(render(302, condition, size, 48, 8)?);
                let scored = score(&denoiser, &pairs)?;
                let n = pairs.len() as f64;
                let mean = |f: &dyn Fn(&Scored) -> f64| scored.iter().map(f).sum::<f64>() / n;
                let guarded: Vec<f64> = scored.iter().map(|s| s.db_at(Guard::SHIPPED.weight(s.sigma))).collect();
                let gains: Vec<f64> = guarded.iter().zip(&scored).map(|(g, s)| g - s.noisy_db).collect();
                let worst = gains.iter().copied().fold(f64::INFINITY, f64::min);
                let sigmas: Vec<f64> = scored.iter().map(|s| s.sigma).collect();
                let range = |v: &[f64]| {
                    (
                        v.iter().copied().fold(f64::INFINITY, f64::min),
                        v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                    )
                };
                let (s_lo, s_hi) = range(&sigmas);
                let weights: Vec<f64> = sigmas.iter().map(|&s| Guard::SHIPPED.weight(s)).collect();
                let (w_lo, w_hi) = range(&weights);
                writeln!(
                    md,
                    "| {condition} | {}x{} | {:.2} dB | {:.2} dB | {:.2} dB | {:+.2} / {:+.2} dB | {s_lo:.4}-{s_hi:.4} | {w_lo:.2}-{w_hi:.2} | {:.2} |",
                    size.0,
                    size.1,
                    mean(&|s| s.noisy_db),
                    mean(&|s| s.denoised_db),
                    guarded.iter().sum::<f64>() / n,
                    gains.iter().sum::<f64>() / n,
                    worst,
                    mean(&|s| s.oracle_weight())
                )?;
                if size == (320, 192) && sheet.len() < 3 {
                    let (p, s) = (&pairs[1], &scored[1]);
                    let g = Guard::SHIPPED.apply(&p.noisy, &s.denoised)?.0;
                    sheet.push([p.noisy.clone(), s.denoised.clone(), g, p.clean.clone()]);
                }
            }
        }
        writeln!(md)?;
        eprintln!("{md}");
    }
    std::fs::write(out.join("table.md"), &md)?;
    print!("{md}");
    // Crops of one test frame per condition, upscaled 2x: noisy | denoised | guarded | clean.
    let sheet: Vec<Vec<Image>> = sheet.into_iter().map(Vec::from).collect();
    let img = common::crop_sheet(&sheet);
    img.save(out.join("loss-images.png"))?;
    Ok(())
}
