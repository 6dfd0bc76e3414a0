//! Host-side Gaussian filtering of one image plane (lens blur and bloom in the renderer,
//! SSIM windows and a classical denoising baseline in the denoiser).

use crate::error::{BaseError, Result};
use crate::float::Float;
use rayon::prelude::*;

/// The normalised Gaussian taps of standard deviation `sigma`, radius `ceil(3 sigma)` (at least 1).
pub fn gaussian_kernel<T: Float>(sigma: f64) -> Vec<T> {
    let r = (3.0 * sigma).ceil().max(1.0) as i64;
    let taps: Vec<f64> = (-r..=r).map(|i| (-((i * i) as f64) / (2.0 * sigma * sigma)).exp()).collect();
    let sum: f64 = taps.iter().sum();
    taps.into_iter().map(|t| T::from(t / sum).unwrap_or_else(T::zero)).collect()
}

/// Separable Gaussian blur of a row-major `width x height` plane, edges clamped; a
/// non-positive `sigma` returns the plane unchanged.
pub fn gaussian_blur_plane<T: Float>(src: &[T], width: usize, height: usize, sigma: f64) -> Result<Vec<T>> {
    if src.len() != width * height || width == 0 || height == 0 {
        return Err(BaseError::invalid("src", format!("{} values cannot be a {width}x{height} plane", src.len())));
    }
    if !sigma.is_finite() {
        return Err(BaseError::invalid("sigma", format!("must be finite, got {sigma}")));
    }
    if sigma <= 0.0 {
        return Ok(src.to_vec());
    }
    let kernel: Vec<T> = gaussian_kernel(sigma);
    let r = (kernel.len() / 2) as isize;
    let pass = |input: &[T], horizontal: bool| -> Vec<T> {
        let mut out = vec![T::zero(); input.len()];
        out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                let mut acc = T::zero();
                for (k, &w) in kernel.iter().enumerate() {
                    let d = k as isize - r;
                    let i = if horizontal {
                        y * width + (x as isize + d).clamp(0, width as isize - 1) as usize
                    } else {
                        (y as isize + d).clamp(0, height as isize - 1) as usize * width + x
                    };
                    acc += w * input[i];
                }
                *o = acc;
            }
        });
        out
    };
    Ok(pass(&pass(src, true), false))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blur_keeps_constants_and_ramps_and_spreads_an_impulse() {
        let (w, h) = (9, 7);
        let ramp: Vec<f64> = (0..w * h).map(|i| (i % w) as f64).collect();
        let out = gaussian_blur_plane(&ramp, w, h, 1.0).unwrap();
        // Interior of a linear ramp is unchanged (symmetric kernel), edges are clamped.
        assert!((out[3 * w + 4] - 4.0).abs() < 1e-12);
        let mut impulse = vec![0f32; w * h];
        impulse[3 * w + 4] = 1.0;
        let spread = gaussian_blur_plane(&impulse, w, h, 0.8).unwrap();
        assert!((spread.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        assert!(spread[3 * w + 4] < 1.0 && spread[3 * w + 5] > 0.0 && spread[3 * w + 5] == spread[3 * w + 3]);
        assert_eq!(gaussian_blur_plane(&ramp, w, h, 0.0).unwrap(), ramp);
        assert!(gaussian_blur_plane(&ramp, w, h + 1, 1.0).is_err());
        assert!((gaussian_kernel::<f64>(1.5).iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
}
