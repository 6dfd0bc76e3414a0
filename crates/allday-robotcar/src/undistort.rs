//! Undistortion with the SDK's look-up tables (FORMAT.md §3.4).
//!
//! A LUT holds, for every pixel of the undistorted image in row-major order, the 0-based
//! (u, v) = (column, row) position to sample in the raw image: all `u` first, then all `v`,
//! little-endian f64, no header. Sampling is bilinear; a position outside
//! `[0, W-1] x [0, H-1]` gives 0 (scipy's `map_coordinates(order=1, mode='constant')`).
//! The intrinsics of the camera models are valid only after this step.

use crate::calibration::LUT_HASHES;
use crate::error::{Result, RobotcarError, read_file};
use crate::image::RgbF32;
use rayon::prelude::*;
use sha2::{Digest, Sha256};
use std::path::Path;

/// Where the table was checked against the SDK's published hash.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LutCheck {
    /// The file's SHA-256 equals the one published for its model.
    HashVerified,
    /// The model has no published hash (a custom table): only its length was checked.
    LengthOnly,
}

/// One output pixel's bilinear sample: the top-left source index and the weights of the
/// right and lower neighbours; `u32::MAX` marks a sample outside the raw image.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Tap {
    base: u32,
    fx: f32,
    fy: f32,
}

/// A distortion look-up table, pre-decoded into bilinear taps.
#[derive(Clone, Debug, PartialEq)]
pub struct Lut {
    /// Image width (raw and undistorted).
    pub width: usize,
    /// Image height.
    pub height: usize,
    taps: Vec<Tap>,
    /// `reach[y]`: raw rows read by output rows `0..=y` (see [`Lut::source_rows`]).
    reach: Vec<usize>,
}

/// The SHA-256 of `bytes` in lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

impl Lut {
    /// Reads `<model>_distortion_lut.bin` for an image of `width x height`. Its length must be
    /// `2 * width * height * 8` bytes; where the SDK published a hash for `model`, the file
    /// must match it.
    pub fn read(path: &Path, model: &str, width: usize, height: usize) -> Result<(Lut, LutCheck)> {
        let bytes = read_file(path)?;
        let check = match LUT_HASHES.iter().find(|(m, ..)| *m == model) {
            Some((_, w, h, hash)) => {
                if (*w, *h) != (width, height) {
                    return Err(RobotcarError::invalid(
                        "width/height",
                        format!("model `{model}` has {w}x{h} images, the table was asked for {width}x{height}"),
                    ));
                }
                Lut::check_length(&bytes, width, height, path)?;
                let got = sha256_hex(&bytes);
                if got != *hash {
                    return Err(RobotcarError::parse(
                        path,
                        0,
                        format!(
                            "SHA-256 {got} differs from the SDK's {hash} for `{model}`: a corrupt or different table"
                        ),
                    ));
                }
                LutCheck::HashVerified
            }
            None => LutCheck::LengthOnly,
        };
        Ok((Lut::from_bytes(&bytes, width, height, path)?, check))
    }

    fn check_length(bytes: &[u8], width: usize, height: usize, path: &Path) -> Result<()> {
        let expected = 2 * width * height * 8;
        if bytes.len() != expected {
            return Err(RobotcarError::parse(
                path,
                0,
                format!(
                    "{} bytes, a {width}x{height} table has 2*{width}*{height} f64 = {expected} bytes",
                    bytes.len()
                ),
            ));
        }
        Ok(())
    }

    /// Decodes a table from its bytes (length checked; `path` names them in errors).
    pub fn from_bytes(bytes: &[u8], width: usize, height: usize, path: &Path) -> Result<Lut> {
        if width < 2 || height < 2 {
            return Err(RobotcarError::invalid("width/height", format!("need at least 2x2, got {width}x{height}")));
        }
        Lut::check_length(bytes, width, height, path)?;
        let n = width * height;
        let (values, _) = bytes.as_chunks::<8>();
        let coords: Vec<(f64, f64)> =
            (0..n).map(|k| (f64::from_le_bytes(values[k]), f64::from_le_bytes(values[n + k]))).collect();
        Lut::from_coordinates(&coords, width, height)
    }

    /// A table from (u, v) sample positions, one per output pixel in row-major order.
    pub fn from_coordinates(coords: &[(f64, f64)], width: usize, height: usize) -> Result<Lut> {
        if coords.len() != width * height || width < 2 || height < 2 {
            return Err(RobotcarError::invalid(
                "coords",
                format!("{} positions for a {width}x{height} image (at least 2x2)", coords.len()),
            ));
        }
        let (wm, hm) = ((width - 1) as f64, (height - 1) as f64);
        let taps = coords
            .iter()
            .map(|&(u, v)| {
                if !(u >= 0.0 && u <= wm && v >= 0.0 && v <= hm) {
                    return Tap { base: u32::MAX, fx: 0.0, fy: 0.0 };
                }
                // On the last row / column sample from the pair before it with weight 1.
                let (c0, r0) = ((u.floor()).min(wm - 1.0), (v.floor()).min(hm - 1.0));
                Tap { base: (r0 as usize * width + c0 as usize) as u32, fx: (u - c0) as f32, fy: (v - r0) as f32 }
            })
            .collect::<Vec<_>>();
        let mut reach = Vec::with_capacity(height);
        let mut most = 0;
        for row in taps.chunks_exact(width) {
            let rows =
                row.iter().filter(|t| t.base != u32::MAX).map(|t| t.base as usize / width + 2).max().unwrap_or(0);
            most = most.max(rows);
            reach.push(most);
        }
        Ok(Lut { width, height, taps, reach })
    }

    /// The identity table (for images that are already undistorted, such as synthetic ones).
    pub fn identity(width: usize, height: usize) -> Result<Lut> {
        let coords: Vec<(f64, f64)> = (0..height).flat_map(|y| (0..width).map(move |x| (x as f64, y as f64))).collect();
        Lut::from_coordinates(&coords, width, height)
    }

    /// How many rows of the raw image undistorting the first `rows` output rows reads (each
    /// sample's row and the one below it): a raw image cut there gives the same output.
    pub fn source_rows(&self, rows: usize) -> usize {
        match rows.min(self.height) {
            0 => 0,
            r => self.reach[r - 1],
        }
    }

    /// Undistorts output row `y` into `row` (`3 * width` values) from `img`, which holds at
    /// least [`Lut::source_rows`]`(y + 1)` rows. Callers check the sizes.
    pub(crate) fn undistort_row(&self, img: &RgbF32, y: usize, row: &mut [f32]) {
        let w = self.width;
        let d = &img.data;
        for (out, tap) in row.chunks_exact_mut(3).zip(&self.taps[y * w..(y + 1) * w]) {
            if tap.base == u32::MAX {
                out.fill(0.0);
                continue;
            }
            let b = 3 * tap.base as usize;
            let (top, bottom) = (&d[b..b + 6], &d[b + 3 * w..b + 3 * w + 6]);
            let (fx, fy) = (tap.fx, tap.fy);
            for c in 0..3 {
                let t = top[c] + fx * (top[3 + c] - top[c]);
                let u = bottom[c] + fx * (bottom[3 + c] - bottom[c]);
                out[c] = t + fy * (u - t);
            }
        }
    }

    /// Checks that `img` can be undistorted for the first `rows` output rows.
    pub(crate) fn check_image(&self, img: &RgbF32, rows: usize) -> Result<()> {
        let needed = self.source_rows(rows);
        if img.width != self.width || img.height < needed || img.height > self.height {
            return Err(RobotcarError::invalid(
                "image",
                format!(
                    "{}x{} image for a {}x{} distortion table (its first {rows} rows read {needed} rows)",
                    img.width, img.height, self.width, self.height
                ),
            ));
        }
        Ok(())
    }

    /// Undistorts the first `rows` rows of the output (all rows when `rows >= height`).
    /// `img` may hold only the raw rows those read ([`Lut::source_rows`]).
    pub fn undistort_rows(&self, img: &RgbF32, rows: usize) -> Result<RgbF32> {
        let rows = rows.min(self.height);
        self.check_image(img, rows)?;
        let w = self.width;
        let mut out = RgbF32::zeros(w, rows);
        out.data.par_chunks_mut(3 * w).enumerate().for_each(|(y, row)| self.undistort_row(img, y, row));
        Ok(out)
    }

    /// Undistorts the whole image.
    pub fn undistort(&self, img: &RgbF32) -> Result<RgbF32> {
        self.undistort_rows(img, self.height)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lut_layout_matches_the_sdk_test_vector() {
        // FORMAT.md §3.4: u = col + 0.5, v = row + 0.25 on a 6x4 image, channel 0..230.
        let (w, h) = (6, 4);
        let mut bytes = Vec::new();
        for k in 0..w * h {
            bytes.extend_from_slice(&((k % w) as f64 + 0.5).to_le_bytes());
        }
        for k in 0..w * h {
            bytes.extend_from_slice(&((k / w) as f64 + 0.25).to_le_bytes());
        }
        let lut = Lut::from_bytes(&bytes, w, h, Path::new("t.bin")).unwrap();
        let mut img = RgbF32::zeros(w, h);
        for k in 0..w * h {
            img.data[3 * k] = 10.0 * k as f32;
        }
        let out = lut.undistort(&img).unwrap();
        let got: Vec<f32> = out.data.iter().step_by(3).map(|v| v.trunc()).collect();
        let expected = [
            20.0, 30.0, 40.0, 50.0, 60.0, 0.0, 80.0, 90.0, 100.0, 110.0, 120.0, 0.0, 140.0, 150.0, 160.0, 170.0, 180.0,
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        ];
        assert_eq!(got, expected);
    }

    #[test]
    fn source_rows_are_the_raw_rows_a_prefix_reads() {
        let lut = Lut::identity(4, 6).unwrap();
        // Output row y samples raw rows y and y + 1 (the last row pairs with the one above).
        assert_eq!([0, 1, 2, 5, 6, 9].map(|r| lut.source_rows(r)), [0, 2, 3, 6, 6, 6]);
        let img = RgbF32::zeros(4, 3);
        assert!(lut.undistort_rows(&img, 2).is_ok());
        let e = lut.undistort_rows(&img, 3).unwrap_err().to_string();
        assert!(e.contains("its first 3 rows read 4 rows"), "{e}");
    }

    #[test]
    fn samples_on_the_last_row_and_column_are_kept() {
        let lut = Lut::from_coordinates(&[(1.0, 1.0), (0.0, 0.0), (1.0, 0.0), (0.0, 1.0)], 2, 2).unwrap();
        let img =
            RgbF32 { width: 2, height: 2, data: vec![1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 3.0, 3.0, 3.0, 4.0, 4.0, 4.0] };
        let out = lut.undistort(&img).unwrap();
        assert_eq!(out.data.iter().step_by(3).copied().collect::<Vec<_>>(), vec![4.0, 1.0, 2.0, 3.0]);
    }

    #[test]
    fn wrong_length_and_hash_are_named() {
        let e = Lut::from_bytes(&[0u8; 16], 2, 2, Path::new("x_lut.bin")).unwrap_err().to_string();
        assert_eq!(e, "x_lut.bin: 16 bytes, a 2x2 table has 2*2*2 f64 = 64 bytes");
        let scratch = tempfile::Builder::new().prefix("allday-lut-").tempdir().unwrap();
        let dir = scratch.path().to_path_buf();
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("stereo_wide_left_distortion_lut.bin");
        std::fs::write(&path, vec![0u8; 2 * 1280 * 960 * 8]).unwrap();
        let e = Lut::read(&path, "stereo_wide_left", 1280, 960).unwrap_err().to_string();
        assert!(e.contains("differs from the SDK's ab932f2c"), "{e}");
    }
}
