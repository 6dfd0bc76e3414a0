//! Image quality against clean truth (PSNR, SSIM) and the classical baselines the network
//! is compared with (Gaussian blur, bilateral filter), on host images.

use crate::error::{DenoiseError, Result};
use crate::image::Image;
use rayon::prelude::*;

fn same_size(a: &Image, b: &Image) -> Result<()> {
    if (a.width, a.height) != (b.width, b.height) {
        return Err(DenoiseError::invalid(
            "images",
            format!("sizes differ: {}x{} vs {}x{}", a.width, a.height, b.width, b.height),
        ));
    }
    Ok(())
}

/// Peak signal-to-noise ratio in dB for peak 1, over all pixels and channels; `test` is
/// clamped to [0, 1] first (as an 8-bit image would be).
pub fn psnr(test: &Image, truth: &Image) -> Result<f64> {
    same_size(test, truth)?;
    let se: f64 = test
        .pixels
        .iter()
        .zip(&truth.pixels)
        .flat_map(|(a, b)| (0..3).map(move |c| ((a[c].clamp(0.0, 1.0) - b[c]) as f64).powi(2)))
        .sum();
    let mse = se / (3 * test.pixels.len()) as f64;
    Ok(10.0 * (1.0 / mse.max(1e-20)).log10())
}

fn channel(img: &Image, c: usize) -> Vec<f64> {
    img.pixels.iter().map(|p| p[c] as f64).collect()
}

/// SSIM (Wang et al. 2004: Gaussian window sigma 1.5, K1 0.01, K2 0.03, peak 1), the mean
/// over pixels and the three channels; `test` is clamped to [0, 1] first.
pub fn ssim(test: &Image, truth: &Image) -> Result<f64> {
    same_size(test, truth)?;
    let (w, h) = (test.width, test.height);
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let mut total = 0.0;
    for c in 0..3 {
        let x: Vec<f64> = channel(test, c).into_iter().map(|v| v.clamp(0.0, 1.0)).collect();
        let y = channel(truth, c);
        let blur = |v: &[f64]| allday_ops::gaussian_blur_plane(v, w, h, 1.5).map_err(allday_ops::OpsError::from);
        let (mx, my) = (blur(&x)?, blur(&y)?);
        let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
        let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
        let xy: Vec<f64> = x.iter().zip(&y).map(|(a, b)| a * b).collect();
        let (sxx, syy, sxy) = (blur(&xx)?, blur(&yy)?, blur(&xy)?);
        let sum: f64 = (0..w * h)
            .map(|i| {
                let (vx, vy, cxy) = (sxx[i] - mx[i] * mx[i], syy[i] - my[i] * my[i], sxy[i] - mx[i] * my[i]);
                ((2.0 * mx[i] * my[i] + c1) * (2.0 * cxy + c2))
                    / ((mx[i] * mx[i] + my[i] * my[i] + c1) * (vx + vy + c2))
            })
            .sum();
        total += sum / (w * h) as f64;
    }
    Ok(total / 3.0)
}

/// Gaussian blur with standard deviation `sigma` pixels (the simplest classical denoiser).
pub fn gaussian_blur(img: &Image, sigma: f64) -> Image {
    let planes: Vec<Vec<f64>> = (0..3)
        .map(|c| {
            let plane = channel(img, c);
            // An `Image` always has width x height pixels, so the blur cannot fail.
            allday_ops::gaussian_blur_plane(&plane, img.width, img.height, sigma).unwrap_or(plane)
        })
        .collect();
    let pixels =
        (0..img.pixels.len()).map(|i| [planes[0][i] as f32, planes[1][i] as f32, planes[2][i] as f32]).collect();
    Image { width: img.width, height: img.height, pixels }
}

/// Bilateral filter: spatial Gaussian `sigma_space` pixels, range Gaussian `sigma_range` on
/// the RGB distance (the edge-preserving classical denoiser).
pub fn bilateral(img: &Image, sigma_space: f64, sigma_range: f64) -> Image {
    let (w, h) = (img.width, img.height);
    let r = (2.0 * sigma_space).ceil() as isize;
    let spatial: Vec<f32> = (-r..=r)
        .flat_map(|dy| {
            (-r..=r).map(move |dx| (-((dx * dx + dy * dy) as f64) / (2.0 * sigma_space * sigma_space)).exp() as f32)
        })
        .collect();
    let inv_range = (1.0 / (2.0 * sigma_range * sigma_range)) as f32;
    let mut pixels = vec![[0f32; 3]; w * h];
    pixels.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            let centre = img.pixels[y * w + x];
            let (mut acc, mut norm) = ([0f32; 3], 0f32);
            for dy in -r..=r {
                let sy = (y as isize + dy).clamp(0, h as isize - 1) as usize;
                for dx in -r..=r {
                    let sx = (x as isize + dx).clamp(0, w as isize - 1) as usize;
                    let p = img.pixels[sy * w + sx];
                    let d2: f32 = (0..3).map(|c| (p[c] - centre[c]).powi(2)).sum();
                    let wgt = spatial[((dy + r) * (2 * r + 1) + dx + r) as usize] * (-d2 * inv_range).exp();
                    for c in 0..3 {
                        acc[c] += wgt * p[c];
                    }
                    norm += wgt;
                }
            }
            *out = acc.map(|a| a / norm);
        }
    });
    Image { width: w, height: h, pixels }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> Image {
        Image::new(w, h, (0..w * h).map(|i| [(i % w) as f32 / w as f32, (i / w) as f32 / h as f32, 0.5]).collect())
            .unwrap()
    }

    #[test]
    fn metrics_behave() {
        let a = ramp(40, 30);
        assert!(psnr(&a, &a).unwrap() > 150.0);
        assert!((ssim(&a, &a).unwrap() - 1.0).abs() < 1e-9);
        // A uniform offset of 0.1 is 20 dB exactly.
        let b = Image { pixels: a.pixels.iter().map(|p| p.map(|v| (v + 0.1).min(1.0))).collect(), ..a.clone() };
        let shifted = Image { pixels: a.pixels.iter().map(|p| p.map(|v| v * 0.5 + 0.1)).collect(), ..a.clone() };
        let expected = Image { pixels: shifted.pixels.iter().map(|p| p.map(|v| v + 0.1)).collect(), ..a.clone() };
        assert!((psnr(&expected, &shifted).unwrap() - 20.0).abs() < 1e-6);
        assert!(ssim(&b, &a).unwrap() < 1.0);
        // Blurring a linear ramp leaves its interior unchanged.
        let blurred = gaussian_blur(&a, 1.0);
        assert!((blurred.pixels[15 * 40 + 20][0] - a.pixels[15 * 40 + 20][0]).abs() < 1e-5);
        let bil = bilateral(&a, 1.5, 10.0);
        assert!((bil.pixels[15 * 40 + 20][1] - a.pixels[15 * 40 + 20][1]).abs() < 1e-4);
        assert!(psnr(&a, &ramp(20, 20)).is_err());
    }
}
