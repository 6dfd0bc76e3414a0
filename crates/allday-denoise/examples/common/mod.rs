//! What the denoising examples share: a logged training run and the before/after sheet.
// Each example uses part of this module.
#![allow(dead_code)]

use allday_denoise::{DenoiserTrainer, Image, Noise, TrainConfig, Unet};
use std::io::Write;
use std::path::Path;
use std::time::Instant;

/// Trains `net` on the noisy `images` with `config`, logging every step to `csv` and every
/// 100th to stderr; returns the training seconds.
pub fn train_logged(
    net: &Unet,
    config: TrainConfig,
    images: &[Image],
    csv: &Path,
) -> Result<f64, Box<dyn std::error::Error>> {
    let mut log = std::fs::File::create(csv)?;
    writeln!(log, "step,loss,reconstruction,regularisation,learning_rate,gamma")?;
    let start = Instant::now();
    DenoiserTrainer::new(net, config, Noise::AsIs)?.run(images, |l| {
        let _ = writeln!(
            log,
            "{},{:.6},{:.6},{:.6},{:.2e},{:.4}",
            l.step, l.loss, l.reconstruction, l.regularisation, l.learning_rate, l.gamma
        );
        if l.step % 100 == 0 {
            eprintln!("step {} loss {:.5} ({:.0} s)", l.step, l.loss, start.elapsed().as_secs_f64());
        }
    })?;
    Ok(start.elapsed().as_secs_f64())
}

/// One row per entry of `rows`, one column per image: the 160x96 crop at (120, 70) of
/// each, upscaled 2x, 4 px apart on white.
pub fn crop_sheet(rows: &[Vec<Image>]) -> image::RgbImage {
    let (cw, ch, x0, y0, gap) = (160usize, 96usize, 120usize, 70usize, 4usize);
    let columns = rows.first().map_or(0, Vec::len);
    let mut sheet = image::RgbImage::from_pixel(
        (columns * (2 * cw + gap)).saturating_sub(gap) as u32,
        (rows.len() * (2 * ch + gap)).saturating_sub(gap) as u32,
        image::Rgb([255, 255, 255]),
    );
    for (r, row) in rows.iter().enumerate() {
        for (c, im) in row.iter().enumerate() {
            for y in 0..2 * ch {
                for x in 0..2 * cw {
                    let p = im.pixels[(y0 + y / 2) * im.width + x0 + x / 2];
                    sheet.put_pixel(
                        (c * (2 * cw + gap) + x) as u32,
                        (r * (2 * ch + gap) + y) as u32,
                        image::Rgb(p.map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)),
                    );
                }
            }
        }
    }
    sheet
}
