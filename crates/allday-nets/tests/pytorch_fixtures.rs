//! The networks against PyTorch Monodepth2 with parameters filled by the fixtures' rule:
//! encoder features, disparities (eval and train mode), bn1's running statistics and the
//! pose outputs within 1e-4, each on the fused CPU kernels and on the composed references;
//! parameter names, shapes and counts; checkpoint round trips.

use allday_layers::LayersError;
use allday_nets::{DepthNet, NetsError, Params, PoseNet, ResnetDepth};
use allday_testkit::{assert_close, crate_fixture};
use candle_core::{DType, Device, Tensor};
use std::collections::BTreeMap;

const TOL: f64 = 1e-4;
const DEV: Device = Device::Cpu;

fn fx(name: &str) -> Tensor {
    crate_fixture(env!("CARGO_MANIFEST_DIR"), name).unwrap()
}

fn fixture_text(name: &str) -> String {
    std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)).unwrap()
}

/// The fixtures' deterministic fill rule (fixtures/nets/README.md), applied by name.
fn fill(params: &Params) {
    allday_testkit::fill_by_fixture_rule(&params.named(), str::to_string).unwrap();
}

/// `name -> shape` from a `keys_*.txt` list, without the keys the networks do not build.
fn keys(file: &str) -> BTreeMap<String, Vec<usize>> {
    fixture_text(file)
        .lines()
        .filter_map(|l| {
            let (k, s) = l.split_once(' ')?;
            if k.ends_with("num_batches_tracked") || k.starts_with("encoder.fc.") {
                return None;
            }
            Some((k.to_string(), s.split('x').map(|d| d.parse().unwrap()).collect()))
        })
        .collect()
}

fn names_and_shapes(p: &Params) -> BTreeMap<String, Vec<usize>> {
    p.named().into_iter().map(|(k, v)| (k, v.dims().to_vec())).collect()
}

fn manifest_count(key: &str) -> usize {
    let text = fixture_text("params.json");
    let at = text.find(&format!("\"{key}\":")).unwrap() + key.len() + 3;
    text[at..].split([',', '\n', '}']).next().unwrap().trim().parse().unwrap()
}

/// Runs `check` on the fused CPU kernels and again on the composed references.
fn both_paths(check: impl Fn(&str)) {
    check("fused");
    allday_ops::KernelPolicy::composed().scope(|| check("composed"));
}

fn filled_depth_net() -> DepthNet {
    let net = DepthNet::new(ResnetDepth::R18, &DEV, 0).unwrap();
    fill(net.params());
    net
}

/// The checkpoint error inside `e` (a test failure for any other error).
fn checkpoint_error(e: NetsError) -> LayersError {
    match e {
        NetsError::Checkpoint(e) => *e,
        other => panic!("expected a checkpoint error, got {other:?}"),
    }
}

#[test]
fn depth_net_names_shapes_and_counts_are_monodepth2s() {
    let net = DepthNet::new(ResnetDepth::R18, &DEV, 0).unwrap();
    let mut want = keys("keys_encoder.txt");
    want.extend(keys("keys_depth.txt"));
    assert_eq!(names_and_shapes(net.params()), want);
    // The manifest counts include the encoder's unused fc (512 x 1000 + 1000).
    let expect = manifest_count("params_depth_encoder") - 513_000 + manifest_count("params_depth_decoder");
    assert_eq!(net.params().num_parameters(), expect);
    let pose = PoseNet::new(ResnetDepth::R18, &DEV, 0).unwrap();
    let mut want = keys("keys_pose_encoder.txt");
    want.extend(keys("keys_pose.txt"));
    assert_eq!(names_and_shapes(pose.params()), want);
    let expect = manifest_count("params_pose_encoder") - 513_000 + manifest_count("params_pose_decoder");
    assert_eq!(pose.params().num_parameters(), expect);
}

#[test]
fn depth_net_matches_pytorch_in_eval_mode() {
    both_paths(|path| {
        let net = filled_depth_net();
        let x = fx("depth_input");
        let feats = net.encoder().forward(&x, false).unwrap();
        for (i, f) in feats.iter().enumerate() {
            assert_close(f, &fx(&format!("eval_feature_{i}")), TOL, &format!("{path}: feature {i}")).unwrap();
        }
        let disps = net.forward(&x, false).unwrap();
        for (s, d) in disps.iter().enumerate() {
            assert_close(d, &fx(&format!("eval_disp_{s}")), TOL, &format!("{path}: eval disp {s}")).unwrap();
        }
    });
}

/// Train mode (batch statistics), scales 0-2 and bn1's running statistics. The fixtures
/// were computed by PyTorch in float32, and with the fill rule the train-mode scale-3
/// disparity is ill-conditioned (batch norm over 16 samples per channel in layer4 with a
/// tiny variance): PyTorch's own float64 result differs from its float32 fixture there
/// by 6.0e-4 (4.7e-5 at scale 2, ~1e-6 at scales 0-1), our float64 result shows the same
/// deviations to four digits, and any float32 evaluation order moves it by as much. So
/// scale 3 in train mode is not compared with the fixture (see docs/nets.md); the
/// batch-norm semantics are checked on well-conditioned data in `train_mode_batch_norm`.
#[test]
fn depth_net_matches_pytorch_in_train_mode() {
    both_paths(|path| {
        let net = filled_depth_net();
        let x = fx("depth_input");
        let disps = net.forward(&x, true).unwrap();
        for (s, d) in disps.iter().enumerate().take(3) {
            assert_close(d, &fx(&format!("train_disp_{s}")), TOL, &format!("{path}: train disp {s}")).unwrap();
        }
        let bn1 = net.encoder().bn1();
        assert_close(bn1.running_mean(), &fx("train_bn1_running_mean"), TOL, &format!("{path}: bn1 running mean"))
            .unwrap();
        assert_close(bn1.running_var(), &fx("train_bn1_running_var"), TOL, &format!("{path}: bn1 running var"))
            .unwrap();
    });
}

/// Batch norm in training mode normalises with the biased batch variance and updates
/// the running statistics with momentum 0.1 and the unbiased variance (PyTorch's rule).
#[test]
fn train_mode_batch_norm() {
    both_paths(|path| {
        use allday_nets::layers::Norm;
        let (params, b) = Params::new(&DEV, DType::F64);
        let norm = Norm::new(&b.pp("bn"), 2).unwrap();
        params.initialise(0).unwrap();
        params.set("bn.weight", &Tensor::new(&[2.0f64, 0.5], &DEV).unwrap()).unwrap();
        params.set("bn.bias", &Tensor::new(&[0.1f64, -0.3], &DEV).unwrap()).unwrap();
        // [B=2, C=2, 1, 3]: channel 0 holds 1..6, channel 1 holds 2, 4, .., 12.
        let x = Tensor::new(&[[[[1f64, 2., 3.]], [[2., 4., 6.]]], [[[4., 5., 6.]], [[8., 10., 12.]]]], &DEV).unwrap();
        let y = norm.forward(&x, true).unwrap();
        let (m0, v0): (f64, f64) = (3.5, 17.5 / 6.0); // mean and biased variance of 1..6
        let expect0: Vec<f64> =
            [1., 2., 3., 4., 5., 6.].iter().map(|v| 2.0 * (v - m0) / (v0 + 1e-5).sqrt() + 0.1).collect();
        let got0: Vec<f64> = y.narrow(1, 0, 1).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        for (g, e) in got0.iter().zip(&expect0) {
            assert!((g - e).abs() < 1e-9, "{path}: {got0:?} vs {expect0:?}");
        }
        let rm: Vec<f64> = norm.running_mean().to_vec1().unwrap();
        let rv: Vec<f64> = norm.running_var().to_vec1().unwrap();
        assert!((rm[0] - 0.1 * m0).abs() < 1e-12 && (rm[1] - 0.1 * 7.0).abs() < 1e-12, "{rm:?}");
        // Unbiased: 17.5 / 5 for channel 0, 70 / 5 for channel 1.
        assert!((rv[0] - (0.9 + 0.1 * 3.5)).abs() < 1e-12 && (rv[1] - (0.9 + 0.1 * 14.0)).abs() < 1e-12, "{rv:?}");
    });
}

#[test]
fn pose_net_matches_pytorch() {
    both_paths(|path| {
        let net = PoseNet::new(ResnetDepth::R18, &DEV, 0).unwrap();
        fill(net.params());
        let (a, b) = (fx("depth_input"), fx("pose_input_b"));
        let (aa, t) = net.forward_pair(&Tensor::cat(&[&a, &b], 1).unwrap(), false).unwrap();
        assert_close(&aa, &fx("eval_axisangle"), TOL, &format!("{path}: axisangle")).unwrap();
        assert_close(&t, &fx("eval_translation"), TOL, &format!("{path}: translation")).unwrap();
        let (aa0, t0) = net.forward(&a, &b, false).unwrap();
        assert_eq!(aa0.dims(), &[2, 1, 3]);
        assert_close(&aa0, &fx("eval_axisangle").narrow(1, 0, 1).unwrap().reshape((2, 1, 3)).unwrap(), TOL, "slot 0")
            .unwrap();
        assert_close(
            &t0,
            &fx("eval_translation").narrow(1, 0, 1).unwrap().reshape((2, 1, 3)).unwrap(),
            TOL,
            "slot 0 t",
        )
        .unwrap();
    });
}

/// The path `name` in a scratch folder that lives as long as the returned guard.
fn scratch_file(name: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let scratch = tempfile::Builder::new().prefix("allday-nets-test-").tempdir().unwrap();
    let path = scratch.path().join(name);
    (scratch, path)
}

/// Writes `tensors` as a safetensors file (what a converted `.pth` looks like).
fn write(path: &std::path::Path, tensors: &BTreeMap<String, Tensor>) {
    let map: std::collections::HashMap<String, Tensor> = tensors.clone().into_iter().collect();
    candle_core::safetensors::save(&map, path).unwrap();
}

fn tensors_of(p: &Params) -> BTreeMap<String, Tensor> {
    p.named().into_iter().map(|(k, v)| (k, v.as_tensor().copy().unwrap())).collect()
}

#[test]
fn monodepth2_checkpoints_load_and_bad_ones_are_named() {
    let net = filled_depth_net();
    let mut file = tensors_of(net.params());
    // What Monodepth2's files carry besides the weights: ignored.
    file.insert("height".into(), Tensor::new(&[192i64], &DEV).unwrap());
    file.insert("encoder.fc.weight".into(), Tensor::zeros((1000, 512), DType::F32, &DEV).unwrap());
    file.insert("encoder.bn1.num_batches_tracked".into(), Tensor::new(&[0i64], &DEV).unwrap());
    let (_scratch, path) = scratch_file("depth.safetensors");
    write(&path, &file);
    let loaded = DepthNet::load_monodepth2(&path, &DEV).unwrap();
    let x = fx("depth_input");
    assert_close(&loaded.forward(&x, false).unwrap()[0], &fx("eval_disp_0"), TOL, "loaded").unwrap();

    let mut missing = file.clone();
    missing.remove("decoder.7.conv.conv.weight");
    write(&path, &missing);
    match checkpoint_error(DepthNet::load_monodepth2(&path, &DEV).unwrap_err()) {
        LayersError::CheckpointMismatch { path: named, missing, misshaped } => {
            assert_eq!(
                (named, missing, misshaped),
                (path.clone(), vec!["decoder.7.conv.conv.weight".to_string()], vec![])
            );
        }
        other => panic!("expected a checkpoint mismatch, got {other:?}"),
    }

    let mut bad = file.clone();
    bad.insert("encoder.layer2.0.bn1.running_var".into(), Tensor::zeros(64, DType::F32, &DEV).unwrap());
    write(&path, &bad);
    match checkpoint_error(DepthNet::load_monodepth2(&path, &DEV).unwrap_err()) {
        LayersError::CheckpointMismatch { missing, misshaped, .. } => {
            assert!(missing.is_empty(), "{missing:?}");
            assert_eq!(misshaped, ["encoder.layer2.0.bn1.running_var (file [64], network [128])"]);
        }
        other => panic!("expected a checkpoint mismatch, got {other:?}"),
    }

    std::fs::write(&path, b"not a safetensors file").unwrap();
    match checkpoint_error(DepthNet::load_monodepth2(&path, &DEV).unwrap_err()) {
        e @ LayersError::CheckpointRead { .. } => {
            assert!(std::error::Error::source(&e).is_some(), "the reader's error is kept as the source");
            assert!(e.to_string().contains("depth.safetensors"), "{e}");
        }
        other => panic!("expected an unreadable checkpoint, got {other:?}"),
    }

    // Our own checkpoints round-trip.
    let (_scratch, own) = scratch_file("own.safetensors");
    net.params().save(&own).unwrap();
    let again = DepthNet::new(ResnetDepth::R18, &DEV, 5).unwrap();
    again.params().load(&own).unwrap();
    assert_close(&again.forward(&x, false).unwrap()[3], &fx("eval_disp_3"), TOL, "own round trip").unwrap();
}

#[test]
fn torchvision_weights_initialise_encoders_with_conv1_repeated() {
    let net = filled_depth_net();
    // A torchvision-named file: the encoder's tensors without the prefix, plus fc.
    let mut file: BTreeMap<String, Tensor> = tensors_of(net.params())
        .into_iter()
        .filter_map(|(k, v)| k.strip_prefix("encoder.").map(|k| (k.to_string(), v)))
        .collect();
    file.insert("fc.weight".into(), Tensor::zeros((1000, 512), DType::F32, &DEV).unwrap());
    let (_scratch, path) = scratch_file("resnet18.safetensors");
    write(&path, &file);
    let fresh = DepthNet::new(ResnetDepth::R18, &DEV, 9).unwrap();
    fresh.load_torchvision_encoder(&path).unwrap();
    let x = fx("depth_input");
    let feats = fresh.encoder().forward(&x, false).unwrap();
    assert_close(&feats[4], &fx("eval_feature_4"), TOL, "torchvision encoder").unwrap();

    let pose = PoseNet::new(ResnetDepth::R18, &DEV, 3).unwrap();
    pose.load_torchvision_encoder(&path).unwrap();
    let w = pose.params().named().into_iter().find(|(k, _)| k == "encoder.conv1.weight").unwrap().1;
    let w1 = file["conv1.weight"].clone();
    let expect = (Tensor::cat(&[&w1, &w1], 1).unwrap() / 2.0).unwrap();
    assert_close(w.as_tensor(), &expect, 1e-7, "conv1 repeated / 2").unwrap();
}
