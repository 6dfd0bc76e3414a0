//! Depth from images of any size: resized to the network's resolution (or padded to a
//! multiple of 32 and cropped back), the prediction brought back to the image's size; up
//! to scale, or metric from the camera's height above a flat road (the predicted ground
//! plane's height is scaled to it); written as `.npy`, 16-bit PNG (KITTI's depth x 256)
//! and a colour map of the inverse depth; and, for consecutive frames, the lighting maps
//! C, B and the residual flow as images.

use crate::config::Config;
use crate::data::Frame;
use crate::error::{AlldayError, Result};
use allday_geometry::Intrinsics;
use allday_nets::{DepthNet, MotionNet};
use candle_core::{Device, Tensor};
use image::{ImageBuffer, Luma, Rgb, RgbImage};
use nalgebra::{Matrix3, Vector3};
use std::path::Path;

/// How an image reaches the network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Fit {
    /// Resized to the training resolution (`data.width x data.height`), the prediction
    /// resized back: the scale of objects the network saw in training.
    Resize,
    /// Run at the image's own size, padded (edge replication) to a multiple of 32 and
    /// cropped back.
    Pad,
}

/// The colour map of the inverse-depth image.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Colormap {
    /// Perceptually uniform, dark = far (Monodepth2's figures).
    Magma,
    /// Google's Turbo.
    Turbo,
}

/// A frame as a `[1,3,H,W]` tensor.
pub fn frame_tensor(frame: &Frame, device: &Device) -> Result<Tensor> {
    Ok(crate::data::stack_frames(&[frame], device)?)
}

/// `image` `[1,C,H,W]` prepared for the network by `fit`.
fn to_network(image: &Tensor, fit: Fit, config: &Config) -> Result<Tensor> {
    let (_, _, h, w) = image.dims4()?;
    Ok(match fit {
        Fit::Resize => allday_ops::resize_bilinear(image, config.data.height, config.data.width)?,
        Fit::Pad => {
            let (ph, pw) = (h.div_ceil(32) * 32 - h, w.div_ceil(32) * 32 - w);
            let mut x = image.clone();
            if pw > 0 {
                let edge = x.narrow(3, w - 1, 1)?.repeat((1, 1, 1, pw))?;
                x = Tensor::cat(&[&x, &edge], 3)?;
            }
            if ph > 0 {
                let edge = x.narrow(2, h - 1, 1)?.repeat((1, 1, ph, 1))?;
                x = Tensor::cat(&[&x, &edge], 2)?;
            }
            x
        }
    })
}

/// `map` `[1,C,h,w]` from the network's grid back to the image's `width x height`.
fn from_network(map: &Tensor, fit: Fit, width: usize, height: usize) -> Result<Tensor> {
    Ok(match fit {
        Fit::Resize => allday_ops::resize_bilinear(map, height, width)?,
        Fit::Pad => map.narrow(2, 0, height)?.narrow(3, 0, width)?,
    })
}

/// Depth (up to scale) of `frame` at its own size, row-major.
pub fn predict_frame(
    depth_net: &DepthNet,
    config: &Config,
    frame: &Frame,
    fit: Fit,
    device: &Device,
) -> Result<Vec<f32>> {
    let input = to_network(&frame_tensor(frame, device)?, fit, config)?;
    let disp = from_network(&depth_net.forward(&input, false)?[0], fit, frame.width, frame.height)?;
    let depth = allday_nets::disp_to_depth(&disp, config.model.min_depth, config.model.max_depth)?;
    Ok(depth.flatten_all()?.to_vec1::<f32>()?)
}

/// The factor that makes `depth` metric, given the camera's height above a flat road: a
/// plane is fitted (least squares, twice re-fitted to the half of the points nearest to
/// it) to the back-projected points of the bottom 30 % of the image's central half, and
/// `camera_height` divided by the origin's distance to it. None when too few points.
pub fn scale_from_camera_height(depth: &[f32], camera: &Intrinsics, camera_height: f64) -> Option<f64> {
    let (w, h) = (camera.width, camera.height);
    if depth.len() != w * h || !(camera_height > 0.0) {
        return None;
    }
    let mut points: Vec<Vector3<f64>> = Vec::new();
    for y in (h * 7 / 10)..h {
        for x in (w / 4)..(3 * w / 4) {
            let d = depth[y * w + x] as f64;
            if d.is_finite() && d > 0.0 {
                points.push(camera.backproject(x as f64, y as f64, d).coords);
            }
        }
    }
    let mut plane = None;
    for _ in 0..3 {
        if points.len() < 10 {
            return None;
        }
        let centroid = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
        let scatter: Matrix3<f64> = points.iter().map(|p| (p - centroid) * (p - centroid).transpose()).sum();
        let eig = scatter.symmetric_eigen();
        let (i, _) = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
        let normal: Vector3<f64> = eig.eigenvectors.column(i).into();
        let offset = normal.dot(&centroid);
        plane = Some(offset.abs());
        let mut residuals: Vec<(f64, usize)> =
            points.iter().enumerate().map(|(k, p)| ((normal.dot(p) - offset).abs(), k)).collect();
        residuals.sort_by(|a, b| a.0.total_cmp(&b.0));
        let keep: Vec<Vector3<f64>> = residuals[..residuals.len() / 2 + 1].iter().map(|&(_, k)| points[k]).collect();
        points = keep;
    }
    plane.filter(|&d| d > 0.0).map(|d| camera_height / d)
}

fn save_err(path: &Path, e: impl std::fmt::Display) -> AlldayError {
    AlldayError::Checkpoint { path: path.to_path_buf(), reason: e.to_string() }
}

/// Writes `depth` (`width x height`, metres or up to scale) as `<stem>.npy`,
/// `<stem>_depth16.png` (depth x 256, 16-bit, 0 = none, as KITTI) and `<stem>_depth.png`
/// (the inverse depth through `colormap`, normalised at its 95th percentile as
/// Monodepth2's figures) under `out`.
pub fn write_depth(
    out: &Path,
    stem: &str,
    depth: &[f32],
    width: usize,
    height: usize,
    colormap: Colormap,
) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| save_err(out, e))?;
    let npy = out.join(format!("{stem}.npy"));
    allday_geometry::npy::write_npy(&npy, &[height, width], depth)?;
    let png16 = out.join(format!("{stem}_depth16.png"));
    let pixels: Vec<u16> = depth.iter().map(|&d| (d as f64 * 256.0).round().clamp(0.0, 65535.0) as u16).collect();
    ImageBuffer::<Luma<u16>, Vec<u16>>::from_raw(width as u32, height as u32, pixels)
        .ok_or_else(|| save_err(&png16, "size mismatch"))?
        .save(&png16)
        .map_err(|e| save_err(&png16, e))?;
    let colour = out.join(format!("{stem}_depth.png"));
    colorize_inverse_depth(depth, width, height, colormap)
        .ok_or_else(|| save_err(&colour, "size mismatch"))?
        .save(&colour)
        .map_err(|e| save_err(&colour, e))
}

/// The inverse depth through `colormap`, normalised at its 95th percentile.
pub fn colorize_inverse_depth(depth: &[f32], width: usize, height: usize, colormap: Colormap) -> Option<RgbImage> {
    if depth.len() != width * height {
        return None;
    }
    let inv: Vec<f64> = depth.iter().map(|&d| if d > 0.0 { 1.0 / d as f64 } else { 0.0 }).collect();
    let mut sorted: Vec<f64> = inv.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f64::total_cmp);
    let hi = sorted.get(sorted.len() * 95 / 100).copied().unwrap_or(1.0).max(1e-12);
    let gradient = match colormap {
        Colormap::Magma => colorous::MAGMA,
        Colormap::Turbo => colorous::TURBO,
    };
    Some(RgbImage::from_fn(width as u32, height as u32, |x, y| {
        let v = inv[y as usize * width + x as usize] / hi;
        let c = gradient.eval_continuous(if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 });
        Rgb([c.r, c.g, c.b])
    }))
}

/// A diverging colour image of `values` around `centre` (blue below, red above),
/// saturating at `centre -/+ span`.
pub fn diverging(values: &[f32], width: usize, height: usize, centre: f64, span: f64) -> Option<RgbImage> {
    if values.len() != width * height || !(span > 0.0) {
        return None;
    }
    Some(RgbImage::from_fn(width as u32, height as u32, |x, y| {
        let v = values[y as usize * width + x as usize] as f64;
        let t = if v.is_finite() { (0.5 + 0.5 * (v - centre) / span).clamp(0.0, 1.0) } else { 0.5 };
        let c = colorous::RED_BLUE.eval_continuous(1.0 - t);
        Rgb([c.r, c.g, c.b])
    }))
}

/// The lighting change and residual flow of the pair (`target`, `source`), as images at
/// the target's size: `C` (log2 scale, -/+ 1 stop), `B` (-/+ 0.25) and the flow (Middlebury
/// colours). Entries are None for heads the model lacks.
pub fn pair_maps(
    motion: &MotionNet,
    config: &Config,
    target: &Frame,
    source: &Frame,
    fit: Fit,
    device: &Device,
) -> Result<(Option<RgbImage>, Option<RgbImage>, Option<RgbImage>)> {
    let (w, h) = (target.width, target.height);
    if (source.width, source.height) != (w, h) {
        return Err(AlldayError::Invalid {
            arg: "source",
            reason: format!("{}x{} differs from the target's {w}x{h}", source.width, source.height),
        });
    }
    let (t, s) = (
        to_network(&frame_tensor(target, device)?, fit, config)?,
        to_network(&frame_tensor(source, device)?, fit, config)?,
    );
    let m = motion.forward(&t, &s, false)?;
    let back = |x: &Tensor| -> Result<Vec<f32>> { Ok(from_network(x, fit, w, h)?.flatten_all()?.to_vec1::<f32>()?) };
    let (mut c, mut b, mut f) = (None, None, None);
    if let Some(l) = &m.lighting {
        let log_c: Vec<f32> = back(&l.contrast.mean_keepdim(1)?)?.iter().map(|v| v.log2()).collect();
        c = diverging(&log_c, w, h, 0.0, 1.0);
        if let Some(bright) = &l.brightness {
            b = diverging(&back(&bright.mean_keepdim(1)?)?, w, h, 0.0, 0.25);
        }
    }
    if let Some(flow) = &m.flow {
        let (_, _, nh, nw) = t.dims4()?;
        let full = allday_flow::upsample_flow(&flow[0], nh, nw)?;
        // Back to the image's pixels: resizing scales the vectors too.
        let (sx, sy) = match fit {
            Fit::Resize => (w as f64 / nw as f64, h as f64 / nh as f64),
            Fit::Pad => (1.0, 1.0),
        };
        let u = (from_network(&full.narrow(1, 0, 1)?, fit, w, h)? * sx)?;
        let v = (from_network(&full.narrow(1, 1, 1)?, fit, w, h)? * sy)?;
        f = Some(allday_flow::flow_to_image(&Tensor::cat(&[u, v], 1)?, None)?);
    }
    Ok((c, b, f))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_height_recovers_the_scale_of_a_flat_road() {
        let camera = Intrinsics::new(100.0, 100.0, 63.5, 31.5, 128, 64).unwrap();
        let height = 1.6;
        // A flat road (y = height in camera coordinates) below the horizon, walls above,
        // predicted at a third of the true scale.
        let depth: Vec<f32> = (0..64 * 128)
            .map(|i| {
                let y = (i / 128) as f64;
                let z = if y > camera.cy + 1.0 { height * camera.fy / (y - camera.cy) } else { 30.0 };
                (z / 3.0) as f32
            })
            .collect();
        let s = scale_from_camera_height(&depth, &camera, height).unwrap();
        assert!((s - 3.0).abs() < 1e-3, "scale {s}");
        assert!(scale_from_camera_height(&depth[1..], &camera, height).is_none());
        assert!(scale_from_camera_height(&depth, &camera, -1.0).is_none());
    }

    #[test]
    fn depth_files_follow_the_kitti_convention() {
        let dir = std::env::temp_dir().join(format!("allday-predict-{}", std::process::id()));
        let depth = [1.0f32, 2.5, 100.0, 300.0, 0.0, 10.0];
        write_depth(&dir, "x", &depth, 3, 2, Colormap::Magma).unwrap();
        let png = image::open(dir.join("x_depth16.png")).unwrap().into_luma16();
        assert_eq!(png.as_raw(), &vec![256u16, 640, 25600, 65535, 0, 2560]);
        let (shape, back) = allday_geometry::npy::read_npy(&dir.join("x.npy")).unwrap();
        assert_eq!((shape, back), (vec![2, 3], depth.to_vec()));
        let colour = image::open(dir.join("x_depth.png")).unwrap().into_rgb8();
        // Near is bright in magma, far dark.
        let luma = |p: &Rgb<u8>| p.0.iter().map(|&c| c as u32).sum::<u32>();
        assert!(luma(colour.get_pixel(0, 0)) > luma(colour.get_pixel(2, 0)));
        std::fs::remove_dir_all(dir).unwrap();
    }
}
