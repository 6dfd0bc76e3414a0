//! The RobotCar path of the trainer without the dataset: a synthetic drive written in the
//! RobotCar layout, prepared, given LiDAR ground truth, opened as `data.source = "robotcar"`
//! and evaluated with the paper's protocols.

use allday::config::{Config, DataSource};
use allday::data::{Dataset, RobotcarDataset};
use allday::evaluate::{Predictor, evaluate_dataset};
use allday::robotcar::prepare::{PrepareConfig, prepare};
use allday::robotcar::{Camera, Demosaic, GroundTruthConfig, Lut, PoseFile, Traversal};
use allday::session::{Split, open_dataset};
use allday::synth::{Sequence, SynthConfig};
use allday::workflow::robotcar::{synthetic_layout, write_ground_truth};

#[test]
fn prepared_robotcar_data_trains_and_evaluates() {
    let scratch = tempfile::Builder::new().prefix("allday-robotcar-pipeline-").tempdir().unwrap();
    let root = scratch.path().to_path_buf();
    let mut synth = SynthConfig { width: 320, height: 240, frames: 40, seed: 4, ..Default::default() };
    synth.motion_blur.enabled = false;
    let seq = Sequence::new(&synth).unwrap();
    let (layout, model) = synthetic_layout(&seq).unwrap();
    let drive = root.join("2014-01-02-03-04-05");
    layout.write(&drive).unwrap();
    let traversal = Traversal::open(&drive).unwrap();

    // With gps/ins.csv present the split rebuild uses it, as the authors did.
    let splits_report = allday::workflow::robotcar::rebuild(&traversal, 1, None).unwrap();
    assert!(splits_report.source.contains("ins.csv"), "{}", splits_report.source);
    assert!(splits_report.triplets.0 + splits_report.triplets.1 + splits_report.triplets.2 > 0);
    assert!(splits_report.overlap.is_none()); // not one of the paper's traversals

    let prepared = root.join("prepared");
    let config = PrepareConfig {
        camera: Camera::StereoLeft,
        width: 128,
        height: 64,
        crop_bottom: 0.2,
        demosaic: Demosaic::EdgeAware,
    };
    let lut = Lut::identity(320, 240).unwrap();
    let report = prepare(&traversal, &lut, &model, &config, None, &prepared, &|_| {}).unwrap();
    assert_eq!(report.written, 40);

    let frames: Vec<i64> =
        traversal.camera_timestamps(Camera::StereoLeft).unwrap().iter().map(|e| e.timestamp).collect();
    let test = [frames[4], frames[8], frames[12]];
    let gt = write_ground_truth(
        &traversal,
        Camera::StereoLeft,
        &model,
        (320, 240),
        &test,
        PoseFile::Vo,
        GroundTruthConfig::default(),
        &config,
        Some(&prepared),
        &prepared.join("ground_truth"),
        |_, _| {},
    )
    .unwrap();
    assert_eq!((gt.frames, gt.empty_frames), (3, 0));
    assert!(gt.mean_valid_pixels > 100.0, "{}", gt.mean_valid_pixels);
    assert!(prepared.join("ground_truth/overlay").join(format!("{}.png", test[0])).is_file());
    assert!(prepared.join("ground_truth/depth_full").join(format!("{}.npy", test[0])).is_file());

    // The trainer's own split lists (the paper's ship only for the paper's traversals).
    let splits = prepared.join("splits");
    std::fs::create_dir_all(&splits).unwrap();
    let triplets = |r: std::ops::Range<usize>| -> String {
        r.map(|i| format!("{} {} {}\n", frames[i - 1], frames[i], frames[i + 1])).collect()
    };
    std::fs::write(splits.join("train.txt"), triplets(20..38)).unwrap();
    std::fs::write(splits.join("val.txt"), triplets(16..19)).unwrap();
    std::fs::write(splits.join("test.txt"), test.iter().map(|t| format!("{t}\n")).collect::<String>()).unwrap();

    let mut c = Config::preset("quickstart").unwrap();
    c.data.source = DataSource::Robotcar;
    c.data.path = prepared.clone();
    c.data.width = 128;
    c.data.height = 64;
    let train = open_dataset(&c, Split::Train).unwrap();
    assert_eq!(train.len(), 18);
    let sample = train.sample(0).unwrap();
    assert_eq!((sample.frames[0].width, sample.frames[0].height), (128, 64));
    assert_eq!(sample.timestamp_us as i64, frames[20]);
    assert!((sample.intrinsics.fx - report.intrinsics.fx).abs() < 1e-9);

    let offsets = allday::session::offsets(&c);
    let test_set = RobotcarDataset::open(&prepared, Split::Test, 1, &offsets, 128, 64).unwrap();
    assert_eq!(test_set.len(), 3);
    let truth = test_set.depth_truth(0).unwrap().unwrap();
    assert_eq!(truth.len(), 128 * 64);
    let eval =
        evaluate_dataset(Predictor::ConstantDepth, &c, &test_set, "robotcar", &candle_core::Device::Cpu).unwrap();
    let result = &eval["robotcar"];
    assert_eq!(result.samples, 3);
    // A constant depth is far from a street's depth: Abs Rel well above zero.
    let abs_rel = result.depth["tau=50 m, tau'=100 m"].abs_rel;
    assert!(abs_rel > 0.1 && abs_rel.is_finite(), "{abs_rel}");

    // Day and night side by side (the paper's "Ours (d&n)"): two prepared traversals under
    // one data.path, each with its own camera, weighed evenly for training, scored apart.
    let both = root.join("both");
    for part in ["day", "night"] {
        copy_dir(&prepared, &both.join(part));
    }
    let night_toml = both.join("night/prepare.toml");
    let mut settings: toml::Table = std::fs::read_to_string(&night_toml).unwrap().parse().unwrap();
    let fx = settings["fx"].as_float().unwrap();
    settings.insert("fx".into(), toml::Value::Float(fx * 1.5));
    std::fs::write(&night_toml, toml::to_string(&settings).unwrap()).unwrap();
    std::fs::write(both.join("night/splits/train.txt"), triplets(20..29)).unwrap();
    c.data.path = both.clone();
    let mixed = open_dataset(&c, Split::Train).unwrap();
    assert_eq!(mixed.len(), 36, "18 day triplets, and 9 night ones cycled to 18");
    let (day, night) = (mixed.sample(0).unwrap(), mixed.sample(1).unwrap());
    assert_eq!((mixed.condition(0), mixed.condition(1)), (Some("day"), Some("night")));
    assert!((night.intrinsics.fx / day.intrinsics.fx - 1.5).abs() < 1e-9);
    let mixed_test = open_dataset(&c, Split::Test).unwrap();
    assert_eq!(mixed_test.len(), 6, "no test sample twice");
    let eval =
        evaluate_dataset(Predictor::ConstantDepth, &c, mixed_test.as_ref(), "robotcar", &candle_core::Device::Cpu)
            .unwrap();
    assert_eq!(eval.keys().map(String::as_str).collect::<Vec<_>>(), ["day", "night"]);
    assert_eq!((eval["day"].samples, eval["night"].samples), (3, 3));
    assert_eq!(eval["night"].depth["tau=50 m, tau'=100 m"].abs_rel, abs_rel);

    // A split whose frames were never prepared is an error that says so.
    std::fs::write(splits.join("val.txt"), "1 2 3\n").unwrap();
    let e = RobotcarDataset::open(&prepared, Split::Val, 1, &offsets, 128, 64).unwrap_err().to_string();
    assert!(e.contains("no Val sample has all its frames prepared"), "{e}");
}

fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        let dest = to.join(path.file_name().unwrap());
        if path.is_dir() { copy_dir(&path, &dest) } else { std::fs::copy(&path, &dest).map(|_| ()).unwrap() }
    }
}
