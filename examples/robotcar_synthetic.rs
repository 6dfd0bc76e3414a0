//! The RobotCar pipeline on a synthetic drive, without the dataset: the drive written in the
//! RobotCar layout, prepared, and given LiDAR ground truth under several recipes, each
//! compared with the renderer's exact depth. Writes `runs/robotcar-synth/` (overlays under
//! `ground_truth/overlay/`) and prints a Markdown table for docs/robotcar.md.
//!
//!     cargo run --release --example robotcar_synthetic

use allday::robotcar::ground_truth::{GroundTruthWriter, ground_truth};
use allday::robotcar::lidar::OcclusionFilter;
use allday::robotcar::prepare::{PrepareConfig, prepare};
use allday::robotcar::{Camera, GroundTruthConfig, LidarAccumulator, Lut, PixelRule, PoseMode, PoseSource, Traversal};
use allday::synth::{Sequence, SynthConfig};
use allday::workflow::robotcar::synthetic_layout;
use nalgebra::Matrix4;
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = Path::new("runs/robotcar-synth");
    let _ = std::fs::remove_dir_all(out);
    let mut synth = SynthConfig { width: 640, height: 480, frames: 160, seed: 7, ..Default::default() };
    synth.motion_blur.enabled = false;
    let seq = Sequence::new(&synth)?;
    let (layout, model) = synthetic_layout(&seq)?;
    let drive = out.join("2014-01-02-03-04-05");
    layout.write(&drive)?;
    let traversal = Traversal::open(&drive)?;
    let config = PrepareConfig { width: 320, height: 192, ..Default::default() };
    let report = prepare(&traversal, &Lut::identity(640, 480)?, &model, &config, None, &out.join("prepared"), &|_| {})?;
    let frames: Vec<i64> = traversal.camera_timestamps(Camera::StereoLeft)?.iter().map(|e| e.timestamp).collect();
    // Test frames in the first half, so that +10 s of scans lie ahead of each.
    let test: Vec<i64> = frames[8..72].iter().step_by(8).copied().collect();
    let truth: Vec<_> = seq.frames().take(72).collect();
    let recipes = [
        ("corrected, VO, +/-10 s (default)", GroundTruthConfig::default()),
        (
            "corrected, VO, +/-4 s (md4all)",
            GroundTruthConfig { before_us: 4_000_000, after_us: 4_000_000, ..Default::default() },
        ),
        ("corrected, VO, [t, t + 10 s] (dtd)", GroundTruthConfig { before_us: 0, ..Default::default() }),
        ("SDK: hold + off-by-one, SDK bounds, +/-10 s", GroundTruthConfig::sdk_compat()),
        (
            "SDK poses, corrected pixels",
            GroundTruthConfig { mode: PoseMode::SdkCompat, pixels: PixelRule::Corrected, ..Default::default() },
        ),
        (
            "default + occlusion filter (8 px, 10 %)",
            GroundTruthConfig { occlusion: Some(OcclusionFilter::default()), ..Default::default() },
        ),
    ];
    println!(
        "| recipe | pixels with LiDAR (320x192) | median abs rel error | 90th percentile | share > 5 % |\n|---|---|---|---|---|"
    );
    for (k, (name, recipe)) in recipes.iter().enumerate() {
        let acc = LidarAccumulator::with_model(
            &model,
            &Matrix4::identity(),
            traversal.lidar_timestamps("lms_front")?,
            PoseSource::Vo(traversal.vo()?),
            *recipe,
        )?;
        let writer = GroundTruthWriter {
            out: out.join("prepared/ground_truth"),
            images: Some(out.join("prepared/stereo/left")),
        };
        let (mut rel, mut pixels) = (Vec::new(), 0usize);
        let full = report.full_intrinsics;
        ground_truth(&traversal, &acc, &test, &report.intrinsics, &full, |gt| {
            if k == 0 {
                writer.write(&gt)?;
            }
            pixels += gt.network.valid_pixels();
            let frame = truth.iter().find(|f| f.timestamp_us as i64 == gt.timestamp).expect("rendered");
            if k == 0 && gt.timestamp == test[2] {
                // Where the ground truth disagrees with the renderer: red > 5 %, yellow 1-5 %, green < 1 %.
                let mut map: Vec<u8> = frame.rgb.data.iter().flat_map(|p| p.map(|v| (v * 80.0) as u8)).collect();
                for (i, &d) in gt.full.data.iter().enumerate() {
                    let exact = frame.depth.data[i];
                    if d > 0.0 && exact > 0.0 {
                        let r = ((d - exact) / exact).abs();
                        let c = if r > 0.05 {
                            [255, 0, 0]
                        } else if r > 0.01 {
                            [255, 220, 0]
                        } else {
                            [0, 200, 0]
                        };
                        map[3 * i..3 * i + 3].copy_from_slice(&c);
                    }
                }
                let (w, h) = (full.width as u32, full.height as u32);
                allday::robotcar::image::write_png(
                    &out.join("error_map.png"),
                    &map[..3 * (w * h) as usize],
                    full.width,
                    full.height,
                    image::ColorType::Rgb8,
                )?;
            }
            for (i, &d) in gt.full.data.iter().enumerate() {
                let exact = frame.depth.data[i];
                if d > 0.0 && exact > 0.0 {
                    rel.push(((d - exact) / exact).abs());
                }
            }
            Ok(())
        })?;
        rel.sort_by(f32::total_cmp);
        let q = |p: f64| rel[((rel.len() - 1) as f64 * p) as usize];
        let over = rel.iter().filter(|&&r| r > 0.05).count() as f64 / rel.len() as f64;
        println!(
            "| {name} | {:.0} | {:.2} % | {:.2} % | {:.1} % |",
            pixels as f64 / test.len() as f64,
            100.0 * q(0.5),
            100.0 * q(0.9),
            100.0 * over
        );
    }
    eprintln!("overlays in {}", out.join("prepared/ground_truth/overlay").display());
    Ok(())
}
