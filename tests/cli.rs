//! The `allday` binary itself, run as a user runs it, on tiny data made here: a synthetic
//! street, a one-step checkpoint, then `predict` on JPEG and 16-bit PNG images in nested
//! folders, and the errors a first run meets.

use assert_cmd::Command;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn allday() -> Command {
    Command::cargo_bin("allday").unwrap()
}

fn stderr(output: &std::process::Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// A scratch folder with a one-step checkpoint trained by the binary (made once per run).
/// A static is never dropped, so it lives at a fixed place under cargo's scratch folder for
/// integration tests and is emptied when made: runs do not pile up copies of it.
fn fixture() -> &'static (PathBuf, PathBuf) {
    static FIXTURE: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cli-fixture");
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let street = root.join("data/street");
        let args = ["synth", "--condition", "day", "--frames", "24", "--width", "96", "--height", "64", "--seed", "3"];
        allday().args(args).arg("--out").arg(&street).assert().success();
        let config = root.join("tiny.toml");
        std::fs::write(
            &config,
            format!(
                "preset = \"baseline-cpu\"\n[data]\npath = {:?}\nwidth = 64\nheight = 64\nbatch_size = 2\n\
                 [run]\ndir = {:?}\nmax_steps = 1\ncheckpoint_every = 1\n",
                root.join("data"),
                root.join("run")
            ),
        )
        .unwrap();
        allday().arg("train").arg("--config").arg(&config).assert().success();
        let checkpoints = root.join("run/checkpoints");
        let checkpoint = std::fs::read_dir(&checkpoints)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.join("state.json").is_file())
            .expect("a checkpoint");
        (root, checkpoint)
    })
}

/// `allday predict --checkpoint <checkpoint> --out <out> <args...>`.
fn predict(out: &Path, args: &[&dyn AsRef<std::ffi::OsStr>]) -> std::process::Output {
    let mut command = allday();
    command.arg("predict").arg("--checkpoint").arg(&fixture().1).arg("--out").arg(out);
    for a in args {
        command.arg(a);
    }
    command.output().unwrap()
}

fn write_images(dir: &Path) {
    // KITTI's layout: <drive>/image_02/data/<frame>, the same frame name in two drives.
    let rgb = image::RgbImage::from_fn(80, 48, |x, y| image::Rgb([(x * 3) as u8, (y * 5) as u8, 90]));
    let a = dir.join("drive_a/image_02/data");
    std::fs::create_dir_all(&a).unwrap();
    rgb.save(a.join("0000000069.jpg")).unwrap();
    let deep = image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_fn(80, 48, |x, y| {
        image::Rgb([(x * 800) as u16, (y * 1300) as u16, 30000])
    });
    let b = dir.join("drive_b/image_02/data");
    std::fs::create_dir_all(&b).unwrap();
    deep.save(b.join("0000000069.png")).unwrap();
}

#[test]
fn predict_reads_jpeg_and_16_bit_png_in_nested_folders_and_mirrors_their_paths() {
    let root = &fixture().0;
    let input = root.join("kitti");
    write_images(&input);
    let out = root.join("depth");
    let output = predict(&out, &[&input]);
    assert!(output.status.success(), "{}", stderr(&output));
    for drive in ["drive_a", "drive_b"] {
        let base = out.join("kitti").join(drive).join("image_02/data/0000000069");
        let (shape, depth) = allday::geometry::npy::read_npy(&base.with_extension("npy")).unwrap();
        assert_eq!(shape, vec![48, 80], "{drive}");
        assert!(depth.iter().all(|d| d.is_finite() && *d > 0.0), "{drive}");
        assert!(base.with_file_name("0000000069_depth.png").is_file(), "{drive}");
    }
    assert!(stderr(&output).contains("wrote depth for 2 images"), "{}", stderr(&output));
}

#[test]
fn predict_refuses_colliding_names_empty_folders_and_unknown_choices() {
    let root = &fixture().0;
    let input = root.join("collide");
    write_images(&input);
    let out = root.join("collide-out");
    // Two files of the same name given directly: an error naming both, nothing written.
    let a = input.join("drive_a/image_02/data/0000000069.jpg");
    let b = input.join("drive_b/image_02/data/0000000069.png");
    let output = predict(&out, &[&a, &b]);
    assert!(!output.status.success());
    assert!(
        stderr(&output).contains("both write") && stderr(&output).contains("0000000069.jpg"),
        "{}",
        stderr(&output)
    );
    assert!(!out.exists(), "outputs were written before the collision was found");
    // A folder without images: an error, not "wrote depth for 0 images".
    let empty = root.join("empty/nested");
    std::fs::create_dir_all(&empty).unwrap();
    let output = predict(&out, &[&root.join("empty")]);
    assert!(!output.status.success());
    assert!(stderr(&output).contains("no PNG or JPEG"), "{}", stderr(&output));
    // A value outside a choice: clap names the choices.
    let output = predict(&out, &[&"--fit", &"stretch", &a]);
    assert!(!output.status.success());
    assert!(stderr(&output).contains("resize") && stderr(&output).contains("pad"), "{}", stderr(&output));
}

#[test]
fn help_lists_the_choices() {
    let help = |args: &[&str]| {
        String::from_utf8(allday().args(args).arg("--help").output().unwrap().stdout).unwrap().to_lowercase()
    };
    let eval = help(&["eval"]);
    assert!(eval.contains("test") && eval.contains("val") && eval.contains("possible values"), "{eval}");
    let train = help(&["train"]);
    assert!(train.contains("nit-dn-cpu") && train.contains("quickstart"), "{train}");
    let gt = help(&["robotcar", "ground-truth"]);
    assert!(gt.contains("rtk") && gt.contains("sdk"), "{gt}");
    let prepare = help(&["robotcar", "prepare"]);
    assert!(prepare.contains("edge-aware") && prepare.contains("bilinear"), "{prepare}");
    let output = allday().args(["eval", "--checkpoint", "x", "--split", "train"]).output().unwrap();
    assert!(!output.status.success() && stderr(&output).contains("possible values"), "{}", stderr(&output));
}

#[test]
fn train_takes_overrides_and_starts_from_a_checkpoint() {
    let (root, checkpoint) = fixture();
    let config = root.join("tiny.toml");
    let scratch = tempfile::Builder::new().prefix("allday-cli-init-").tempdir().unwrap();
    let run = scratch.path().join("run");
    let output = allday()
        .arg("train")
        .arg("--config")
        .arg(&config)
        .arg("--set")
        .arg(format!("run.dir={}", run.display()))
        .arg("--set")
        .arg(format!("model.init={}", checkpoint.display()))
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let written = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(written.contains(&format!("init = {:?}", checkpoint.display().to_string())), "{written}");
    let output =
        allday().arg("train").arg("--config").arg(&config).args(["--set", "optim.learning_rat=1"]).output().unwrap();
    assert!(!output.status.success());
    assert!(stderr(&output).contains("learning_rat"), "{}", stderr(&output));
}

#[test]
fn eval_scores_a_folder_dataset_with_its_own_depth() {
    let (root, _) = fixture();
    // The fixture's street as a user's folder dataset: images/, depth/ (.npy), intrinsics.
    let seq = root.join("folder/drive");
    for sub in ["images", "depth"] {
        std::fs::create_dir_all(seq.join(sub)).unwrap();
    }
    let street = root.join("data/street");
    for entry in std::fs::read_dir(street.join("rgb")).unwrap() {
        let path = entry.unwrap().path();
        let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
        std::fs::copy(&path, seq.join("images").join(format!("{stem}.png"))).unwrap();
        std::fs::copy(street.join("depth").join(format!("{stem}.npy")), seq.join("depth").join(format!("{stem}.npy")))
            .unwrap();
    }
    let k = allday::synth::robotcar_intrinsics(96, 64).unwrap();
    std::fs::write(
        seq.join("intrinsics.toml"),
        format!("fx = {}\nfy = {}\ncx = {}\ncy = {}\nwidth = 96\nheight = 64\n", k.fx, k.fy, k.cx, k.cy),
    )
    .unwrap();
    let scratch = tempfile::Builder::new().prefix("allday-cli-folder-").tempdir().unwrap();
    let run = scratch.path().join("run");
    let output = allday()
        .arg("train")
        .arg("--config")
        .arg(root.join("tiny.toml"))
        .args(["--set", "data.source=folder"])
        .arg("--set")
        .arg(format!("data.path={}", root.join("folder").display()))
        .arg("--set")
        .arg(format!("run.dir={}", run.display()))
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let checkpoint = std::fs::read_dir(run.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.join("state.json").is_file())
        .unwrap();
    let out = root.join("folder-eval.md");
    let output = allday()
        .arg("eval")
        .arg("--checkpoint")
        .arg(&checkpoint)
        .args(["--split", "val"])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let report = std::fs::read_to_string(&out).unwrap();
    assert!(report.contains("**folder**") && report.contains("constant depth"), "{report}");
    // The layout prior comes from the training frames' depth files.
    assert!(report.contains("layout prior"), "{report}");

    // Another method's maps, here the truth itself of the three validation centres (the
    // last tenth of the 22 triplets: frames 20-22), scored without a checkpoint.
    let mut depth_files: Vec<PathBuf> =
        std::fs::read_dir(seq.join("depth")).unwrap().map(|e| e.unwrap().path()).collect();
    depth_files.sort();
    let maps = root.join("maps");
    std::fs::create_dir_all(&maps).unwrap();
    for (i, f) in depth_files[20..23].iter().enumerate() {
        std::fs::copy(f, maps.join(format!("{i}.npy"))).unwrap();
    }
    let scored = root.join("maps-eval.md");
    let eval = |maps: &Path, kind: &str| {
        allday()
            .arg("eval")
            .arg("--predictions")
            .arg(maps)
            .args(["--kind", kind, "--split", "val"])
            .arg("--data")
            .arg(root.join("folder"))
            .args(["--set", "data.source=folder", "--set", "data.width=64", "--set", "data.height=64"])
            .arg("--out")
            .arg(&scored)
            .output()
            .unwrap()
    };
    let output = eval(&maps, "depth");
    assert!(output.status.success(), "{}", stderr(&output));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scored.with_extension("json")).unwrap()).unwrap();
    let abs_rel = |key: &str| json[key]["folder"]["depth"]["tau=50 m, tau'=100 m"]["abs_rel"].as_f64().unwrap();
    assert!(abs_rel("model") < 0.05 && abs_rel("constant_depth") > 0.2, "{json}");
    // One map too few: an error naming the counts.
    std::fs::remove_file(maps.join("2.npy")).unwrap();
    let output = eval(&maps, "disparity");
    assert!(!output.status.success());
    assert!(stderr(&output).contains("2 maps for the split's 3 samples"), "{}", stderr(&output));
}

/// A CPU-only build asked for a GPU says what is missing, for every command that runs a
/// network, before it reads or writes anything; an unknown device is refused by name.
#[cfg(not(feature = "cuda"))]
#[test]
fn a_cpu_build_refuses_cuda_devices_clearly() {
    let scratch = tempfile::Builder::new().prefix("allday-cli-device-").tempdir().unwrap();
    let root = scratch.path();
    let run_dir = root.join("run");
    let cases: [Vec<&dyn AsRef<std::ffi::OsStr>>; 5] = [
        vec![&"train", &"--preset", &"quickstart", &"--device", &"cuda", &"--dir", &run_dir],
        vec![&"train", &"--preset", &"quickstart", &"--set", &"run.device=cuda:1", &"--dir", &run_dir],
        vec![&"eval", &"--device", &"cuda:0", &"--checkpoint", &root],
        vec![&"predict", &"--device", &"cuda", &"--checkpoint", &root, &"--out", &run_dir, &root],
        vec![&"quickstart", &"--device", &"cuda", &"--dir", &run_dir],
    ];
    for args in cases {
        let output = allday().args(&args).output().unwrap();
        let err = stderr(&output);
        assert!(!output.status.success());
        assert!(err.contains("this build has no CUDA support") && err.contains("--features cuda"), "{err}");
        assert!(!run_dir.exists(), "{} was created", run_dir.display());
    }
    let output = allday().args(["eval", "--device", "gpu", "--checkpoint", "x"]).output().unwrap();
    assert!(!output.status.success());
    assert!(stderr(&output).contains("`gpu` is not a device"), "{}", stderr(&output));
}

#[test]
fn quickstart_refuses_a_capture_scale_out_of_range_before_writing() {
    let scratch = tempfile::Builder::new().prefix("allday-cli-quickstart-").tempdir().unwrap();
    let dir = scratch.path().join("qs");
    for scale in ["0", "5"] {
        let output = allday().args(["quickstart", "--capture-scale", scale, "--dir"]).arg(&dir).output().unwrap();
        let err = stderr(&output);
        assert!(!output.status.success());
        assert!(err.contains("capture_scale") && err.contains(&format!("got {scale}")), "{err}");
        assert!(!dir.exists(), "{} was created", dir.display());
    }
}
