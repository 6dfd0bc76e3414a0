//! Depth from images of any size: resized to the network's resolution (or padded to a
//! multiple of 32 and cropped back), the prediction brought back to the image's size; up
//! to scale, or metric from the camera's height above a flat road (the predicted ground
//! plane's height is scaled to it); written as `.npy`, 16-bit PNG (KITTI's depth x 256)
//! and a colour map of the inverse depth; and, for consecutive frames, the lighting maps
//! C, B and the residual flow as images.

use crate::config::{Config, DataSource};
use crate::data::Frame;
use crate::error::{AlldayError, Result};
use allday_denoise::ImageTensors;
use allday_denoise::image::is_image_file;
use allday_geometry::Intrinsics;
use allday_nets::{DepthNet, MotionNet};
use candle_core::{Device, Tensor};
use image::{ImageBuffer, Luma, Rgb, RgbImage};
use nalgebra::{Matrix3, Vector3};
use std::path::{Path, PathBuf};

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

/// `frame` prepared for the network by `fit`, as `[1,3,H,W]`. Resizing is the data
/// loader's own ([`crate::data::resize_frame`]), so the network sees what it saw in
/// training and evaluation.
fn to_network(frame: &Frame, fit: Fit, config: &Config, device: &Device) -> Result<Tensor> {
    let (h, w) = (frame.height, frame.width);
    Ok(match fit {
        Fit::Resize => crate::data::resize_frame(frame, config.data.width, config.data.height)?.to_tensor(device)?,
        Fit::Pad => {
            let (ph, pw) = (h.div_ceil(32) * 32 - h, w.div_ceil(32) * 32 - w);
            let mut x = frame.to_tensor(device)?;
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
    let input = to_network(frame, fit, config, device)?;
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
    if depth.len() != w * h || !(camera_height.is_finite() && camera_height > 0.0) {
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

/// One image to predict and the name its outputs take under the output folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InputImage {
    /// The image file.
    pub path: PathBuf,
    /// The outputs' path under the output folder, without extension: a file's stem; for an
    /// image found in a folder, the folder's name and the image's path below it
    /// (`<drive>/image_02/data/0000000069`), so frames of the same name in different
    /// drives never meet; for a list entry, its path.
    pub name: PathBuf,
}

fn walk(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) -> Result<()> {
    let err = |e: std::io::Error| AlldayError::Invalid { arg: "inputs", reason: format!("{}: {e}", dir.display()) };
    // Deep enough for KITTI's <date>/<drive>/image_02/data; a bound against link cycles.
    if depth > 32 {
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(err)?
        .map(|e| e.map(|e| e.path()))
        .collect::<std::io::Result<_>>()
        .map_err(err)?;
    entries.sort();
    for path in entries {
        if path.is_dir() {
            walk(&path, depth + 1, out)?;
        } else if is_image_file(&path) {
            out.push(path);
        }
    }
    Ok(())
}

/// `path` without its extension, its root and any `.` or `..` components: a name that
/// stays inside the output folder.
fn relative_name(path: &Path) -> PathBuf {
    path.with_extension("").components().filter(|c| matches!(c, std::path::Component::Normal(_))).collect()
}

/// The images named by `inputs` — files, folders (walked recursively, sorted) and `.txt`
/// lists (one path per line) — with their output names. No image at all, an input that is
/// not an image, folder or list, or two images whose outputs would share a name, are
/// errors naming them.
pub fn input_images(inputs: &[PathBuf]) -> Result<Vec<InputImage>> {
    let bad = |reason: String| AlldayError::Invalid { arg: "inputs", reason };
    let mut images = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let mut found = Vec::new();
            walk(input, 0, &mut found)?;
            if found.is_empty() {
                return Err(bad(format!("{}: no PNG or JPEG image in this folder or below it", input.display())));
            }
            // Under the folder's own name, so two drives' folders given together stay apart.
            let folder = input.file_name().map(PathBuf::from).unwrap_or_default();
            for path in found {
                let name = folder.join(relative_name(path.strip_prefix(input).unwrap_or(&path)));
                images.push(InputImage { path, name });
            }
        } else if input.extension().is_some_and(|e| e == "txt") {
            let text = std::fs::read_to_string(input).map_err(|e| bad(format!("{}: {e}", input.display())))?;
            if text.trim().is_empty() {
                return Err(bad(format!("{}: the list names no image", input.display())));
            }
            for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
                let path = PathBuf::from(line.trim());
                if !is_image_file(&path) {
                    return Err(bad(format!(
                        "{}:{}: {} is not a PNG or JPEG file",
                        input.display(),
                        i + 1,
                        path.display()
                    )));
                }
                images.push(InputImage { name: relative_name(&path), path });
            }
        } else if is_image_file(input) {
            let name = PathBuf::from(input.file_stem().unwrap_or_default());
            images.push(InputImage { path: input.clone(), name });
        } else {
            return Err(bad(format!("{}: not a PNG or JPEG file, a folder or a .txt list", input.display())));
        }
    }
    if images.is_empty() {
        return Err(bad("no image to predict".into()));
    }
    let mut seen: std::collections::HashMap<&Path, &Path> = std::collections::HashMap::new();
    for image in &images {
        if let Some(first) = seen.insert(&image.name, &image.path) {
            return Err(bad(format!(
                "{} and {} would both write `{}` in the output folder (pass their parent folders instead, \
                 whose relative paths keep them apart)",
                first.display(),
                image.path.display(),
                image.name.display()
            )));
        }
    }
    Ok(images)
}

/// The camera of `image` when none is given (`predict --camera-height` without
/// `--intrinsics`): the `intrinsics.toml` of the folder-dataset sequence it sits in
/// (`<seq>/images/<file>`), the date's `calib_cam_to_cam.txt` for an image in KITTI raw's
/// layout (`<date>/<drive>/image_0N/data/<file>`), or RobotCar's camera at the training
/// size when `config` trained on RobotCar or the synthetic street (which renders with it);
/// otherwise an error that asks for the intrinsics. The caller resizes it to the image.
pub fn camera_of(image: &Path, config: &Config) -> Result<Intrinsics> {
    let sequence_camera = image.parent().and_then(Path::parent).map(|seq| seq.join("intrinsics.toml"));
    if let Some(file) = sequence_camera.filter(|f| f.is_file()) {
        return Ok(crate::data::read_intrinsics_file(&file)?);
    }
    if let Some(k) = kitti_camera_of(image)? {
        return Ok(k);
    }
    match config.data.source {
        DataSource::Synth | DataSource::Robotcar => {
            Ok(allday_synth::robotcar_intrinsics(config.data.width, config.data.height)?)
        }
        DataSource::Folder | DataSource::Kitti => Err(AlldayError::Invalid {
            arg: "intrinsics",
            reason: format!(
                "{}: --camera-height needs the camera: pass --intrinsics (a TOML of fx, fy, cx, cy, width, \
                 height); the checkpoint was trained on a folder dataset and the image is not in one",
                image.display()
            ),
        }),
    }
}

/// The rectified camera of an image in KITTI raw's layout, if it is in one.
fn kitti_camera_of(image: &Path) -> Result<Option<Intrinsics>> {
    let data = image.parent();
    let camera_dir = data.filter(|d| d.file_name() == Some("data".as_ref())).and_then(Path::parent);
    let camera = match camera_dir.and_then(Path::file_name).and_then(|n| n.to_str()) {
        Some("image_02") => allday_kitti::Camera::Left,
        Some("image_03") => allday_kitti::Camera::Right,
        _ => return Ok(None),
    };
    let Some(calib) = camera_dir.and_then(Path::parent).and_then(Path::parent).map(|d| d.join("calib_cam_to_cam.txt"))
    else {
        return Ok(None);
    };
    if !calib.is_file() {
        return Ok(None);
    }
    let cam = allday_kitti::RectifiedCamera::from_cam_to_cam(&allday_kitti::CalibFile::read(&calib)?, camera)?;
    let (fx, fy, cx, cy) = cam.intrinsics();
    Ok(Some(Intrinsics::new(fx, fy, cx, cy, cam.size.0, cam.size.1)?))
}

fn size_mismatch(path: &Path) -> AlldayError {
    AlldayError::ImageWrite { path: path.to_path_buf(), reason: "the pixels do not fit the size".into(), source: None }
}

/// Writes `depth` (`width x height`, metres or up to scale) as `<stem>.npy`,
/// `<stem>_depth16.png` (depth x 256, 16-bit, 0 = none, as KITTI) and `<stem>_depth.png`
/// (the inverse depth through `colormap`, normalised at its 95th percentile as
/// Monodepth2's figures) under `out`; a `stem` with folders (`drive/0001`) creates them.
pub fn write_depth(
    out: &Path,
    stem: &str,
    depth: &[f32],
    width: usize,
    height: usize,
    colormap: Colormap,
) -> Result<()> {
    let folder = out.join(stem).parent().map(Path::to_path_buf).unwrap_or_else(|| out.to_path_buf());
    std::fs::create_dir_all(&folder).map_err(|source| AlldayError::Write { path: folder.clone(), source })?;
    let npy = out.join(format!("{stem}.npy"));
    allday_geometry::npy::write_npy(&npy, &[height, width], depth)?;
    let png16 = out.join(format!("{stem}_depth16.png"));
    let pixels: Vec<u16> = depth.iter().map(|&d| (d as f64 * 256.0).round().clamp(0.0, 65535.0) as u16).collect();
    ImageBuffer::<Luma<u16>, Vec<u16>>::from_raw(width as u32, height as u32, pixels)
        .ok_or_else(|| size_mismatch(&png16))?
        .save(&png16)
        .map_err(|e| AlldayError::image_write(&png16, e))?;
    let colour = out.join(format!("{stem}_depth.png"));
    colorize_inverse_depth(depth, width, height, colormap)
        .ok_or_else(|| size_mismatch(&colour))?
        .save(&colour)
        .map_err(|e| AlldayError::image_write(&colour, e))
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
    if values.len() != width * height || !(span.is_finite() && span > 0.0) {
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
    let (t, s) = (to_network(target, fit, config, device)?, to_network(source, fit, config, device)?);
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

    /// A scratch folder removed when the returned guard drops.
    fn scratch(name: &str) -> tempfile::TempDir {
        tempfile::Builder::new().prefix(&format!("allday-predict-{name}-")).tempdir().unwrap()
    }

    #[test]
    fn a_depth_image_that_cannot_be_written_is_an_image_write_error_naming_the_file() {
        let scratch = scratch("write");
        let dir = scratch.path();
        std::fs::create_dir_all(dir.join("frame_depth16.png")).unwrap(); // a folder in the way
        match write_depth(dir, "frame", &[1.0; 6], 3, 2, Colormap::Magma) {
            Err(AlldayError::ImageWrite { path, source: Some(_), .. }) => {
                assert_eq!(path, dir.join("frame_depth16.png"))
            }
            other => panic!("{other:?}"),
        }
        assert!(dir.join("frame.npy").is_file(), "the .npy before it is written");
    }

    #[test]
    fn inputs_mirror_their_folders_and_collisions_are_errors() {
        let scratch = scratch("inputs");
        let dir = scratch.path();
        for f in ["a/image_02/data/0069.png", "b/image_02/data/0069.JPG", "b/notes.txt", "c.png", "d/0069.jpeg"] {
            let path = dir.join(f);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(&path, b"").unwrap();
        }
        std::fs::create_dir_all(dir.join("empty/deeper")).unwrap();
        let list = dir.join("list.txt");
        std::fs::write(&list, format!("{}\n\n", dir.join("d/0069.jpeg").display())).unwrap();
        let images = input_images(&[dir.join("a"), dir.join("b"), dir.join("c.png")]).unwrap();
        let names: Vec<&str> = images.iter().map(|i| i.name.to_str().unwrap()).collect();
        assert_eq!(names, ["a/image_02/data/0069", "b/image_02/data/0069", "c"]);
        assert_eq!(images[1].path, dir.join("b/image_02/data/0069.JPG"));
        // A list entry keeps its whole path (inside the output folder).
        let listed = input_images(std::slice::from_ref(&list)).unwrap();
        assert_eq!(listed[0].name, relative_name(&dir.join("d/0069.jpeg")));
        assert!(listed[0].name.is_relative() && listed[0].name.ends_with("d/0069"));
        // The same stem from two places is an error naming both, not an overwrite.
        let err = input_images(&[dir.join("a/image_02/data/0069.png"), dir.join("b/image_02/data/0069.JPG")])
            .unwrap_err()
            .to_string();
        assert!(err.contains("a/image_02/data/0069.png") && err.contains("0069.JPG") && err.contains("both"), "{err}");
        let empty = input_images(&[dir.join("empty")]).unwrap_err().to_string();
        assert!(empty.contains("empty") && empty.contains("no PNG or JPEG"), "{empty}");
        let other = input_images(&[dir.join("b/notes.txt")]).unwrap_err().to_string();
        assert!(other.contains("notes.txt") && other.contains("names no image"), "{other}");
        std::fs::write(dir.join("b/notes.txt"), "one.bmp\n").unwrap();
        let other = input_images(&[dir.join("b/notes.txt")]).unwrap_err().to_string();
        assert!(other.contains("notes.txt:1") && other.contains("one.bmp"), "{other}");
        let unknown = input_images(&[dir.join("x.bmp")]).unwrap_err().to_string();
        assert!(unknown.contains("x.bmp") && unknown.contains("not a PNG or JPEG"), "{unknown}");
        assert!(input_images(&[]).unwrap_err().to_string().contains("no image"));
    }

    #[test]
    fn camera_height_needs_a_known_camera() {
        let scratch = scratch("camera");
        let dir = scratch.path();
        let mut config = Config::preset("baseline").unwrap();
        config.data.source = DataSource::Folder;
        let err = camera_of(&dir.join("x.png"), &config).unwrap_err().to_string();
        assert!(err.contains("x.png") && err.contains("--intrinsics"), "{err}");
        // A folder-dataset sequence carries its camera.
        std::fs::create_dir_all(dir.join("seq/images")).unwrap();
        std::fs::write(
            dir.join("seq/intrinsics.toml"),
            "fx = 50.0\nfy = 60.0\ncx = 31.5\ncy = 15.5\nwidth = 64\nheight = 32\n",
        )
        .unwrap();
        let k = camera_of(&dir.join("seq/images/x.png"), &config).unwrap();
        assert_eq!((k.fx, k.fy, k.width), (50.0, 60.0, 64));
        config.data.source = DataSource::Synth;
        assert_eq!(camera_of(&dir.join("x.png"), &config).unwrap().width, config.data.width);
    }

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
        let scratch = scratch("depth");
        let dir = scratch.path();
        let depth = [1.0f32, 2.5, 100.0, 300.0, 0.0, 10.0];
        write_depth(dir, "x", &depth, 3, 2, Colormap::Magma).unwrap();
        let png = image::open(dir.join("x_depth16.png")).unwrap().into_luma16();
        assert_eq!(png.as_raw(), &vec![256u16, 640, 25600, 65535, 0, 2560]);
        let (shape, back) = allday_geometry::npy::read_npy(&dir.join("x.npy")).unwrap();
        assert_eq!((shape, back), (vec![2, 3], depth.to_vec()));
        let colour = image::open(dir.join("x_depth.png")).unwrap().into_rgb8();
        // Near is bright in magma, far dark.
        let luma = |p: &Rgb<u8>| p.0.iter().map(|&c| c as u32).sum::<u32>();
        assert!(luma(colour.get_pixel(0, 0)) > luma(colour.get_pixel(2, 0)));
    }
}
