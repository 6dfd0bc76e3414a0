//! KITTI raw end to end through the `allday` binary, on a KITTI-layout copy of a synthetic
//! street written here (no download): `kitti ground-truth` projects its Velodyne as
//! Monodepth2's export does, `train` reads the raw layout through split lists, `eval`
//! scores with KITTI's protocol, and bad input is refused with the file named.

use allday_kitti::{Camera, RectifiedCamera, SplitEntry, velodyne_bytes, write_calibration};
use assert_cmd::Command;
use nalgebra::{Matrix3x4, Matrix4};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const DRIVE: &str = "2011_01_01/2011_01_01_drive_0001_sync";
/// The scanner sits this far behind the camera (KITTI's is about 0.27 m).
const VELO_BEHIND_M: f64 = 0.27;
const FRAMES: u32 = 24;
const W: usize = 96;
const H: usize = 64;

fn allday() -> Command {
    Command::cargo_bin("allday").unwrap()
}

fn stderr(output: &std::process::Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

struct Fixture {
    root: PathBuf,
    /// KITTI raw root.
    raw: PathBuf,
    /// Split lists (Monodepth2's layout).
    splits: PathBuf,
    /// The synthetic street it was made from.
    street: PathBuf,
}

fn npy(path: &Path) -> Vec<f32> {
    let (shape, data) = allday::geometry::npy::read_npy(path).unwrap();
    assert_eq!(shape, [H, W], "{}", path.display());
    data
}

fn write_list(path: &Path, frames: &[u32]) {
    let lines: Vec<String> =
        frames.iter().map(|&f| SplitEntry { folder: DRIVE.into(), frame: f, camera: Camera::Left }.to_line()).collect();
    std::fs::write(path, lines.join("\n") + "\n").unwrap();
}

/// The street in KITTI raw's layout: images as image_02, each pixel's true depth as one
/// Velodyne point, the street's camera as P_rect_02.
fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        // A static is never dropped: a fixed place under cargo's scratch folder for
        // integration tests, emptied here, so that runs do not pile up copies.
        let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("kitti-fixture");
        let _ = std::fs::remove_dir_all(&root);
        let street = root.join("street");
        let frames = FRAMES.to_string();
        let args =
            ["synth", "--condition", "day", "--frames", &frames, "--width", "96", "--height", "64", "--seed", "5"];
        allday().args(args).arg("--out").arg(&street).assert().success();
        let k = allday::synth::robotcar_intrinsics(W, H).unwrap();
        let camera = RectifiedCamera {
            p_rect: Matrix3x4::new(k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0),
            r_rect_00: Matrix4::identity(),
            size: (W, H),
        };
        // Velodyne (x fwd, y left, z up) -> camera (x right, y down, z fwd), scanner behind.
        #[rustfmt::skip]
        let velo_to_cam = Matrix4::new(
            0.0, -1.0, 0.0, 0.0,
            0.0, 0.0, -1.0, 0.0,
            1.0, 0.0, 0.0, -VELO_BEHIND_M,
            0.0, 0.0, 0.0, 1.0,
        );
        let raw = root.join("raw");
        write_calibration(&raw.join("2011_01_01"), &camera, 0.54, &velo_to_cam).unwrap();
        let mut stamps: Vec<PathBuf> =
            std::fs::read_dir(street.join("rgb")).unwrap().map(|e| e.unwrap().path()).collect();
        stamps.sort();
        let (images, scans) = (raw.join(DRIVE).join("image_02/data"), raw.join(DRIVE).join("velodyne_points/data"));
        std::fs::create_dir_all(&images).unwrap();
        std::fs::create_dir_all(&scans).unwrap();
        for (i, rgb) in stamps.iter().enumerate() {
            std::fs::copy(rgb, images.join(format!("{i:010}.png"))).unwrap();
            let depth = npy(&street.join("depth").join(rgb.file_stem().unwrap()).with_extension("npy"));
            let mut points = Vec::new();
            for (p, &z) in depth.iter().enumerate() {
                if !(z.is_finite() && z > 0.0) {
                    continue;
                }
                let (u, v, z) = ((p % W) as f64, (p / W) as f64, z as f64);
                let (x_cam, y_cam) = ((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z);
                points.push([(z + VELO_BEHIND_M) as f32, -x_cam as f32, -y_cam as f32, 0.5]);
            }
            std::fs::write(scans.join(format!("{i:010}.bin")), velodyne_bytes(&points)).unwrap();
        }
        let splits = root.join("splits");
        std::fs::create_dir_all(&splits).unwrap();
        write_list(&splits.join("train_files.txt"), &(1..16).collect::<Vec<_>>());
        write_list(&splits.join("val_files.txt"), &[17, 18]);
        // Frame 0 has no previous frame: a test sample uses its target in its place.
        write_list(&splits.join("test_files.txt"), &[0, 19, 20, 21, 22]);
        let output = allday()
            .args(["kitti", "ground-truth", "--data"])
            .arg(&raw)
            .arg("--split")
            .arg(splits.join("test_files.txt"))
            .output()
            .unwrap();
        assert!(output.status.success(), "{}", stderr(&output));
        Fixture { root, raw, splits, street }
    })
}

#[test]
fn ground_truth_is_the_velodyne_forward_distance_one_pixel_up_and_left() {
    let f = fixture();
    let mut stamps: Vec<PathBuf> =
        std::fs::read_dir(f.street.join("rgb")).unwrap().map(|e| e.unwrap().path()).collect();
    stamps.sort();
    let truth = npy(&f.street.join("depth").join(stamps[19].file_stem().unwrap()).with_extension("npy"));
    let exported = npy(&f.splits.join("ground_truth").join(DRIVE).join("image_02/0000000019.npy"));
    let (mut checked, mut filled) = (0, 0);
    for r in 1..H {
        for c in 1..W {
            let z = truth[r * W + c];
            if z.is_finite() && z > 0.0 {
                // Monodepth2 keeps the Velodyne x (the camera depth plus the scanner's
                // offset) and shifts the rounded projection by -1 (the devkit's MATLAB origin).
                let got = exported[(r - 1) * W + (c - 1)];
                assert!((got - (z + VELO_BEHIND_M as f32)).abs() < 1e-3, "({r}, {c}): {got} vs {z}");
                checked += 1;
            }
        }
    }
    for i in 0..W {
        filled += (exported[(H - 1) * W + i] > 0.0) as usize;
    }
    assert!(checked > W * H / 2, "{checked} pixels");
    assert_eq!(filled, 0, "no point lands on the last row");
    assert_eq!(std::fs::read_to_string(f.splits.join("ground_truth/kind.txt")).unwrap().trim(), "velodyne");
    // The improved ground truth into the same folder: refused, the two never mix.
    let output = allday()
        .args(["kitti", "ground-truth", "--improved", "--data"])
        .arg(&f.raw)
        .arg("--split")
        .arg(f.splits.join("test_files.txt"))
        .output()
        .unwrap();
    assert!(!output.status.success());
    assert!(stderr(&output).contains("already holds the Eigen ground truth"), "{}", stderr(&output));
}

#[test]
fn kitti_trains_from_split_lists_and_evaluates_with_the_eigen_protocol() {
    let f = fixture();
    let scratch = tempfile::Builder::new().prefix("allday-kitti-run-").tempdir().unwrap();
    let run = scratch.path().join("run");
    let set = |k: &str, v: &dyn std::fmt::Display| format!("{k}={v}");
    let output = allday()
        .args(["train", "--preset", "baseline-cpu", "--max-steps", "2"])
        .args(["--set", "data.source=kitti", "--set", "data.width=64", "--set", "data.height=64"])
        .args(["--set", "data.batch_size=2", "--set", "run.checkpoint_every=2"])
        .arg("--set")
        .arg(set("data.path", &f.raw.display()))
        .arg("--set")
        .arg(set("data.split_dir", &f.splits.display()))
        .arg("--set")
        .arg(set("run.dir", &run.display()))
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    // The validation frames made a best checkpoint: weights and state, no optimiser (it is
    // never resumed), and it evaluates like a step checkpoint.
    let checkpoint = run.join("checkpoints/best");
    assert!(run.join("checkpoints/step-00000002/optimiser.safetensors").is_file());
    assert!(checkpoint.join("state.json").is_file() && !checkpoint.join("optimiser.safetensors").exists());
    let out = f.root.join("eval.md");
    let output = allday().arg("eval").arg("--checkpoint").arg(&checkpoint).arg("--out").arg(&out).output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let report = std::fs::read_to_string(&out).unwrap();
    assert!(report.contains("**kitti** (5 test frames), KITTI Eigen: Garg crop"), "{report}");
    assert!(report.contains("constant depth"), "{report}");

    // The street's own depth as another method's maps (at the images' size): near perfect
    // after median scaling (the export's one-pixel shift and scanner offset remain),
    // far better than constant depth.
    let mut stamps: Vec<PathBuf> =
        std::fs::read_dir(f.street.join("rgb")).unwrap().map(|e| e.unwrap().path()).collect();
    stamps.sort();
    let maps = f.root.join("maps");
    std::fs::create_dir_all(&maps).unwrap();
    for (i, frame) in [0usize, 19, 20, 21, 22].iter().enumerate() {
        let depth = f.street.join("depth").join(stamps[*frame].file_stem().unwrap()).with_extension("npy");
        let mut d = npy(&depth);
        d.iter_mut().filter(|v| !(v.is_finite() && **v > 0.0)).for_each(|v| *v = 100.0);
        allday::geometry::npy::write_npy(&maps.join(format!("{i}.npy")), &[H, W], &d).unwrap();
    }
    let scored = f.root.join("maps.md");
    let output = allday()
        .arg("eval")
        .arg("--predictions")
        .arg(&maps)
        .arg("--data")
        .arg(&f.raw)
        .args(["--set", "data.source=kitti", "--set", "data.width=64", "--set", "data.height=64"])
        .arg("--set")
        .arg(set("data.split_dir", &f.splits.display()))
        .arg("--out")
        .arg(&scored)
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scored.with_extension("json")).unwrap()).unwrap();
    let abs_rel = |key: &str| {
        json[key]["kitti"]["depth"]["KITTI Eigen: Garg crop, 1e-3 < d < 80 m, disparity upsampled"]["abs_rel"]
            .as_f64()
            .unwrap()
    };
    assert!(abs_rel("model") < 0.1 && abs_rel("constant_depth") > 0.2, "{json}");
}

#[test]
fn bad_kitti_input_names_the_file_or_key() {
    let f = fixture();
    // No split folder.
    let output = allday()
        .args(["train", "--preset", "baseline-cpu", "--max-steps", "1", "--set", "data.source=kitti"])
        .arg("--set")
        .arg(format!("data.path={}", f.raw.display()))
        .arg("--set")
        .arg(format!("run.dir={}", f.root.join("run-bad").display()))
        .output()
        .unwrap();
    assert!(!output.status.success());
    assert!(stderr(&output).contains("data.split_dir"), "{}", stderr(&output));
    // A training frame without its next frame.
    let bad = f.root.join("bad-splits");
    std::fs::create_dir_all(&bad).unwrap();
    write_list(&bad.join("train_files.txt"), &[5, FRAMES - 1]);
    let output = allday()
        .args(["train", "--preset", "baseline-cpu", "--max-steps", "1", "--set", "data.source=kitti"])
        .arg("--set")
        .arg(format!("data.path={}", f.raw.display()))
        .arg("--set")
        .arg(format!("data.split_dir={}", bad.display()))
        .arg("--set")
        .arg(format!("run.dir={}", f.root.join("run-bad").display()))
        .output()
        .unwrap();
    assert!(!output.status.success());
    assert!(stderr(&output).contains(&format!("{:010}.png", FRAMES)), "{}", stderr(&output));
    // A truncated scan.
    let scans = f.root.join("raw-truncated");
    let drive = scans.join(DRIVE);
    std::fs::create_dir_all(drive.join("velodyne_points/data")).unwrap();
    for name in ["calib_cam_to_cam.txt", "calib_velo_to_cam.txt"] {
        std::fs::create_dir_all(scans.join("2011_01_01")).unwrap();
        std::fs::copy(f.raw.join("2011_01_01").join(name), scans.join("2011_01_01").join(name)).unwrap();
    }
    std::fs::write(drive.join("velodyne_points/data/0000000003.bin"), [0u8; 30]).unwrap();
    write_list(&bad.join("test_files.txt"), &[3]);
    let output = allday()
        .args(["kitti", "ground-truth", "--data"])
        .arg(&scans)
        .arg("--split")
        .arg(bad.join("test_files.txt"))
        .output()
        .unwrap();
    assert!(!output.status.success());
    assert!(stderr(&output).contains("0000000003.bin") && stderr(&output).contains("30 bytes"), "{}", stderr(&output));
}
