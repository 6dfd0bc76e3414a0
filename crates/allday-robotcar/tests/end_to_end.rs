//! End to end without the dataset: a synthetic drive from `allday-synth`, written in the
//! RobotCar layout by this crate, read back, prepared, and given LiDAR ground truth, which
//! must agree with the renderer's exact depth where the LiDAR lands.

use allday_robotcar::calibration::{Camera, CameraModel};
use allday_robotcar::ground_truth::ground_truth;
use allday_robotcar::lidar::{GroundTruthConfig, LidarAccumulator, LmsScan, PoseSource};
use allday_robotcar::prepare::{PrepareConfig, Progress, prepare, prepared_path};
use allday_robotcar::write::{RecordedFrame, RecordingLayout};
use allday_robotcar::{Demosaic, Lut, PoseMode, Traversal};
use allday_synth::{Sequence, SynthConfig};
use nalgebra::Matrix4;

fn synth_config() -> SynthConfig {
    let mut c = SynthConfig { width: 320, height: 240, frames: 40, seed: 3, ..Default::default() };
    c.traffic.oncoming_per_km = 0.0;
    c.traffic.ahead = 0;
    c.traffic.parked_fraction = 0.0;
    c.motion_blur.enabled = false;
    c
}

/// The synthetic recording in this crate's neutral layout.
fn layout(seq: &Sequence) -> RecordingLayout {
    let rec = seq.record().unwrap();
    let frames = rec
        .frames
        .iter()
        .map(|f| RecordedFrame {
            timestamp: f.timestamp_us as i64,
            world_from_vehicle: f.world_from_camera * rec.camera_from_vehicle,
            rgb: f.image.data.iter().flat_map(|p| p.map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)).collect(),
        })
        .collect();
    RecordingLayout {
        camera: Camera::StereoLeft,
        width: rec.intrinsics.width,
        height: rec.intrinsics.height,
        frames,
        gps: rec.gps.iter().map(|g| (g.timestamp_us as i64, g.position)).collect(),
        ins: rec.vehicle_poses.iter().map(|p| (p.timestamp_us as i64, p.world_from_vehicle)).collect(),
        scans: rec
            .lidar
            .iter()
            .map(|s| (s.timestamp_us as i64, LmsScan { points: s.points.clone(), reflectance: s.reflectance.clone() }))
            .collect(),
        utm_origin: [5735000.0, 620000.0, 60.0],
    }
}

/// The synthetic camera as a RobotCar camera model (stereo/left's axes, synthetic intrinsics).
fn model(seq: &Sequence) -> CameraModel {
    let k = seq.intrinsics();
    CameraModel {
        name: "synthetic".into(),
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        ..CameraModel::for_camera(Camera::StereoLeft)
    }
}

#[test]
fn a_synthetic_drive_round_trips_through_the_robotcar_layout() {
    let config = synth_config();
    let seq = Sequence::new(&config).unwrap();
    let dir = tempfile::Builder::new().prefix("allday-robotcar-e2e-").tempdir().unwrap();
    let root = dir.path().join("2014-01-01-00-00-00");
    layout(&seq).write(&root).unwrap();

    let traversal = Traversal::open(&root).unwrap();
    let frames = traversal.camera_timestamps(Camera::StereoLeft).unwrap();
    assert_eq!(frames.len(), config.frames);
    let vo = traversal.vo().unwrap();
    assert!(vo.gaps().is_empty());
    assert_eq!(traversal.gps().unwrap().len(), seq.record().unwrap().gps.len());

    // Preparation: 320x240 -> crop to 192 rows -> 160x96.
    let lut = Lut::identity(config.width, config.height).unwrap();
    let prep = PrepareConfig {
        camera: Camera::StereoLeft,
        width: 160,
        height: 96,
        crop_bottom: 0.2,
        demosaic: Demosaic::EdgeAware,
    };
    let out = dir.path().join("prepared");
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let progress = |_: Progress| {
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    };
    let report = prepare(&traversal, &lut, &model(&seq), &prep, None, &out, &progress).unwrap();
    assert_eq!((report.written, report.kept, report.missing.len()), (config.frames, 0, 0));
    assert_eq!(calls.load(std::sync::atomic::Ordering::Relaxed), config.frames);
    let k = seq.intrinsics();
    let expected = k.cropped(0, 0, 320, 192).unwrap().resized(160, 96).unwrap();
    assert!((report.intrinsics.fx - expected.fx).abs() < 1e-9 && (report.intrinsics.cy - expected.cy).abs() < 1e-9);
    // Idempotent: a second run keeps everything.
    let again = prepare(&traversal, &lut, &model(&seq), &prep, None, &out, &|_| {}).unwrap();
    assert_eq!((again.written, again.kept), (0, config.frames));
    // Other settings into the same folder are refused.
    let other = PrepareConfig { width: 80, height: 48, ..prep };
    assert!(prepare(&traversal, &lut, &model(&seq), &other, None, &out, &|_| {}).is_err());

    // The prepared image is the rendered one, demosaiced, cropped and downsampled.
    let first = seq.frames().next().unwrap();
    let img = image::open(prepared_path(&out, Camera::StereoLeft, frames[0].timestamp)).unwrap().into_rgb8();
    assert_eq!((img.width(), img.height()), (160, 96));
    let mut err = 0.0;
    for y in 0..96usize {
        for x in 0..160usize {
            for c in 0..3 {
                let mut truth = 0.0;
                for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    truth += first.rgb.at(2 * x + dx, 2 * y + dy)[c] as f64 * 255.0 / 4.0;
                }
                err += (img.get_pixel(x as u32, y as u32)[c] as f64 - truth).abs();
            }
        }
    }
    let mean_err = err / (160.0 * 96.0 * 3.0);
    assert!(mean_err < 4.0, "mean absolute difference {mean_err} of 255");

    // LiDAR ground truth at the first frames agrees with the renderer's depth, with VO poses
    // and with INS poses (which go through the INS extrinsics on both sides).
    let truth: Vec<_> = seq.frames().take(4).collect();
    let wanted: Vec<i64> = truth.iter().map(|f| f.timestamp_us as i64).collect();
    let identity = Matrix4::identity();
    let ins = traversal.ins().unwrap().expect("the writer wrote gps/ins.csv");
    assert_eq!(ins.samples.len(), seq.record().unwrap().vehicle_poses.len());
    for poses in [PoseSource::Vo(vo), PoseSource::Ins(ins)] {
        let scans = traversal.lidar_timestamps("lms_front").unwrap();
        let accumulator =
            LidarAccumulator::with_model(&model(&seq), &identity, scans, poses, GroundTruthConfig::default()).unwrap();
        let full = report.full_intrinsics;
        let mut relative = Vec::new();
        let mut checked = 0;
        ground_truth(&traversal, &accumulator, &wanted, &report.intrinsics, &full, |gt| {
            let frame = truth.iter().find(|f| f.timestamp_us as i64 == gt.timestamp).unwrap();
            assert_eq!(gt.stats.scans_missing, 0);
            assert!(gt.network.valid_pixels() > 200, "{} pixels with LiDAR", gt.network.valid_pixels());
            for y in 0..full.height {
                for x in 0..full.width {
                    let d = gt.full.data[y * full.width + x];
                    let exact = frame.depth.at(x, y);
                    if d > 0.0 && exact > 0.0 {
                        relative.push(((d - exact) / exact).abs());
                    }
                }
            }
            checked += 1;
            Ok(())
        })
        .unwrap();
        assert_eq!(checked, 4);
        relative.sort_by(f32::total_cmp);
        let median = relative[relative.len() / 2];
        assert!(relative.len() > 1000, "{} pixels compared", relative.len());
        assert!(median < 0.01, "median relative error {median} over {} pixels", relative.len());
        eprintln!("median |gt - exact| / exact = {median:.5} over {} pixels", relative.len());
    }
    let full = report.full_intrinsics;

    // The SDK recipe runs on the same recording (hold + off-by-one: worse, but still close).
    let sdk = LidarAccumulator::with_model(
        &model(&seq),
        &identity,
        traversal.lidar_timestamps("lms_front").unwrap(),
        PoseSource::Vo(traversal.vo().unwrap()),
        GroundTruthConfig { mode: PoseMode::SdkCompat, ..GroundTruthConfig::sdk_compat() },
    )
    .unwrap();
    ground_truth(&traversal, &sdk, &wanted[..1], &report.intrinsics, &full, |gt| {
        assert!(gt.network.valid_pixels() > 200);
        Ok(())
    })
    .unwrap();
}
