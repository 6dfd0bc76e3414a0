//! Procedural texture building blocks that are band-limited to the pixel footprint, so that
//! textures do not alias at any resolution and warping one frame onto another with a
//! bilinear sampler reproduces it (the photometric loss needs texture, not aliasing).
//!
//! `footprint` is the width of one pixel on the surface, metres. A feature of period `p`
//! keeps its full contrast while `p >= 4 footprint` and fades to its mean by `p = 2 footprint`.

/// A 32-bit integer hash of a lattice point and a seed, mapped to [0, 1).
#[inline]
pub fn hash(ix: i64, iy: i64, seed: u32) -> f32 {
    let mut h = (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (seed as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 31;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 29;
    ((h >> 40) as f32) / (1u64 << 24) as f32
}

/// The contrast kept by a feature of spatial frequency `freq` (cycles / m) at `footprint`.
#[inline]
pub fn keep(freq: f64, footprint: f64) -> f32 {
    let x = freq * footprint; // cycles per pixel
    ((0.5 - x) / 0.25).clamp(0.0, 1.0) as f32
}

/// Smooth value noise in [-1, 1] with unit lattice spacing.
pub fn value_noise(x: f64, y: f64, seed: u32) -> f32 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = ((x - fx) as f32, (y - fy) as f32);
    let fade = |t: f32| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let (sx, sy) = (fade(tx), fade(ty));
    let h = |dx: i64, dy: i64| hash(ix + dx, iy + dy, seed) * 2.0 - 1.0;
    let a = h(0, 0) + (h(1, 0) - h(0, 0)) * sx;
    let b = h(0, 1) + (h(1, 1) - h(0, 1)) * sx;
    a + (b - a) * sy
}

/// Fractal noise: octaves from `base_freq` (cycles / m) doubling, amplitudes halving, each
/// faded out as it approaches the pixel footprint. Mean 0, roughly in [-1, 1].
pub fn fbm(x: f64, y: f64, seed: u32, base_freq: f64, octaves: u32, footprint: f64) -> f32 {
    let mut sum = 0.0;
    let (mut freq, mut amp) = (base_freq, 0.5f32);
    for o in 0..octaves {
        let k = keep(freq, footprint);
        if k == 0.0 {
            break;
        }
        sum += amp * k * value_noise(x * freq, y * freq, seed.wrapping_add(o * 7919));
        freq *= 2.0;
        amp *= 0.5;
    }
    sum
}

/// Integral over `[0, x]` of a periodic pulse of `width` starting at 0 with `period`.
fn pulse_integral(x: f64, period: f64, width: f64) -> f64 {
    let n = (x / period).floor();
    n * width + (x - n * period).min(width)
}

/// Coverage in [0, 1] of a periodic pulse (`width` every `period`, starting at 0), box-filtered
/// over the footprint: exact anti-aliasing of stripes, joints and window grids.
pub fn pulse(x: f64, period: f64, width: f64, footprint: f64) -> f32 {
    let w = footprint.max(1e-9);
    let covered = (pulse_integral(x + w / 2.0, period, width) - pulse_integral(x - w / 2.0, period, width)) / w;
    let mean = width / period;
    // Beyond the band limit the pattern is replaced by its mean coverage.
    let k = keep(1.0 / period, footprint) as f64;
    (mean + (covered - mean) * k).clamp(0.0, 1.0) as f32
}

/// Coverage in [0, 1] of the single band `lo <= x <= hi`, box-filtered over the footprint.
pub fn band(x: f64, lo: f64, hi: f64, footprint: f64) -> f32 {
    let w = footprint.max(1e-9);
    let overlap = ((x + w / 2.0).min(hi) - (x - w / 2.0).max(lo)).max(0.0);
    (overlap / w).min(1.0) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pulse_is_the_box_filtered_square_wave() {
        // Fine footprint: sharp stripes; coarse footprint: the mean coverage.
        assert!((pulse(0.05, 1.0, 0.1, 0.001) - 1.0).abs() < 1e-6);
        assert!(pulse(0.5, 1.0, 0.1, 0.001).abs() < 1e-6);
        assert!((pulse(0.37, 1.0, 0.1, 5.0) - 0.1).abs() < 1e-6);
        // Its average over a period equals the duty cycle at any footprint.
        for fp in [0.01, 0.2, 0.3] {
            let n = 10000;
            let mean: f32 = (0..n).map(|i| pulse(i as f64 / n as f64, 1.0, 0.3, fp)).sum::<f32>() / n as f32;
            assert!((mean - 0.3).abs() < 1e-3, "footprint {fp}: {mean}");
        }
        assert!((band(0.0, -0.05, 0.05, 0.2) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn noise_is_bounded_and_band_limited() {
        let mut max = 0f32;
        for i in 0..5000 {
            let v = fbm(i as f64 * 0.37, i as f64 * 0.11, 4, 0.5, 6, 0.0);
            max = max.max(v.abs());
        }
        assert!(max <= 1.0 && max > 0.2);
        // With a footprint of 10 m every octave from 0.5 cycles/m is above the band limit.
        assert_eq!(fbm(3.3, 1.2, 4, 0.5, 6, 10.0), 0.0);
        assert!(hash(1, 2, 3) != hash(2, 1, 3));
    }
}
