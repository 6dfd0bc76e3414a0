//! Linear RGB values and the camera response curve.

use std::ops::{Add, AddAssign, Mul};

/// A linear RGB triple (radiance, albedo or signal).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Rgb(pub [f32; 3]);

impl Rgb {
    /// Black.
    pub const BLACK: Rgb = Rgb([0.0; 3]);

    /// A grey of value `v` in every channel.
    pub const fn grey(v: f32) -> Rgb {
        Rgb([v, v, v])
    }

    /// Channel-wise product.
    pub fn tint(self, o: Rgb) -> Rgb {
        Rgb([self.0[0] * o.0[0], self.0[1] * o.0[1], self.0[2] * o.0[2]])
    }

    /// Rec. 709 luminance.
    pub fn luminance(self) -> f32 {
        0.2126 * self.0[0] + 0.7152 * self.0[1] + 0.0722 * self.0[2]
    }

    /// Linear interpolation `self + (o - self) t`.
    pub fn lerp(self, o: Rgb, t: f32) -> Rgb {
        Rgb(std::array::from_fn(|c| self.0[c] + (o.0[c] - self.0[c]) * t))
    }
}

impl Add for Rgb {
    type Output = Rgb;
    fn add(self, o: Rgb) -> Rgb {
        Rgb(std::array::from_fn(|c| self.0[c] + o.0[c]))
    }
}

impl AddAssign for Rgb {
    fn add_assign(&mut self, o: Rgb) {
        *self = *self + o;
    }
}

impl Mul<f32> for Rgb {
    type Output = Rgb;
    fn mul(self, s: f32) -> Rgb {
        Rgb(self.0.map(|v| v * s))
    }
}

/// The camera response `f`: linear signal (1 = saturation) to an image value in [0, 1].
/// A gamma of 1/2.2 with a soft shoulder, so highlights saturate smoothly.
pub fn response(signal: f32) -> f32 {
    let x = signal.max(0.0);
    // Soft shoulder: x / (1 + x^8)^(1/8) approaches 1 smoothly.
    let shouldered = x / (1.0 + x.powi(8)).powf(0.125);
    shouldered.powf(1.0 / 2.2).min(1.0)
}

/// The inverse of [`response`] for values below 1 (1 and above map to infinity: saturated).
pub fn inverse_response(value: f32) -> f32 {
    if value >= 1.0 {
        return f32::INFINITY;
    }
    let y = value.max(0.0).powf(2.2) as f64;
    (y / (1.0 - y.powi(8)).powf(0.125)) as f32
}

/// Quantises an image value in [0, 1] to 8 bits.
pub fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_response_inverts_response() {
        for i in 0..200 {
            let x = i as f32 * 0.01;
            let back = inverse_response(response(x));
            assert!((back - x).abs() < 2e-4 * (1.0 + x * x * x * x), "{x} -> {back}");
        }
        assert!(response(0.18) > 0.4 && response(0.18) < 0.5);
    }
}
