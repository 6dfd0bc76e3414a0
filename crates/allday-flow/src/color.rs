//! Flow to colour with the usual colour wheel (Baker et al., the Middlebury benchmark):
//! hue = direction, saturation = magnitude relative to a maximum, white = no motion.

use crate::error::Result;
use allday_ops::{OpsError, check};
use candle_core::{DType, Tensor};
use image::{Rgb, RgbImage};

/// Hue segments of the wheel: red-yellow, yellow-green, green-cyan, cyan-blue,
/// blue-magenta, magenta-red, with the classic segment lengths.
const SEGMENTS: [(usize, [u8; 3], [u8; 3]); 6] = [
    (15, [255, 0, 0], [255, 255, 0]),
    (6, [255, 255, 0], [0, 255, 0]),
    (4, [0, 255, 0], [0, 255, 255]),
    (11, [0, 255, 255], [0, 0, 255]),
    (13, [0, 0, 255], [255, 0, 255]),
    (6, [255, 0, 255], [255, 0, 0]),
];

/// The colour wheel's 55 RGB entries (0-255), for [`flow_color`].
pub fn color_wheel() -> Vec<[f64; 3]> {
    let mut colours = Vec::with_capacity(55);
    for (n, from, to) in SEGMENTS {
        for i in 0..n {
            let t = i as f64 / n as f64;
            colours.push([0, 1, 2].map(|c| from[c] as f64 + t * (to[c] as f64 - from[c] as f64)));
        }
    }
    colours
}

/// The colour of one flow vector `(u, v)` (pixels; y down) normalised by `max_magnitude`.
pub fn flow_color(u: f64, v: f64, max_magnitude: f64, wheel: &[[f64; 3]]) -> [u8; 3] {
    if !(u.is_finite() && v.is_finite()) {
        return [0, 0, 0];
    }
    let n = wheel.len() as f64;
    let rad = ((u * u + v * v).sqrt() / max_magnitude.max(f64::MIN_POSITIVE)).min(1.0);
    let angle = (-v).atan2(-u) / std::f64::consts::PI; // in (-1, 1]
    let fk = (angle + 1.0) / 2.0 * (n - 1.0);
    let k0 = fk.floor() as usize % wheel.len();
    let k1 = (k0 + 1) % wheel.len();
    let f = fk - fk.floor();
    [0, 1, 2].map(|c| {
        let col = ((1.0 - f) * wheel[k0][c] + f * wheel[k1][c]) / 255.0;
        (255.0 * (1.0 - rad * (1.0 - col))).round() as u8
    })
}

/// Renders one flow `[2,H,W]` (or the first item of `[1,2,H,W]`) as an RGB image.
/// `max_magnitude` sets full saturation; `None` uses the largest magnitude present.
pub fn flow_to_image(flow: &Tensor, max_magnitude: Option<f64>) -> Result<RgbImage> {
    let flow = match flow.rank() {
        4 => flow.get(0)?,
        _ => flow.clone(),
    };
    let d = check::tensor(&flow, "flow", 3, "[2,H,W] or [1,2,H,W]")?;
    check::dim_eq(d, 0, 2, "flow", "[2,H,W] or [1,2,H,W]")?;
    let (h, w) = (d[1], d[2]);
    let v = flow.to_dtype(DType::F64)?.flatten_all()?.to_vec1::<f64>()?;
    let (us, vs) = v.split_at(h * w);
    let max = match max_magnitude {
        Some(m) if m > 0.0 && m.is_finite() => m,
        Some(m) => {
            return Err(OpsError::invalid("max_magnitude", format!("must be positive and finite, got {m}")).into());
        }
        None => us.iter().zip(vs).map(|(a, b)| (a * a + b * b).sqrt()).filter(|m| m.is_finite()).fold(0.0, f64::max),
    };
    let wheel = color_wheel();
    let width = u32::try_from(w).map_err(|_| OpsError::invalid("flow", "too wide"))?;
    let height = u32::try_from(h).map_err(|_| OpsError::invalid("flow", "too tall"))?;
    Ok(RgbImage::from_fn(width, height, |x, y| {
        let i = y as usize * w + x as usize;
        Rgb(flow_color(us[i], vs[i], max, &wheel))
    }))
}

/// The colour wheel itself: a `size x size` legend of every direction and magnitude.
pub fn color_wheel_legend(size: u32) -> RgbImage {
    let wheel = color_wheel();
    let c = (size as f64 - 1.0) / 2.0;
    RgbImage::from_fn(size, size, |x, y| {
        let (u, v) = (x as f64 - c, y as f64 - c);
        if (u * u + v * v).sqrt() > c { Rgb([255, 255, 255]) } else { Rgb(flow_color(u, v, c, &wheel)) }
    })
}
