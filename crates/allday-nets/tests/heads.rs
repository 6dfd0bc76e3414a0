//! The MotionNet's heads start as exact no-ops and learn: gradients reach their
//! zero-initialised last layers at step 0 and every head parameter after one step. Bad
//! input is a named error.

use allday_lighting::LightingModel;
use allday_nets::{DepthNet, MotionNet, MotionNetConfig, PoseNet, ResnetDepth};
use allday_ops::RandomTensors;
use allday_ops::SeededRng;
use allday_testkit::{assert_close, values};
use candle_core::{DType, Device, Tensor, Var};

const DEV: Device = Device::Cpu;

fn images(seed: u64, b: usize, h: usize, w: usize) -> (Tensor, Tensor) {
    let mut rng = SeededRng::new(seed);
    let t = rng.uniform((b, 3, h, w), 0.0, 1.0, DType::F32, &DEV).unwrap();
    let s = rng.uniform((b, 3, h, w), 0.0, 1.0, DType::F32, &DEV).unwrap();
    (t, s)
}

#[test]
fn untrained_heads_are_exact_no_ops() {
    let net = MotionNet::new(MotionNetConfig::default(), &DEV, 3).unwrap();
    let (t, s) = images(1, 2, 64, 96);
    let out = net.forward(&t, &s, false).unwrap();
    let flows = out.flow.unwrap();
    assert_eq!(flows.len(), 4);
    for (k, f) in flows.iter().enumerate() {
        assert_eq!(f.dims(), &[2, 2, 64 >> k, 96 >> k]);
        assert!(values(f).unwrap().iter().all(|v| *v == 0.0), "flow at scale {k} is not zero");
    }
    let light = out.lighting.unwrap();
    assert_eq!(light.contrast.dims(), &[2, 1, 64, 96]);
    assert_close(&light.apply(&s).unwrap(), &s, 0.0, "identity lighting").unwrap();
    // Pose is small but not degenerate.
    assert_eq!(out.axisangle.dims(), &[2, 1, 3]);
    assert!(values(&out.translation).unwrap().iter().all(|v| v.is_finite()));
}

#[test]
fn both_direction_heads_start_as_no_ops_on_both_grids_and_are_off_by_default() {
    let net = MotionNet::new(
        MotionNetConfig { flow_both_directions: true, lighting_both_directions: true, ..Default::default() },
        &DEV,
        3,
    )
    .unwrap();
    let (t, s) = images(1, 2, 64, 96);
    let out = net.forward(&t, &s, false).unwrap();
    let reverse = out.reverse.expect("maps on the second frame's grid");
    for flows in [out.flow.unwrap(), reverse.flow.unwrap()] {
        for (k, f) in flows.iter().enumerate() {
            assert_eq!(f.dims(), &[2, 2, 64 >> k, 96 >> k]);
            assert!(values(f).unwrap().iter().all(|v| *v == 0.0), "flow at scale {k} is not zero");
        }
    }
    for light in [out.lighting.unwrap(), reverse.lighting.unwrap()] {
        assert_close(&light.apply(&t).unwrap(), &t, 0.0, "identity lighting").unwrap();
    }
    let single = MotionNet::new(MotionNetConfig::default(), &DEV, 3).unwrap();
    assert!(single.forward(&t, &s, false).unwrap().reverse.is_none());
}

#[test]
fn a_lighting_head_with_skips_reads_every_level_and_starts_as_the_identity() {
    let cfg = |lighting_skips| MotionNetConfig { residual_flow: false, lighting_skips, ..Default::default() };
    let (deepest, skips) = (MotionNet::new(cfg(false), &DEV, 4).unwrap(), MotionNet::new(cfg(true), &DEV, 4).unwrap());
    // Skips add the encoder levels' channels to the second block of levels 1..4.
    assert!(skips.params().num_parameters() > deepest.params().num_parameters());
    let (t, s) = images(6, 1, 64, 64);
    let light = skips.forward(&t, &s, false).unwrap().lighting.unwrap();
    assert_close(&light.apply(&s).unwrap(), &s, 0.0, "identity lighting").unwrap();
}

/// A loss that uses every output of the MotionNet.
fn loss(net: &MotionNet, t: &Tensor, s: &Tensor, w: &[Tensor]) -> Tensor {
    let out = net.forward(t, s, true).unwrap();
    let mut total = ((&out.axisangle.sqr().unwrap().sum_all().unwrap()
        + out.translation.sqr().unwrap().sum_all().unwrap())
    .unwrap()
        * 10.0)
        .unwrap();
    for (f, wf) in out.flow.unwrap().iter().zip(w) {
        total = (total + (f * wf).unwrap().sum_all().unwrap()).unwrap();
    }
    let lit = out.lighting.unwrap().apply(s).unwrap();
    total = (total + ((lit - t).unwrap().abs().unwrap().mean_all().unwrap())).unwrap();
    total
}

#[test]
fn gradients_reach_every_head_parameter_after_one_step() {
    let net = MotionNet::new(MotionNetConfig::default(), &DEV, 5).unwrap();
    let (t, s) = images(2, 1, 64, 64);
    let mut rng = SeededRng::new(7);
    let w: Vec<Tensor> =
        (0..4).map(|k| rng.uniform((1, 2, 64 >> k, 64 >> k), -1.0, 1.0, DType::F32, &DEV).unwrap()).collect();
    let named = net.params().named();
    let head = |k: &str| (k.starts_with("flow.") || k.starts_with("lighting.")) && !k.contains("running_");
    let grad_max = |g: &candle_core::backprop::GradStore, v: &Var| {
        g.get(v.as_tensor()).map(|g| g.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap()).unwrap_or(0.0)
    };

    let g0 = loss(&net, &t, &s, &w).backward().unwrap();
    for (k, v) in &named {
        let m = grad_max(&g0, v);
        let last = k.starts_with("flow.out.") || k.starts_with("lighting.out.");
        if last {
            assert!(m > 0.0, "step 0: no gradient reaches the zero-initialised {k}");
        } else if head(k) {
            // Behind a zero layer: no gradient yet.
            assert_eq!(m, 0.0, "step 0: {k} already has a gradient");
        }
    }
    // One SGD step on everything that has a gradient.
    for (_, v) in &named {
        if let Some(g) = g0.get(v.as_tensor()) {
            v.set(&(v.as_tensor() - (g * 0.05).unwrap()).unwrap()).unwrap();
        }
    }
    let g1 = loss(&net, &t, &s, &w).backward().unwrap();
    for (k, v) in named.iter().filter(|(k, _)| head(k)) {
        assert!(grad_max(&g1, v) > 0.0, "step 1: {k} gets no gradient");
    }
    // The heads now act.
    let out = net.forward(&t, &s, false).unwrap();
    assert!(values(&out.flow.unwrap()[0]).unwrap().iter().any(|v| *v != 0.0));
}

#[test]
fn heads_are_switchable() {
    let cfg = MotionNetConfig { residual_flow: false, lighting: Some(LightingModel::ScaleOnly), ..Default::default() };
    let net = MotionNet::new(cfg, &DEV, 0).unwrap();
    assert!(net.params().named().iter().all(|(k, _)| !k.starts_with("flow.")));
    let (t, s) = images(3, 1, 64, 64);
    let out = net.forward(&t, &s, false).unwrap();
    assert!(out.flow.is_none());
    let light = out.lighting.unwrap();
    assert!(light.brightness.is_none());
    let none = MotionNet::new(MotionNetConfig { residual_flow: false, lighting: None, ..Default::default() }, &DEV, 0)
        .unwrap();
    let o = none.forward(&t, &s, false).unwrap();
    assert!(o.flow.is_none() && o.lighting.is_none());
}

#[test]
fn resnet50_builds_with_torchvisions_size() {
    let net = DepthNet::new(ResnetDepth::R50, &DEV, 0).unwrap();
    // torchvision's resnet50 has 25,557,032 parameters, 2,049,000 of them in fc.
    let encoder: usize = net
        .params()
        .named()
        .iter()
        .filter(|(k, _)| k.starts_with("encoder.") && !k.contains("running_"))
        .map(|(_, v)| v.elem_count())
        .sum();
    assert_eq!(encoder, 25_557_032 - 2_049_000);
    let (t, _) = images(4, 1, 64, 64);
    let disps = net.forward(&t, false).unwrap();
    assert_eq!(disps[0].dims(), &[1, 1, 64, 64]);
    assert_eq!(disps[3].dims(), &[1, 1, 8, 8]);
}

#[test]
fn same_seed_same_network() {
    let a = DepthNet::new(ResnetDepth::R18, &DEV, 11).unwrap();
    let b = DepthNet::new(ResnetDepth::R18, &DEV, 11).unwrap();
    let c = DepthNet::new(ResnetDepth::R18, &DEV, 12).unwrap();
    let (t, _) = images(5, 1, 64, 64);
    let (da, db, dc) = (a.forward(&t, false).unwrap(), b.forward(&t, false).unwrap(), c.forward(&t, false).unwrap());
    assert_close(&da[0], &db[0], 0.0, "same seed").unwrap();
    assert!(assert_close(&da[0], &dc[0], 1e-6, "other seed").is_err());
}

#[test]
fn bad_input_is_a_named_error() {
    let net = DepthNet::new(ResnetDepth::R18, &DEV, 0).unwrap();
    let e = net.forward(&Tensor::zeros((1, 4, 64, 64), DType::F32, &DEV).unwrap(), false).unwrap_err().to_string();
    assert!(e.contains("`image`") && e.contains("[B,3,H,W]"), "{e}");
    let e = net.forward(&Tensor::zeros((1, 3, 60, 64), DType::F32, &DEV).unwrap(), false).unwrap_err().to_string();
    assert!(e.contains("`image`") && e.contains("multiples of 32"), "{e}");
    let e = net.forward(&Tensor::zeros((1, 3, 32, 64), DType::F32, &DEV).unwrap(), false).unwrap_err().to_string();
    assert!(e.contains("`image`") && e.contains("at least 64x64"), "{e}");
    let e = net.forward(&Tensor::zeros((1, 3, 64, 64), DType::U8, &DEV).unwrap(), false).unwrap_err().to_string();
    assert!(e.contains("`image`") && e.contains("dtype"), "{e}");
    let pose = PoseNet::new(ResnetDepth::R18, &DEV, 0).unwrap();
    let a = Tensor::zeros((1, 3, 64, 64), DType::F32, &DEV).unwrap();
    let e = pose.forward(&a, &Tensor::zeros((2, 3, 64, 64), DType::F32, &DEV).unwrap(), false).unwrap_err().to_string();
    assert!(e.contains("`later`"), "{e}");
    let motion = MotionNet::new(MotionNetConfig::default(), &DEV, 0).unwrap();
    let e =
        motion.forward(&a, &Tensor::zeros((1, 3, 64, 96), DType::F32, &DEV).unwrap(), false).unwrap_err().to_string();
    assert!(e.contains("`source`"), "{e}");
    let e = DepthNet::load_monodepth2("/nonexistent/depth.safetensors", &DEV).unwrap_err().to_string();
    assert!(e.contains("depth.safetensors"), "{e}");
}

#[test]
fn disparity_maps_to_the_depth_range() {
    let disp = Tensor::new(&[0f32, 0.5, 1.0], &DEV).unwrap();
    let d = values(&allday_nets::disp_to_depth(&disp, 0.1, 100.0).unwrap()).unwrap();
    // 1 / (1/100 + (10 - 1/100) * disp)
    let expect = [100.0, 1.0 / (0.01 + 9.99 * 0.5), 0.1];
    for (g, e) in d.iter().zip(expect) {
        assert!((g - e).abs() < 1e-5 * e, "{d:?}");
    }
    assert!(allday_nets::disp_to_depth(&disp, 1.0, 0.5).unwrap_err().to_string().contains("min_depth"));
}
