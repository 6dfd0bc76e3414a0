//! Preparation of training images: demosaic, undistort, crop the bonnet, resize, write PNGs
//! and an index. Parallel over frames, resumable (finished images are kept) and idempotent
//! (a second run with the same settings writes nothing new).

use crate::calibration::{Camera, CameraModel};
use crate::demosaic::{Demosaic, demosaic};
use crate::error::{Result, RobotcarError};
use crate::image::{area_taps, resize_area, write_png};
use crate::text::TimestampEntry;
use crate::traversal::Traversal;
use crate::undistort::Lut;
use allday_base::Intrinsics;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Settings of a preparation run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PrepareConfig {
    /// The camera whose frames are prepared.
    pub camera: Camera,
    /// Output width (default 640; 320 for CPU training).
    pub width: usize,
    /// Output height (default 384; 192 for CPU training).
    pub height: usize,
    /// Fraction of rows removed at the bottom (the bonnet): 0.2 keeps 768 of 960 rows.
    pub crop_bottom: f64,
    /// Demosaicing method.
    pub demosaic: Demosaic,
}

impl Default for PrepareConfig {
    fn default() -> Self {
        PrepareConfig {
            camera: Camera::StereoLeft,
            width: 640,
            height: 384,
            crop_bottom: 0.2,
            demosaic: Demosaic::EdgeAware,
        }
    }
}

impl PrepareConfig {
    /// Rows kept of an image `height` rows tall.
    pub fn kept_rows(&self, height: usize) -> usize {
        ((height as f64) * (1.0 - self.crop_bottom)).round() as usize
    }

    fn check(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(RobotcarError::invalid(
                "width/height",
                format!("must be positive, got {}x{}", self.width, self.height),
            ));
        }
        if !(0.0..0.95).contains(&self.crop_bottom) {
            return Err(RobotcarError::invalid(
                "crop_bottom",
                format!("must be in [0, 0.95), got {}", self.crop_bottom),
            ));
        }
        Ok(())
    }

    /// The settings file's text: what makes two runs' outputs the same.
    fn describe(&self, traversal: &str, model: &CameraModel, full: &Intrinsics, net: &Intrinsics) -> String {
        format!(
            "# allday-robotcar prepare settings; a run with other settings needs another output folder\n\
             traversal = \"{traversal}\"\ncamera = \"{}\"\nmodel = \"{}\"\nwidth = {}\nheight = {}\ncrop_bottom = {}\ndemosaic = \"{:?}\"\n\
             # intrinsics of the written images (pixels, centres at integers)\n\
             fx = {:.9}\nfy = {:.9}\ncx = {:.9}\ncy = {:.9}\n\
             # intrinsics of the undistorted, cropped full-resolution image ({}x{})\n\
             full_fx = {:.9}\nfull_fy = {:.9}\nfull_cx = {:.9}\nfull_cy = {:.9}\n",
            self.camera.directory(),
            model.name,
            self.width,
            self.height,
            self.crop_bottom,
            self.demosaic,
            net.fx,
            net.fy,
            net.cx,
            net.cy,
            full.width,
            full.height,
            full.fx,
            full.fy,
            full.cx,
            full.cy,
        )
    }
}

/// The intrinsics after preparation of `width x height` raw images: (full resolution
/// cropped, output resolution).
pub fn prepared_intrinsics(
    model: &CameraModel,
    width: usize,
    height: usize,
    config: &PrepareConfig,
) -> Result<(Intrinsics, Intrinsics)> {
    let full = model.intrinsics(width, height)?.cropped(0, 0, width, config.kept_rows(height))?;
    let net = full.resized(config.width, config.height)?;
    Ok((full, net))
}

/// Progress of a run, passed to the caller's callback.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Progress {
    /// Frames handled so far (written, kept or missing).
    pub done: usize,
    /// Frames to handle.
    pub total: usize,
}

/// What a run did.
#[derive(Clone, Debug, PartialEq)]
pub struct PrepareReport {
    /// Images written by this run.
    pub written: usize,
    /// Images already present from an earlier run, kept.
    pub kept: usize,
    /// Frames whose raw image is absent (chunk not downloaded).
    pub missing: Vec<i64>,
    /// Intrinsics of the written images.
    pub intrinsics: Intrinsics,
    /// Intrinsics of the undistorted, cropped full-resolution image.
    pub full_intrinsics: Intrinsics,
    /// `index.csv`.
    pub index: PathBuf,
}

/// Rows beyond the last one read that a demosaic needs to give that row its full-image value
/// (the edge-aware method reads 2 rows around a pixel for green, then green 1 row around).
const DEMOSAIC_REACH: usize = 3;

fn check_raw(raw: &crate::image::BayerImage, lut: &Lut) -> Result<()> {
    if (raw.width, raw.height) != (lut.width, lut.height) {
        return Err(RobotcarError::invalid(
            "raw",
            format!("{}x{} image for a {}x{} distortion table", raw.width, raw.height, lut.width, lut.height),
        ));
    }
    Ok(())
}

/// Prepares one image: raw mosaic -> RGB, undistorted, cropped, resized, 8-bit. Fused: only
/// the raw rows the crop reads are demosaiced, and each output row undistorts the rows it
/// averages into a scratch row, resizes and rounds them at once (no full-size intermediates).
/// [`prepare_image_composed`] is the same in separate passes.
pub fn prepare_image(raw: &crate::image::BayerImage, lut: &Lut, config: &PrepareConfig) -> Result<Vec<u8>> {
    config.check()?;
    check_raw(raw, lut)?;
    let kept = config.kept_rows(lut.height);
    let needed = (lut.source_rows(kept) + DEMOSAIC_REACH).min(raw.height).max(2);
    let top =
        crate::image::BayerImage { width: raw.width, height: needed, data: raw.data[..raw.width * needed].to_vec() };
    let rgb = demosaic(&top, config.camera.bayer_pattern(), config.demosaic)?;
    lut.check_image(&rgb, kept)?;
    let (ow, oh) = (config.width, config.height);
    let (tx, ty) = (area_taps(lut.width, ow), area_taps(kept, oh));
    let mut out = vec![0u8; 3 * ow * oh];
    out.par_chunks_mut(3 * ow).enumerate().for_each_init(
        || (vec![0.0f32; 3 * lut.width], vec![0.0f32; 3 * ow]),
        |(scratch, acc), (oy, row)| {
            acc.fill(0.0);
            for &(sy, wy) in &ty[oy] {
                lut.undistort_row(&rgb, sy, scratch);
                for (px, taps) in acc.chunks_exact_mut(3).zip(&tx) {
                    for &(sx, wx) in taps {
                        let w = wx * wy;
                        let s = &scratch[3 * sx..3 * sx + 3];
                        px[0] += w * s[0];
                        px[1] += w * s[1];
                        px[2] += w * s[2];
                    }
                }
            }
            for (o, v) in row.iter_mut().zip(acc.iter()) {
                *o = v.round().clamp(0.0, 255.0) as u8;
            }
        },
    );
    Ok(out)
}

/// The composed reference of [`prepare_image`]: full demosaic, undistortion of the kept rows,
/// area resize, 8-bit cast, each a separate pass over whole images.
pub fn prepare_image_composed(raw: &crate::image::BayerImage, lut: &Lut, config: &PrepareConfig) -> Result<Vec<u8>> {
    config.check()?;
    check_raw(raw, lut)?;
    let rgb = demosaic(raw, config.camera.bayer_pattern(), config.demosaic)?;
    let undistorted = lut.undistort_rows(&rgb, config.kept_rows(lut.height))?;
    Ok(resize_area(&undistorted, config.width, config.height)?.to_u8_saturating())
}

/// Where a prepared frame goes.
pub fn prepared_path(out: &Path, camera: Camera, timestamp: i64) -> PathBuf {
    out.join(camera.directory()).join(format!("{timestamp}.png"))
}

/// Prepares `frames` (all of the camera's frames when `None`) of `traversal` into `out`.
pub fn prepare(
    traversal: &Traversal,
    lut: &Lut,
    model: &CameraModel,
    config: &PrepareConfig,
    frames: Option<&[TimestampEntry]>,
    out: &Path,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<PrepareReport> {
    config.check()?;
    let (full, net) = prepared_intrinsics(model, lut.width, lut.height, config)?;
    std::fs::create_dir_all(out.join(config.camera.directory())).map_err(|e| RobotcarError::io(out, e))?;
    let settings_path = out.join("prepare.toml");
    let settings = config.describe(&traversal.name(), model, &full, &net);
    match std::fs::read_to_string(&settings_path) {
        Ok(existing) if existing != settings => {
            return Err(RobotcarError::parse(
                &settings_path,
                0,
                "this folder was prepared with other settings; use another output folder or delete it",
            ));
        }
        Ok(_) => {}
        Err(_) => std::fs::write(&settings_path, &settings).map_err(|e| RobotcarError::io(&settings_path, e))?,
    }
    let all;
    let frames = match frames {
        Some(f) => f,
        None => {
            all = traversal.camera_timestamps(config.camera)?;
            &all
        }
    };
    let done = AtomicUsize::new(0);
    let total = frames.len();
    // Per frame: Some(true) written, Some(false) kept, None missing.
    let outcome: Vec<Option<bool>> = frames
        .par_iter()
        .map(|entry| -> Result<Option<bool>> {
            let target = prepared_path(out, config.camera, entry.timestamp);
            let result = if target.exists() {
                Some(false)
            } else {
                match traversal.read_image(config.camera, entry.timestamp)? {
                    None => None,
                    Some(raw) => {
                        let pixels = prepare_image(&raw, lut, config).map_err(|e| match e {
                            RobotcarError::Invalid { reason, .. } => {
                                RobotcarError::parse(traversal.image_path(config.camera, entry.timestamp), 0, reason)
                            }
                            other => other,
                        })?;
                        // Write then rename, so an interrupted run never leaves a partial PNG.
                        let partial = target.with_extension("png.partial");
                        write_png(&partial, &pixels, config.width, config.height, image::ColorType::Rgb8)?;
                        std::fs::rename(&partial, &target).map_err(|e| RobotcarError::io(&target, e))?;
                        Some(true)
                    }
                }
            };
            progress(Progress { done: done.fetch_add(1, Ordering::Relaxed) + 1, total });
            Ok(result)
        })
        .collect::<Result<_>>()?;
    let mut index = String::from("timestamp,chunk,image\n");
    let mut missing = Vec::new();
    for (entry, o) in frames.iter().zip(&outcome) {
        match o {
            Some(_) => {
                index += &format!(
                    "{},{},{}/{}.png\n",
                    entry.timestamp,
                    entry.chunk,
                    config.camera.directory(),
                    entry.timestamp
                )
            }
            None => missing.push(entry.timestamp),
        }
    }
    let index_path = out.join("index.csv");
    std::fs::write(&index_path, index).map_err(|e| RobotcarError::io(&index_path, e))?;
    Ok(PrepareReport {
        written: outcome.iter().filter(|o| **o == Some(true)).count(),
        kept: outcome.iter().filter(|o| **o == Some(false)).count(),
        missing,
        intrinsics: net,
        full_intrinsics: full,
        index: index_path,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demosaic::BayerPattern;
    use crate::image::BayerImage;

    /// A mosaic of a smooth colour field with edges, and a LUT with barrel distortion.
    fn scene(w: usize, h: usize) -> (BayerImage, Lut) {
        let raw = BayerPattern::Gbrg.mosaic(w, h, |x, y| {
            let v = |a: usize, b: usize| ((a * 7 + b * 3 + (x / 5) * 40) % 256) as u8;
            [v(x, y), v(y, x), if (x / 9 + y / 7) % 2 == 0 { 30 } else { 220 }]
        });
        let (cx, cy) = ((w - 1) as f64 / 2.0, (h - 1) as f64 / 2.0);
        let r2 = cx * cx + cy * cy;
        let coords: Vec<(f64, f64)> = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x as f64, y as f64)))
            .map(|(x, y)| {
                let s = 1.0 - 0.1 * ((x - cx).powi(2) + (y - cy).powi(2)) / r2;
                (cx + (x - cx) * s, cy + (y - cy) * s + 0.3)
            })
            .collect();
        (raw, Lut::from_coordinates(&coords, w, h).unwrap())
    }

    #[test]
    fn fused_preparation_matches_the_composed_passes() {
        let (raw, lut) = scene(96, 72);
        for demosaic in [Demosaic::EdgeAware, Demosaic::Bilinear] {
            for (w, h) in [(48, 29), (24, 15), (96, 58), (35, 20)] {
                let config = PrepareConfig { width: w, height: h, demosaic, ..Default::default() };
                let fused = prepare_image(&raw, &lut, &config).unwrap();
                let composed = prepare_image_composed(&raw, &lut, &config).unwrap();
                // Only the summation order differs: at most one level, on rare pixels.
                let differing = fused.iter().zip(&composed).filter(|(a, b)| a != b).count();
                let worst = fused.iter().zip(&composed).map(|(a, b)| (*a as i32 - *b as i32).abs()).max().unwrap();
                assert!(
                    worst <= 1 && differing * 200 <= fused.len(),
                    "{demosaic:?} {w}x{h}: {differing} differ, worst {worst}"
                );
            }
        }
    }

    #[test]
    fn a_raw_image_of_the_wrong_size_is_named() {
        let (raw, lut) = scene(96, 72);
        let small = BayerImage { width: 64, height: 72, data: raw.data[..64 * 72].to_vec() };
        let e = prepare_image(&small, &lut, &PrepareConfig::default()).unwrap_err().to_string();
        assert!(e.contains("64x72 image for a 96x72 distortion table"), "{e}");
    }
}
