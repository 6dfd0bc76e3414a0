//! Preparation throughput (decode + demosaic + undistort + crop + resize of full 1280x960
//! Bayer PNGs) and LiDAR ground-truth frames per second, on a synthetic recording in the
//! RobotCar layout. `benches/python/robotcar_prepare.py` runs the same
//! steps with numpy, scipy and colour-demosaicing on the same folder.
//!
//! The recording is made on first use in `$ALLDAY_ROBOTCAR_BENCH_DIR` (default
//! `target/robotcar-bench`): a 20 s drive from `allday-synth` rendered at 320x240 and
//! upsampled to 1280x960, a barrel-distortion LUT, VO, GPS and 1000 `lms_front` scans.

use allday::robotcar::calibration::{Camera, CameraModel};
use allday::robotcar::ground_truth::ground_truth;
use allday::robotcar::image::BayerImage;
use allday::robotcar::lidar::{GroundTruthConfig, LidarAccumulator, PoseSource};
use allday::robotcar::prepare::{PrepareConfig, prepare, prepare_image, prepare_image_composed, prepared_intrinsics};
use allday::robotcar::{Lut, Traversal};
use allday::synth::{Sequence, SynthConfig};
use allday::workflow::robotcar::synthetic_layout;
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Matrix4;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Duration;

const W: usize = 1280;
const H: usize = 960;

fn bench_dir() -> PathBuf {
    std::env::var_os("ALLDAY_ROBOTCAR_BENCH_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target/robotcar-bench"))
}

fn sequence() -> Sequence {
    let mut c = SynthConfig { width: 320, height: 240, frames: 320, seed: 5, ..Default::default() };
    c.motion_blur.enabled = false;
    Sequence::new(&c).unwrap()
}

/// Barrel distortion about the centre: the LUT gives, per undistorted pixel, where to sample the raw image.
fn lut_bytes() -> Vec<u8> {
    let (cx, cy, r2max) = (639.5, 479.5, 639.5f64.powi(2) + 479.5f64.powi(2));
    let mut u = Vec::with_capacity(W * H);
    let mut v = Vec::with_capacity(W * H);
    for y in 0..H {
        for x in 0..W {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            let s = 1.0 - 0.08 * (dx * dx + dy * dy) / r2max;
            u.push(cx + dx * s);
            v.push(cy + dy * s);
        }
    }
    u.iter().chain(&v).flat_map(|f| f.to_le_bytes()).collect()
}

/// The synthetic drive upsampled 4x (nearest) to RobotCar's 1280x960, with its camera model.
fn make_recording(dir: &Path) {
    let (mut layout, small) = synthetic_layout(&sequence()).unwrap();
    let w0 = layout.width;
    for f in &mut layout.frames {
        let mut rgb = vec![0u8; 3 * W * H];
        for y in 0..H {
            for x in 0..W {
                let i = 3 * ((y / 4) * w0 + x / 4);
                rgb[3 * (y * W + x)..3 * (y * W + x) + 3].copy_from_slice(&f.rgb[i..i + 3]);
            }
        }
        f.rgb = rgb;
    }
    (layout.width, layout.height) = (W, H);
    layout.write(&dir.join("traversal")).unwrap();
    std::fs::write(dir.join("synthetic_distortion_lut.bin"), lut_bytes()).unwrap();
    let k = [4.0 * small.fx, 4.0 * small.fy, 4.0 * (small.cx + 0.5) - 0.5, 4.0 * (small.cy + 0.5) - 0.5];
    std::fs::write(dir.join("model.txt"), format!("{} {} {} {}\n", k[0], k[1], k[2], k[3])).unwrap();
}

fn setup() -> (Traversal, Lut, CameraModel, PathBuf) {
    let dir = bench_dir();
    if !dir.join("model.txt").exists() {
        std::fs::create_dir_all(&dir).unwrap();
        make_recording(&dir);
    }
    let (lut, _) = Lut::read(&dir.join("synthetic_distortion_lut.bin"), "synthetic", W, H).unwrap();
    let k: Vec<f64> = std::fs::read_to_string(dir.join("model.txt"))
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    let model = CameraModel {
        name: "synthetic".into(),
        fx: k[0],
        fy: k[1],
        cx: k[2],
        cy: k[3],
        ..CameraModel::for_camera(Camera::StereoLeft)
    };
    (Traversal::open(&dir.join("traversal")).unwrap(), lut, model, dir)
}

/// One image's preparation, fused or composed.
type Prepare = fn(&BayerImage, &Lut, &PrepareConfig) -> allday::robotcar::Result<Vec<u8>>;

fn bench(c: &mut Criterion) {
    // As the `allday` binary does (src/allocator.rs): freed buffers are reused, not unmapped.
    // SAFETY: before this process's own threads (criterion's, if any, do not touch the
    // environment).
    #[allow(unsafe_code)]
    unsafe {
        allday::threads::configure_cpu_process()
    };
    let (traversal, lut, model, dir) = setup();
    eprintln!("bench recording: {}", dir.display());
    let frames = traversal.camera_timestamps(Camera::StereoLeft).unwrap();
    let mut group = c.benchmark_group("robotcar");
    group.sample_size(20).measurement_time(Duration::from_secs(8));
    for (w, h) in [(640usize, 384usize), (320, 192)] {
        let config = PrepareConfig { width: w, height: h, ..Default::default() };
        for (name, path) in [("", prepare_image as Prepare), ("_composed", prepare_image_composed as Prepare)] {
            let mut i = 0;
            group.bench_function(format!("prepare_1280x960_to_{w}x{h}{name}"), |b| {
                b.iter(|| {
                    let file = traversal.image_path(Camera::StereoLeft, frames[i % frames.len()].timestamp);
                    i += 1;
                    let raw = BayerImage::read_png(&file).unwrap();
                    black_box(path(&raw, &lut, &config).unwrap())
                })
            });
        }
    }
    // The tool's throughput: `prepare` over 32 frames, in parallel, PNGs written (a fresh folder each time).
    let out = dir.join("prepared-bench");
    let config = PrepareConfig::default();
    let entries = &frames[..32];
    group.sample_size(10);
    group.bench_function("prepare_32_frames_parallel_to_640x384", |b| {
        b.iter(|| {
            let _ = std::fs::remove_dir_all(&out);
            black_box(prepare(&traversal, &lut, &model, &config, Some(entries), &out, &|_| {}).unwrap().written)
        })
    });
    // LiDAR ground truth: +/-10 s of scans, both resolutions, frames from the middle of the drive.
    let config = PrepareConfig::default();
    let (full, net) = prepared_intrinsics(&model, W, H, &config).unwrap();
    let scans = traversal.lidar_timestamps("lms_front").unwrap();
    let acc = LidarAccumulator::with_model(
        &model,
        &Matrix4::identity(),
        scans,
        PoseSource::Vo(traversal.vo().unwrap()),
        GroundTruthConfig::default(),
    )
    .unwrap();
    let test: Vec<i64> = frames[100..164].iter().map(|e| e.timestamp).collect();
    group.sample_size(10);
    group.bench_function("lidar_ground_truth_64_frames", |b| {
        b.iter(|| {
            let mut pixels = 0;
            ground_truth(&traversal, &acc, &test, &net, &full, |gt| {
                pixels += gt.network.valid_pixels();
                Ok(())
            })
            .unwrap();
            black_box(pixels)
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
