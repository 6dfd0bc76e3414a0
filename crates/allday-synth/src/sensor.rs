//! The camera's image formation after the optics: I = f(e V(u) B) with auto-exposure e,
//! vignetting V, bloom around saturated sources, and Poisson-Gaussian noise in the linear
//! domain before the response f.

use crate::color::Rgb;
use crate::config::{ExposureConfig, NoiseConfig};
use allday_base::SeededRng;

/// Exposure units per second of exposure time at unit gain.
const EXPOSURE_PER_SECOND: f64 = 250.0;
/// Longest exposure time, seconds (the frame period at 16 Hz is 62.5 ms).
pub const MAX_EXPOSURE_TIME: f64 = 0.04;
const MIN_EXPOSURE: f64 = 1e-3;

/// Exposure of one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exposure {
    /// The linear gain e = exposure time x analogue gain x constant.
    pub value: f64,
    /// Exposure time, seconds (sets the motion-blur length).
    pub time: f64,
    /// Analogue gain (>= 1; sets the noise).
    pub gain: f64,
}

impl Exposure {
    /// Splits `value` into exposure time (used first, up to [`MAX_EXPOSURE_TIME`]) and gain.
    pub fn from_value(value: f64) -> Exposure {
        let time = (value / EXPOSURE_PER_SECOND).min(MAX_EXPOSURE_TIME);
        let gain = (value / (EXPOSURE_PER_SECOND * time)).max(1.0);
        Exposure { value, time, gain }
    }
}

/// The mean signal auto-exposure meters: highlights are clipped at saturation.
pub fn metered_mean(radiance: &[Rgb], exposure: f64) -> f64 {
    let sum: f64 = radiance.iter().map(|r| (r.luminance() as f64).min(1.0 / exposure)).sum();
    (sum / radiance.len().max(1) as f64).max(1e-12)
}

/// Auto-exposure: the exposure converged on one metered frame (used for the first frame).
pub fn converged_exposure(config: &ExposureConfig, radiance: &[Rgb]) -> f64 {
    if !config.auto {
        return config.fixed;
    }
    let mut e = 1.0;
    for _ in 0..8 {
        e = (config.target / metered_mean(radiance, e)).clamp(MIN_EXPOSURE, config.max);
    }
    e
}

/// Auto-exposure with lag: moves the log exposure a fraction `adaptation` of the way to the
/// exposure that would have put the previous frame on target.
pub fn next_exposure(config: &ExposureConfig, previous: f64, previous_radiance: &[Rgb]) -> f64 {
    if !config.auto {
        return config.fixed;
    }
    let wanted = (config.target / metered_mean(previous_radiance, previous)).clamp(MIN_EXPOSURE, config.max);
    (previous.ln() + config.adaptation * (wanted.ln() - previous.ln())).exp()
}

/// Vignetting V(u) = 1 - strength r^2, r = 1 at the corners.
pub fn vignetting(strength: f64, width: usize, height: usize, x: usize, y: usize) -> f32 {
    let (hx, hy) = (width as f64 / 2.0, height as f64 / 2.0);
    let (dx, dy) = (x as f64 + 0.5 - hx, y as f64 + 0.5 - hy);
    (1.0 - strength * (dx * dx + dy * dy) / (hx * hx + hy * hy)) as f32
}

/// A Gaussian blur of `sigma` pixels (edges clamped) of each channel, as a new image.
pub fn gaussian_blur(src: &[Rgb], width: usize, height: usize, sigma: f32) -> Vec<Rgb> {
    let planes: Vec<Vec<f32>> = (0..3)
        .map(|c| {
            let plane: Vec<f32> = src.iter().map(|p| p.0[c]).collect();
            // The sizes always match here, so the blur cannot fail; keep the input if it did.
            allday_base::gaussian_blur_plane(&plane, width, height, sigma as f64).unwrap_or(plane)
        })
        .collect();
    (0..src.len()).map(|i| Rgb([planes[0][i], planes[1][i], planes[2][i]])).collect()
}

/// Adds a Gaussian glow of the signal above saturation (sigma scales with the image width).
pub fn add_bloom(signal: &mut [Rgb], width: usize, height: usize, strength: f32) {
    if strength <= 0.0 || !signal.iter().any(|s| s.0.iter().any(|&v| v > 1.0)) {
        return;
    }
    let excess: Vec<Rgb> = signal.iter().map(|s| Rgb(s.0.map(|v| (v - 1.0).max(0.0)))).collect();
    let glow = gaussian_blur(&excess, width, height, (0.006 * width as f32).max(0.7));
    for (s, g) in signal.iter_mut().zip(glow) {
        *s += g * strength;
    }
}

/// The Poisson-Gaussian noise of the sensor at one exposure: y = a Poisson(s / a) + N(0, b^2),
/// so Var(y | s) = a s + b^2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseModel {
    /// Signal per electron (a).
    pub per_electron: f64,
    /// Read noise standard deviation in signal units (b).
    pub read_sigma: f64,
}

impl NoiseModel {
    /// The model at `gain` for a noise configuration.
    pub fn new(config: &NoiseConfig, gain: f64) -> NoiseModel {
        let g = gain * config.gain_multiplier;
        NoiseModel {
            per_electron: g / config.full_well_electrons,
            read_sigma: g * config.read_noise_electrons / config.full_well_electrons,
        }
    }

    /// Variance of the noisy signal at clean signal `s`.
    pub fn variance(&self, s: f64) -> f64 {
        self.per_electron * s.max(0.0) + self.read_sigma * self.read_sigma
    }

    /// One noisy observation of signal `s`.
    pub fn sample(&self, s: f32, rng: &mut SeededRng) -> f32 {
        if self.per_electron <= 0.0 {
            return s;
        }
        let lambda = (s.max(0.0) as f64) / self.per_electron;
        let electrons = rng.next_poisson(lambda);
        (electrons * self.per_electron + self.read_sigma * rng.next_normal()) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poisson_gaussian_moments() {
        let model = NoiseModel { per_electron: 0.01, read_sigma: 0.02 };
        let mut rng = SeededRng::new(11);
        for s in [0.0f32, 0.05, 0.3, 0.9] {
            let n = 40_000;
            let draws: Vec<f64> = (0..n).map(|_| model.sample(s, &mut rng) as f64).collect();
            let mean = draws.iter().sum::<f64>() / n as f64;
            let var = draws.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            let expected = model.variance(s as f64);
            assert!((mean - s as f64).abs() < 4.0 * (expected / n as f64).sqrt(), "mean at {s}: {mean}");
            // The sample variance's relative standard error is about sqrt(2 / n) = 0.7 %.
            assert!((var / expected - 1.0).abs() < 0.04, "variance at {s}: {var} vs {expected}");
        }
    }

    #[test]
    fn exposure_splits_into_time_then_gain() {
        let day = Exposure::from_value(0.5);
        assert!((day.time - 0.002).abs() < 1e-12 && day.gain == 1.0);
        let night = Exposure::from_value(60.0);
        assert!(night.time == MAX_EXPOSURE_TIME && (night.gain - 6.0).abs() < 1e-9);
    }
}
