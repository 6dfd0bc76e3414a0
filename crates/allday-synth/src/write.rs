//! Writing a sequence to disk in the layout of `docs/data-formats.md`: PNG images, `.npy`
//! ground truth, text poses and split files, and a `sequence.toml` describing it all.
//! Files are named by timestamp (microseconds), as RobotCar's are, so split files name
//! frames the same way for both datasets.

use crate::color::to_u8;
use crate::error::{Result, SynthError};
use crate::sequence::{Frame, Plane, Sequence};
use crate::splits::{Splits, split};
use allday_base::Triplet;
use allday_base::npy::write_npy;
use image::{GrayImage, RgbImage};
use nalgebra::Point3;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Version of the on-disk layout, recorded in `sequence.toml`.
pub const FORMAT_VERSION: u32 = 1;

/// The per-frame folders, in the order they are documented.
pub const FRAME_FOLDERS: [&str; 8] =
    ["rgb", "clean", "depth", "flow", "mask", "status", "lighting_image", "lighting_linear"];

#[derive(Serialize)]
struct Intrinsics {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    width: usize,
    height: usize,
}

#[derive(Serialize)]
struct Metadata<'a> {
    format_version: u32,
    generator: String,
    condition: String,
    seed: u64,
    frames: usize,
    frame_rate: f64,
    intrinsics: Intrinsics,
    config: &'a crate::config::SynthConfig,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> SynthError + '_ {
    move |e| SynthError::io(path, e)
}

fn write_rgb(path: &Path, p: &Plane<[f32; 3]>) -> Result<()> {
    let img =
        RgbImage::from_fn(p.width as u32, p.height as u32, |x, y| image::Rgb(p.at(x as usize, y as usize).map(to_u8)));
    img.save(path).map_err(|e| SynthError::image(path, e))
}

fn write_gray(path: &Path, width: usize, height: usize, value: impl Fn(usize) -> u8) -> Result<()> {
    let img =
        GrayImage::from_fn(width as u32, height as u32, |x, y| image::Luma([value(y as usize * width + x as usize)]));
    img.save(path).map_err(|e| SynthError::image(path, e))
}

/// Writes one frame's files into the folders under `dir`.
pub fn write_frame(dir: &Path, frame: &Frame) -> Result<()> {
    let name = frame.timestamp_us.to_string();
    let (w, h) = (frame.rgb.width, frame.rgb.height);
    let file = |folder: &str, ext: &str| dir.join(folder).join(format!("{name}.{ext}"));
    write_rgb(&file("rgb", "png"), &frame.rgb)?;
    write_rgb(&file("clean", "png"), &frame.clean)?;
    write_npy(&file("depth", "npy"), &[h, w], &frame.depth.data)?;
    let flow: Vec<f32> = frame.flow.data.iter().flatten().copied().collect();
    write_npy(&file("flow", "npy"), &[h, w, 2], &flow)?;
    write_gray(&file("mask", "png"), w, h, |i| if frame.moving.data[i] { 255 } else { 0 })?;
    write_gray(&file("status", "png"), w, h, |i| frame.status.data[i])?;
    // The single-channel C* (what the network's C predicts); per-channel values stay in memory.
    write_npy(&file("lighting_image", "npy"), &[h, w], &frame.lighting_image_scalar.data)?;
    write_npy(&file("lighting_linear", "npy"), &[h, w], &frame.lighting_linear_scalar.data)?;
    Ok(())
}

/// One line per triplet: `<previous> <centre> <next>` timestamps (the paper's format).
pub fn triplet_lines(triplets: &[Triplet], timestamps: &[u64]) -> String {
    let mut out = String::new();
    for t in triplets {
        let _ = writeln!(out, "{} {} {}", timestamps[t.previous], timestamps[t.centre], timestamps[t.next]);
    }
    out
}

/// What [`write_sequence`] wrote.
#[derive(Clone, Debug)]
pub struct Written {
    /// The sequence folder.
    pub dir: PathBuf,
    /// Frames written.
    pub frames: usize,
    /// The splits written under `splits/`.
    pub splits: Splits,
}

/// Renders `sequence` into `dir` (created if needed). `progress(done, total)` is called after
/// every frame.
pub fn write_sequence(sequence: &Sequence, dir: &Path, mut progress: impl FnMut(usize, usize)) -> Result<Written> {
    for folder in FRAME_FOLDERS.iter().chain(&["splits"]) {
        let d = dir.join(folder);
        std::fs::create_dir_all(&d).map_err(io(&d))?;
    }
    let config = sequence.config();
    let k = sequence.intrinsics();
    let meta = Metadata {
        format_version: FORMAT_VERSION,
        generator: format!("allday-synth {}", env!("CARGO_PKG_VERSION")),
        condition: config.condition.to_string(),
        seed: config.seed,
        frames: config.frames,
        frame_rate: config.frame_rate,
        intrinsics: Intrinsics { fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy, width: k.width, height: k.height },
        config,
    };
    let meta_path = dir.join("sequence.toml");
    let text = toml::to_string(&meta).map_err(|e| SynthError::file(&meta_path, e))?;
    std::fs::write(&meta_path, text).map_err(io(&meta_path))?;

    let total = config.frames;
    let mut poses = String::from("# timestamp_us, then world-from-camera 3x4 row-major (r00 r01 r02 tx r10 ... tz)\n");
    let mut frames_csv = String::from("index,timestamp_us,speed_mps,exposure,exposure_time_s,gain\n");
    for frame in sequence.frames() {
        write_frame(dir, &frame)?;
        let m = frame.world_from_camera.to_homogeneous();
        let _ = write!(poses, "{}", frame.timestamp_us);
        for r in 0..3 {
            for c in 0..4 {
                let _ = write!(poses, " {:.9}", m[(r, c)]);
            }
        }
        poses.push('\n');
        let e = frame.exposure;
        let _ = writeln!(
            frames_csv,
            "{},{},{:.4},{:.6},{:.6},{:.4}",
            frame.index, frame.timestamp_us, frame.speed, e.value, e.time, e.gain
        );
        progress(frame.index + 1, total);
    }
    for (name, text) in [("poses.txt", &poses), ("frames.csv", &frames_csv)] {
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(io(&path))?;
    }
    let positions: Vec<Point3<f64>> =
        sequence.camera_poses().iter().map(|p| Point3::from(p.translation.vector)).collect();
    let splits = split(&positions, &config.split)?;
    let ts = sequence.timestamps_us();
    for (name, list) in [
        ("train_stride_1.txt", &splits.train_stride_1),
        ("train_stride_2.txt", &splits.train_stride_2),
        ("val.txt", &splits.val),
        ("test.txt", &splits.test),
    ] {
        let path = dir.join("splits").join(name);
        std::fs::write(&path, triplet_lines(list, &ts)).map_err(io(&path))?;
    }
    Ok(Written { dir: dir.to_path_buf(), frames: total, splits })
}
