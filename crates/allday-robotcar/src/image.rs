//! Image buffers and PNG input/output: raw Bayer mosaics in, RGB out, and the area resize
//! used by preparation.

use crate::error::{Result, RobotcarError};
use image::{ColorType, ImageFormat};
use rayon::prelude::*;
use std::path::Path;

/// A single-channel 8-bit raw Bayer mosaic, row-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BayerImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Raw values, row by row.
    pub data: Vec<u8>,
}

/// An interleaved RGB float image in the raw 0..255 scale (as the SDK's float arrays).
#[derive(Clone, Debug, PartialEq)]
pub struct RgbF32 {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `3 * width * height` values, R G B per pixel, row by row.
    pub data: Vec<f32>,
}

impl RgbF32 {
    /// A black image.
    pub fn zeros(width: usize, height: usize) -> RgbF32 {
        RgbF32 { width, height, data: vec![0.0; 3 * width * height] }
    }

    /// The first `rows` rows (the crop that removes the bonnet).
    pub fn top_rows(mut self, rows: usize) -> RgbF32 {
        let rows = rows.min(self.height);
        self.data.truncate(3 * self.width * rows);
        self.height = rows;
        self
    }

    /// Rounds and saturates to 8 bits (the `Corrected` cast).
    pub fn to_u8_saturating(&self) -> Vec<u8> {
        self.data.iter().map(|&v| v.round().clamp(0.0, 255.0) as u8).collect()
    }

    /// The SDK's `astype(np.uint8)`: truncation toward zero, and values of 256 and more wrap
    /// modulo 256 as numpy does on x86-64 (FORMAT.md §3.2).
    pub fn to_u8_sdk(&self) -> Vec<u8> {
        self.data.iter().map(|&v| (v.trunc() as i64).rem_euclid(256) as u8).collect()
    }
}

impl BayerImage {
    /// Reads an 8-bit single-channel PNG mosaic, naming the file on failure.
    pub fn read_png(path: &Path) -> Result<BayerImage> {
        let bytes = crate::error::read_file(path)?;
        BayerImage::decode_png(&bytes, path)
    }

    /// Decodes PNG bytes; `path` names them in errors.
    pub fn decode_png(bytes: &[u8], path: &Path) -> Result<BayerImage> {
        let img = image::load_from_memory_with_format(bytes, ImageFormat::Png)
            .map_err(|e| RobotcarError::parse(path, 0, format!("not a readable PNG: {e}")))?;
        if img.color() != ColorType::L8 {
            return Err(RobotcarError::parse(
                path,
                0,
                format!("expected an 8-bit single-channel Bayer mosaic, found {:?}", img.color()),
            ));
        }
        let (w, h) = (img.width() as usize, img.height() as usize);
        Ok(BayerImage { width: w, height: h, data: img.into_luma8().into_raw() })
    }

    /// Writes the mosaic as an 8-bit grey PNG.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        write_png(path, &self.data, self.width, self.height, ColorType::L8)
    }
}

/// Writes 8-bit pixels (`L8` or `Rgb8`) as PNG, creating the parent directory.
pub fn write_png(path: &Path, data: &[u8], width: usize, height: usize, color: ColorType) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| RobotcarError::io(dir, e))?;
    }
    image::save_buffer_with_format(path, data, width as u32, height as u32, color, ImageFormat::Png)
        .map_err(|e| RobotcarError::io(path, std::io::Error::other(e.to_string())))
}

/// Area-weighted taps of a 1-D resize from `n_in` to `n_out` samples: output sample `i`
/// averages the input interval `[i s, (i + 1) s)`, `s = n_in / n_out` (OpenCV's INTER_AREA
/// for downscaling; on upscaling it degenerates to nearest-neighbour-like boxes).
pub(crate) fn area_taps(n_in: usize, n_out: usize) -> Vec<Vec<(usize, f32)>> {
    let s = n_in as f64 / n_out as f64;
    (0..n_out)
        .map(|i| {
            let (a, b) = (i as f64 * s, ((i + 1) as f64 * s).min(n_in as f64));
            let mut taps = Vec::new();
            let mut k = a.floor() as usize;
            while (k as f64) < b && k < n_in {
                let w = ((k + 1) as f64).min(b) - (k as f64).max(a);
                if w > 0.0 {
                    taps.push((k, (w / (b - a)) as f32));
                }
                k += 1;
            }
            taps
        })
        .collect()
}

/// Resizes by area averaging (antialiased downscaling), separable, rows in parallel.
pub fn resize_area(img: &RgbF32, width: usize, height: usize) -> Result<RgbF32> {
    if width == 0 || height == 0 {
        return Err(RobotcarError::invalid(
            "width/height",
            format!("resize target must be positive, got {width}x{height}"),
        ));
    }
    if img.width == width && img.height == height {
        return Ok(img.clone());
    }
    let (tx, ty) = (area_taps(img.width, width), area_taps(img.height, height));
    // Horizontal pass into [height_in][width][3].
    let mut horizontal = vec![0.0f32; 3 * width * img.height];
    horizontal.par_chunks_mut(3 * width).enumerate().for_each(|(y, row)| {
        let src = &img.data[3 * img.width * y..3 * img.width * (y + 1)];
        for (x, taps) in tx.iter().enumerate() {
            let mut acc = [0.0f32; 3];
            for &(k, w) in taps {
                for c in 0..3 {
                    acc[c] += w * src[3 * k + c];
                }
            }
            row[3 * x..3 * x + 3].copy_from_slice(&acc);
        }
    });
    let mut out = RgbF32::zeros(width, height);
    out.data.par_chunks_mut(3 * width).enumerate().for_each(|(y, row)| {
        for &(k, w) in &ty[y] {
            let src = &horizontal[3 * width * k..3 * width * (k + 1)];
            for (o, s) in row.iter_mut().zip(src) {
                *o += w * s;
            }
        }
    });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_resize_by_two_averages_blocks() {
        let mut img = RgbF32::zeros(4, 2);
        for (i, v) in img.data.iter_mut().enumerate() {
            *v = (i / 3) as f32;
        }
        let out = resize_area(&img, 2, 1).unwrap();
        // Pixels 0,1,4,5 average to 2.5; pixels 2,3,6,7 to 4.5.
        assert_eq!(out.data, vec![2.5, 2.5, 2.5, 4.5, 4.5, 4.5]);
    }

    #[test]
    fn area_taps_sum_to_one_for_fractional_factors() {
        for (n_in, n_out) in [(1280, 640), (768, 192), (1000, 333), (10, 3)] {
            for taps in area_taps(n_in, n_out) {
                let s: f32 = taps.iter().map(|t| t.1).sum();
                assert!((s - 1.0).abs() < 1e-5, "{n_in}->{n_out}: {s}");
            }
        }
    }

    #[test]
    fn sdk_cast_truncates_and_wraps() {
        let img = RgbF32 { width: 1, height: 1, data: vec![427.5, 300.0, 171.9] };
        assert_eq!(img.to_u8_sdk(), vec![171, 44, 171]);
        assert_eq!(img.to_u8_saturating(), vec![255, 255, 172]);
    }
}
