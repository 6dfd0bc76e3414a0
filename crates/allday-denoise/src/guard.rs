//! The guard that keeps a denoiser from making a loss image worse: a frame's noise level is
//! estimated from the frame alone, and the loss image is the raw frame where that level is
//! low (day: any denoiser trained on noisy frames smooths texture the photometric loss
//! needs), the denoised frame where it is high, and a linear blend between.
//!
//! The estimate is robust to texture and edges: the median absolute response of
//! Immerkær's noise-only Laplacian difference kernel ([1 -2 1; -2 4 -2; 1 -2 1], which
//! cancels locally planar image structure and scales white noise of standard deviation s
//! to 6 s), over the three channels, as a Gaussian-noise standard deviation (MAD / 0.6745).

use crate::error::{DenoiseError, Result};
use crate::image::Image;

/// The estimated standard deviation of a frame's noise, in the image's units ([0, 1] peak).
/// Frames smaller than 3x3 are an error.
pub fn noise_sigma(image: &Image) -> Result<f64> {
    let (w, h) = (image.width, image.height);
    if w < 3 || h < 3 {
        return Err(DenoiseError::invalid("image", format!("{w}x{h} is too small to estimate noise (3x3 at least)")));
    }
    const KERNEL: [[f32; 3]; 3] = [[1.0, -2.0, 1.0], [-2.0, 4.0, -2.0], [1.0, -2.0, 1.0]];
    let mut responses = Vec::with_capacity(3 * (w - 2) * (h - 2));
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            for c in 0..3 {
                let mut r = 0.0f32;
                for (dy, row) in KERNEL.iter().enumerate() {
                    for (dx, k) in row.iter().enumerate() {
                        r += k * image.pixels[(y + dy - 1) * w + x + dx - 1][c];
                    }
                }
                responses.push(r.abs());
            }
        }
    }
    if responses.iter().any(|r| !r.is_finite()) {
        return Err(DenoiseError::invalid("image", "has a non-finite pixel"));
    }
    let mid = responses.len() / 2;
    let (_, median, _) = responses.select_nth_unstable_by(mid, f32::total_cmp);
    Ok(*median as f64 / 0.6745 / 6.0)
}

/// How much of the denoised frame a loss image takes, by the frame's estimated noise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Guard {
    /// At or below this estimated sigma the loss image is the raw frame.
    pub raw_below: f64,
    /// At or above this estimated sigma the loss image is the denoised frame.
    pub denoised_above: f64,
}

/// What the guard did to one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Guarded {
    /// The frame's estimated noise sigma.
    pub sigma: f64,
    /// The weight of the denoised frame in the loss image (0 = raw, 1 = denoised).
    pub weight: f64,
}

impl Guard {
    /// The guard calibrated for the shipped model on held-out synthetic streets
    /// (docs/denoising.md, `examples/denoiser_table.rs`).
    pub const SHIPPED: Guard = Guard { raw_below: 0.010, denoised_above: 0.020 };

    /// Checks the thresholds; errors name the field.
    pub fn validate(&self) -> Result<()> {
        if !(self.raw_below.is_finite() && self.raw_below >= 0.0) {
            return Err(DenoiseError::invalid("raw_below", format!("must be >= 0, got {}", self.raw_below)));
        }
        if !(self.denoised_above.is_finite() && self.denoised_above > self.raw_below) {
            return Err(DenoiseError::invalid(
                "denoised_above",
                format!("must be above raw_below ({}), got {}", self.raw_below, self.denoised_above),
            ));
        }
        Ok(())
    }

    /// The denoised frame's weight at estimated noise `sigma`.
    pub fn weight(&self, sigma: f64) -> f64 {
        ((sigma - self.raw_below) / (self.denoised_above - self.raw_below)).clamp(0.0, 1.0)
    }

    /// What the guard decides for `raw`: its estimated noise and the denoised weight.
    pub fn decide(&self, raw: &Image) -> Result<Guarded> {
        self.validate()?;
        let sigma = noise_sigma(raw)?;
        Ok(Guarded { sigma, weight: self.weight(sigma) })
    }

    /// The loss image of `raw` given its `denoised` copy, and what the guard decided.
    pub fn apply(&self, raw: &Image, denoised: &Image) -> Result<(Image, Guarded)> {
        let decided = self.decide(raw)?;
        Ok((blend(raw, denoised, decided.weight)?, decided))
    }
}

/// `raw + weight (denoised - raw)`, both clamped to [0, 1] first (as the 8-bit frames a
/// trainer reads).
pub fn blend(raw: &Image, denoised: &Image, weight: f64) -> Result<Image> {
    if (raw.width, raw.height) != (denoised.width, denoised.height) {
        return Err(DenoiseError::invalid(
            "denoised",
            format!("is {}x{}, the raw frame {}x{}", denoised.width, denoised.height, raw.width, raw.height),
        ));
    }
    let a = weight as f32;
    let pixels = raw
        .pixels
        .iter()
        .zip(&denoised.pixels)
        .map(|(r, d)| {
            [0, 1, 2].map(|c| {
                let (r, d) = (r[c].clamp(0.0, 1.0), d[c].clamp(0.0, 1.0));
                r + a * (d - r)
            })
        })
        .collect();
    Ok(Image::new(raw.width, raw.height, pixels)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use allday_ops::SeededRng;

    fn textured(w: usize, h: usize, sigma: f64, seed: u64) -> Image {
        let mut rng = SeededRng::new(seed);
        let pixels = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                // Smooth shading, a sharp vertical edge and a slow stripe pattern.
                let base = 0.3 + 0.002 * x + 0.001 * y + if x > w as f32 / 2.0 { 0.3 } else { 0.0 };
                let stripes = 0.05 * (0.3 * y).sin();
                [0, 1, 2].map(|_| base + stripes + (sigma * rng.next_normal()) as f32)
            })
            .collect();
        Image::new(w, h, pixels).unwrap()
    }

    #[test]
    fn estimates_white_noise_despite_edges_and_shading() {
        for sigma in [0.005, 0.02, 0.05] {
            let est = noise_sigma(&textured(160, 96, sigma, 3)).unwrap();
            assert!((est / sigma - 1.0).abs() < 0.1, "sigma {sigma}: estimated {est}");
        }
        // A noise-free image of the same structure reads as (almost) noiseless.
        assert!(noise_sigma(&textured(160, 96, 0.0, 3)).unwrap() < 0.002);
    }

    #[test]
    fn blends_by_the_estimate() {
        // Thresholds exact in binary, so the midpoint's weight is exactly one half.
        let guard = Guard { raw_below: 0.0078125, denoised_above: 0.015625 };
        assert_eq!((guard.weight(0.005), guard.weight(0.01171875), guard.weight(0.5)), (0.0, 0.5, 1.0));
        let raw = textured(32, 16, 0.0, 1);
        let flat = Image::new(32, 16, vec![[0.5; 3]; 32 * 16]).unwrap();
        // A noiseless frame keeps every pixel of the raw one.
        let (out, g) = guard.apply(&raw, &flat).unwrap();
        assert_eq!((out, g.weight), (raw.clone(), 0.0));
        let noisy = textured(32, 16, 0.05, 2);
        let (out, g) = guard.apply(&noisy, &flat).unwrap();
        assert_eq!((out, g.weight), (flat, 1.0));
    }

    #[test]
    fn bad_input_is_an_error() {
        let small = Image::new(2, 5, vec![[0.0; 3]; 10]).unwrap();
        assert!(noise_sigma(&small).unwrap_err().to_string().contains("too small"));
        let mut nan = textured(8, 8, 0.0, 1);
        nan.pixels[20][1] = f32::NAN;
        assert!(noise_sigma(&nan).unwrap_err().to_string().contains("non-finite"));
        let bad = Guard { raw_below: 0.02, denoised_above: 0.01 };
        assert!(bad.apply(&nan, &nan).unwrap_err().to_string().contains("denoised_above"));
        let guard = Guard::SHIPPED;
        assert!(guard.apply(&textured(8, 8, 0.0, 1), &small).unwrap_err().to_string().contains("denoised"));
    }
}
