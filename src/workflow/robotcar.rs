//! The `allday robotcar` workflows on top of `allday-robotcar`: preparing a traversal,
//! writing its LiDAR ground truth, rebuilding the paper's splits and reporting VO quality.
//! Each returns its numbers and a Markdown report; the binary only adds progress bars.

use crate::{AlldayError, Result};
use allday_robotcar::calibration::{Camera, CameraModel};
use allday_robotcar::drift::vo_drift;
use allday_robotcar::ground_truth::{GroundTruthWriter, ground_truth};
use allday_robotcar::lidar::{GroundTruthConfig, LidarAccumulator};
use allday_robotcar::prepare::{PrepareConfig, prepared_intrinsics};
use allday_robotcar::splits::{FramePositions, GeographicRule, Overlap, overlap, paper_test_frames, rebuild_splits};
use allday_robotcar::{PoseFile, RobotcarError, Traversal};
use std::fmt::Write as _;
use std::path::Path;

/// Which frames to process.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FrameSelection {
    /// Every frame of the camera.
    All,
    /// The paper's test frames of this traversal (shipped split files).
    PaperTest,
    /// The frames listed in a file (`timestamp [chunk]` per line).
    File(std::path::PathBuf),
}

/// The selected frames of `traversal`, in time order.
pub fn select_frames(traversal: &Traversal, camera: Camera, selection: &FrameSelection) -> Result<Vec<i64>> {
    let all = traversal.camera_timestamps(camera)?;
    Ok(match selection {
        FrameSelection::All => all.iter().map(|e| e.timestamp).collect(),
        FrameSelection::PaperTest => paper_test_frames(&traversal.name())?.iter().map(|e| e.timestamp).collect(),
        FrameSelection::File(path) => {
            let text =
                std::fs::read_to_string(path).map_err(|e| RobotcarError::Io { path: path.clone(), source: e })?;
            let mut out = Vec::new();
            for (i, line) in text.lines().enumerate() {
                let Some(field) = line.split_whitespace().next() else { continue };
                let t: i64 = field.parse().map_err(|_| RobotcarError::Parse {
                    path: path.clone(),
                    line: i + 1,
                    reason: format!("`{field}` is not a timestamp"),
                })?;
                out.push(t);
            }
            out.sort_unstable();
            out
        }
    })
}

/// Summary of a ground-truth run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GroundTruthSummary {
    /// Frames written.
    pub frames: usize,
    /// Mean pixels with a return per frame, network resolution.
    pub mean_valid_pixels: f64,
    /// Frames with no return at all.
    pub empty_frames: usize,
    /// Scans left out for want of a corrected pose (VO gaps), summed over frames.
    pub unposed_scans: usize,
}

/// Writes LiDAR ground truth for `frames` into `out` (see `GroundTruthWriter`) for `camera`
/// with `model` (`CameraModel::for_camera` for the dataset) and raw images of `raw_size`;
/// `prepared` is a prepared folder whose images get overlays.
#[allow(clippy::too_many_arguments)]
pub fn write_ground_truth(
    traversal: &Traversal,
    camera: Camera,
    model: &CameraModel,
    raw_size: (usize, usize),
    frames: &[i64],
    poses: PoseFile,
    recipe: GroundTruthConfig,
    prepare: &PrepareConfig,
    prepared: Option<&Path>,
    out: &Path,
    mut progress: impl FnMut(usize, usize),
) -> Result<GroundTruthSummary> {
    let (full, network) = prepared_intrinsics(model, raw_size.0, raw_size.1, prepare)?;
    let e_cam = allday_robotcar::extrinsics(camera.extrinsics_name())?;
    let accumulator = LidarAccumulator::with_model(
        model,
        &e_cam,
        traversal.lidar_timestamps("lms_front")?,
        traversal.pose_source(poses)?,
        recipe,
    )?;
    let writer = GroundTruthWriter { out: out.to_path_buf(), images: prepared.map(|p| p.join(camera.directory())) };
    let mut summary = GroundTruthSummary::default();
    let mut valid = 0usize;
    ground_truth(traversal, &accumulator, frames, &network, &full, |gt| {
        writer.write(&gt)?;
        summary.frames += 1;
        let v = gt.network.valid_pixels();
        valid += v;
        summary.empty_frames += usize::from(v == 0);
        summary.unposed_scans += gt.stats.scans_unposed;
        progress(summary.frames, frames.len());
        Ok(())
    })?;
    summary.mean_valid_pixels = valid as f64 / summary.frames.max(1) as f64;
    Ok(summary)
}

/// Rebuilds a traversal's splits and compares its test list with the paper's.
#[derive(Clone, Debug, PartialEq)]
pub struct SplitReport {
    /// Positions used: "ins.csv" or "vo.csv + gps.csv".
    pub source: &'static str,
    /// Triplets per split (train, val, test) at stride 1.
    pub triplets: (usize, usize, usize),
    /// Test frames after the 2 m sub-sampling.
    pub test_frames: usize,
    /// Against the paper's test list, where the traversal is one of the paper's.
    pub overlap: Option<Overlap>,
    /// Markdown.
    pub markdown: String,
}

/// Rebuilds the splits of `traversal` (INS positions where `gps/ins.csv` exists, else VO +
/// GPS) and writes `<out>/<name>_{train,val,test}_stride_<stride>.txt` and `<name>_test.txt`.
pub fn rebuild(traversal: &Traversal, stride: usize, out: Option<&Path>) -> Result<SplitReport> {
    let frames: Vec<i64> = traversal.camera_timestamps(Camera::StereoLeft)?.iter().map(|e| e.timestamp).collect();
    let (positions, source) = match traversal.ins()? {
        Some(ins) => (FramePositions::from_ins_nearest(&frames, &ins)?, "gps/ins.csv (nearest sample)"),
        None => (
            FramePositions::from_vo_and_gps(&frames, &traversal.vo()?, &traversal.gps()?)?,
            "vo/vo.csv (travel) + gps/gps.csv (UTM)",
        ),
    };
    let splits = rebuild_splits(&frames, &positions, &GeographicRule::default(), stride, 0.5, 2.0)?;
    let name = traversal.name();
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).map_err(|e| RobotcarError::Io { path: dir.to_path_buf(), source: e })?;
        for (split, triplets) in [("train", &splits.train), ("val", &splits.val), ("test", &splits.test)] {
            let text: String = triplets.iter().map(|t| format!("{} {} {}\n", t[0], t[1], t[2])).collect();
            let path = dir.join(format!("{name}_{split}_stride_{stride}.txt"));
            std::fs::write(&path, text).map_err(|e| RobotcarError::Io { path, source: e })?;
        }
        let text: String = splits.test_frames.iter().map(|t| format!("{t}\n")).collect();
        let path = dir.join(format!("{name}_test.txt"));
        std::fs::write(&path, text).map_err(|e| RobotcarError::Io { path, source: e })?;
    }
    let overlap = paper_test_frames(&name).ok().map(|paper| {
        let paper: Vec<i64> = paper.iter().map(|e| e.timestamp).collect();
        overlap(&splits.test_frames, &paper, &frames)
    });
    let mut md = format!(
        "### Splits rebuilt for {name}\n\nPositions: {source}; keyframes 0.5 m apart, stride {stride}, test thinned to 2 m.\n\n"
    );
    md += "| split | triplets |\n|---|---|\n";
    let _ = writeln!(
        md,
        "| train | {} |\n| val | {} |\n| test | {} |\n| test frames (2 m) | {} |",
        splits.train.len(),
        splits.val.len(),
        splits.test.len(),
        splits.test_frames.len()
    );
    if let Some(o) = overlap {
        let _ = writeln!(
            md,
            "\nAgainst the paper's {} test frames: {} exact ({:.1} %), {} within one frame ({:.1} %); {} rebuilt.",
            o.reference,
            o.exact,
            100.0 * o.exact as f64 / o.reference as f64,
            o.within_one_frame,
            100.0 * o.within_one_frame as f64 / o.reference as f64,
            o.rebuilt
        );
    }
    Ok(SplitReport {
        source,
        triplets: (splits.train.len(), splits.val.len(), splits.test.len()),
        test_frames: splits.test_frames.len(),
        overlap,
        markdown: md,
    })
}

/// The VO gaps of a traversal and its drift against GPS, as Markdown; with `plot`, also
/// `<plot>.svg` / `.png`: the SDK-chained VO aligned to the GPS track, seen from above.
pub fn vo_report(traversal: &Traversal, plot: Option<&Path>) -> Result<String> {
    let vo = traversal.vo()?;
    let gaps = vo.gaps();
    let frames = traversal.camera_timestamps(Camera::StereoLeft)?;
    let sources: std::collections::HashSet<i64> = vo.rows.iter().map(|r| r.source).collect();
    let without_vo = frames.iter().filter(|f| !sources.contains(&f.timestamp)).count();
    let drift = vo_drift(&vo, &traversal.gps()?)?;
    let mut md = format!("### VO of {}\n\n", traversal.name());
    let longest = gaps.iter().map(|g| g.missing_us()).max().unwrap_or(0);
    let _ = writeln!(
        md,
        "{} rows, {} gaps (longest {:.3} s missing), {} gap-free segments; {} of {} stereo frames have no VO row.\n",
        vo.rows.len(),
        gaps.len(),
        longest as f64 * 1e-6,
        vo.trajectory().segments.len(),
        without_vo,
        frames.len()
    );
    md += "| track | length (m) | RMSE to GPS (m) | max (m) | end (m) | drift (end / length) |\n|---|---|---|---|---|---|\n";
    let mut row = |name: String, d: &allday_robotcar::drift::TrackDrift| {
        let _ = writeln!(
            md,
            "| {name} | {:.0} | {:.2} | {:.2} | {:.2} | {:.2} % |",
            d.length_m,
            d.rmse_m,
            d.max_m,
            d.end_m,
            100.0 * d.end_m / d.length_m
        );
    };
    row("whole file, chained as the SDK (gaps bridged)".into(), &drift.sdk_chain);
    let mut segments = drift.segments.clone();
    segments.sort_by(|a, b| b.length_m.total_cmp(&a.length_m));
    for (i, s) in segments.iter().take(5).enumerate() {
        row(format!("segment {} (longest first)", i + 1), s);
    }
    if let Some(d) = gaps.first() {
        let _ = writeln!(md, "\nFirst gap: line {}, {} µs missing.", d.line, d.missing_us());
    }
    if let Some(stem) = plot {
        allday_eval::plot::plot_trajectories(
            stem,
            &format!("{}: VO (SDK chain, aligned) vs GPS", traversal.name()),
            &[("GPS", &drift.gps_track), ("VO", &drift.sdk_chain_track)],
        )
        .map_err(|e| AlldayError::Invalid { arg: "plot", reason: e.to_string() })?;
    }
    Ok(md)
}

/// A synthetic drive from `allday-synth` as a recording in the RobotCar layout (stereo/left
/// GBRG mosaics, VO, GPS, INS at 50 Hz, `lms_front`), for trying the whole pipeline without the dataset;
/// with the camera model to prepare it with (synthetic intrinsics, stereo/left's axes; its
/// images are already undistorted, so the identity table applies).
pub fn synthetic_layout(
    seq: &allday_synth::Sequence,
) -> Result<(allday_robotcar::write::RecordingLayout, CameraModel)> {
    use allday_robotcar::write::{RecordedFrame, RecordingLayout};
    let rec = seq.record()?;
    let frames = rec
        .frames
        .iter()
        .map(|f| RecordedFrame {
            timestamp: f.timestamp_us as i64,
            world_from_vehicle: f.world_from_camera * rec.camera_from_vehicle,
            rgb: f.image.data.iter().flat_map(|p| p.map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)).collect(),
        })
        .collect();
    let scans = rec
        .lidar
        .iter()
        .map(|s| {
            (
                s.timestamp_us as i64,
                allday_robotcar::LmsScan { points: s.points.clone(), reflectance: s.reflectance.clone() },
            )
        })
        .collect();
    let k = rec.intrinsics;
    let model = CameraModel {
        name: "synthetic".into(),
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        ..CameraModel::for_camera(Camera::StereoLeft)
    };
    let layout = RecordingLayout {
        camera: Camera::StereoLeft,
        width: k.width,
        height: k.height,
        frames,
        gps: rec.gps.iter().map(|g| (g.timestamp_us as i64, g.position)).collect(),
        ins: rec.vehicle_poses.iter().map(|p| (p.timestamp_us as i64, p.world_from_vehicle)).collect(),
        scans,
        utm_origin: [5735000.0, 620000.0, 60.0],
    };
    Ok((layout, model))
}
