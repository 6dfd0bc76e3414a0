//! One Monodepth2 training step, composed end to end, against PyTorch (issue 22, learning
//! parity): the `baseline` preset with Monodepth2's settings (border padding, no in-bounds
//! mask, smoothness 1e-3) and its networks filled by the shared fixtures' rule computes the
//! loss, the depth, the pose and the gradients that `benches/pytorch/step_fixture.py`
//! computes with a re-written Monodepth2 on the same frames (tests/fixtures/monodepth2_step).
//! The components have their own fixtures; this one holds their composition — scales,
//! upsampling, the minimum over sources, smoothness normalisation, the pose convention.

use allday::config::Config;
use allday::geometry::Intrinsics;
use allday::method::{Batch, training_loss};
use allday::ops::{KernelPolicy, SeededRng};
use allday::train::Trainer;
use allday_geometry::IntrinsicsTensors;
use allday_testkit::{assert_close, fill_by_fixture_rule, fixture, max_relative_difference};
use candle_core::{Device, Tensor};
use std::path::PathBuf;

const B: usize = 2;
const H: usize = 64;
const W: usize = 128;

/// The fixture's closed-form frame `f` (-1, 0, 1) of batch item `b`, as step_fixture.py.
fn frame(f: i32, b: usize) -> Vec<f32> {
    let mut v = Vec::with_capacity(3 * H * W);
    let shift = 1.5 * f as f64 * (1 + b) as f64;
    for c in 0..3 {
        let c = c as f64;
        for y in 0..H {
            for x in 0..W {
                let (x, y) = (x as f64, y as f64);
                let s = 0.5
                    + 0.25 * (0.21 * (x + shift) + 0.7 * c).sin() * (0.17 * y + 0.3 * b as f64).cos()
                    + 0.15 * (0.013 * (x + shift) * (y + 3.0) + c + 0.2 * f as f64).sin();
                v.push(s as f32);
            }
        }
    }
    v
}

fn frames(f: i32) -> Tensor {
    let data: Vec<f32> = (0..B).flat_map(|b| frame(f, b)).collect();
    Tensor::from_vec(data, (B, 3, H, W), &Device::Cpu).unwrap()
}

fn fixture_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/monodepth2_step")
}

fn fx(name: &str) -> Tensor {
    fixture(fixture_dir(), name).unwrap()
}

/// A baseline trainer with Monodepth2's settings, its networks filled by the fixtures' rule.
fn filled_trainer(auto_masking: bool) -> (Config, Trainer) {
    let mut config = Config::preset("baseline").unwrap();
    (config.data.width, config.data.height, config.data.batch_size) = (W, H, B);
    config.loss.in_bounds_mask = false;
    config.loss.smoothness = 1e-3;
    config.repairs.auto_masking = auto_masking;
    let trainer = Trainer::new(&config, &Device::Cpu).unwrap();
    fill_by_fixture_rule(&trainer.depth.params().named(), str::to_string).unwrap();
    // MotionNet's pose decoder is Monodepth2's PoseDecoder under `pose.`.
    let pose_key = |name: &str| name.strip_prefix("pose.").unwrap_or(name).to_string();
    fill_by_fixture_rule(&trainer.motion.params().named(), pose_key).unwrap();
    (config, trainer)
}

/// Batch norm runs on its running statistics (the fixture's; step_fixture.py says why), on
/// the fused kernels and on the composed path a GPU runs.
fn check_step(variant: &str, auto_masking: bool, gradient_tolerance: f64) {
    for policy in [KernelPolicy::default(), KernelPolicy::composed()] {
        policy.scope(|| {
            let path = if policy.fused { "fused" } else { "composed" };
            let (config, trainer) = filled_trainer(auto_masking);
            let dev = Device::Cpu;
            let (prev, target, next) = (frames(-1), frames(0), frames(1));
            let (cx, cy) = (0.5 * W as f64, 0.5 * H as f64);
            let camera = Intrinsics::new(0.58 * W as f64, 1.92 * H as f64, cx, cy, W, H).unwrap();
            let (k, inv_k) = (camera.to_tensor(B, &dev).unwrap(), camera.inverse_to_tensor(B, &dev).unwrap());
            let sources = [prev, next.clone()];
            let batch = Batch::same_frames(&target, &sources, &[-1, 1], &k, &inv_k);

            let disp0 = trainer.depth.forward(&target, false).unwrap().remove(0);
            assert_close(&disp0, &fx("disp_0"), 1e-5, &format!("{path}: disparity, scale 0")).unwrap();
            let (axisangle, translation) = trainer.motion.pose(&target, &next, false).unwrap();
            let pose = Tensor::cat(&[axisangle.squeeze(1).unwrap(), translation.squeeze(1).unwrap()], 1).unwrap();
            let want = fx("pose_next");
            assert!(max_relative_difference(&pose, &want).unwrap() < 1e-4, "{path}: pose (t, t+1) {pose} vs {want}");

            let mut rng = SeededRng::new(0);
            let losses = training_loss(&trainer.depth, &trainer.motion, &batch, &config, &mut rng, false).unwrap();
            let loss = losses.total.reshape(1).unwrap();
            let d = max_relative_difference(&loss, &fx(&format!("{variant}.loss"))).unwrap();
            assert!(d < 1e-5, "{path}, {variant}: loss {loss} differs by {d:e}");
            let grads = allday::ops::backward(&losses.total).unwrap();
            let mut vars = trainer.depth.params().named();
            vars.iter_mut().for_each(|(k, _)| *k = format!("depth.{k}"));
            vars.extend(trainer.motion.params().named().into_iter().map(|(k, v)| (format!("motion.{k}"), v)));
            let mut compared = 0;
            for (name, var) in &vars {
                let file = format!("{variant}.grad.{name}");
                if !fixture_dir().join(format!("{file}.npy")).is_file() {
                    continue;
                }
                let g = grads.get(var.as_tensor()).unwrap_or_else(|| panic!("no gradient for {name}"));
                let mut want = fx(&file);
                // Monodepth2's pose decoder predicts two frames' poses and uses the first.
                let rows = g.dim(0).unwrap();
                if want.dim(0).unwrap() == 2 * rows {
                    want = want.narrow(0, 0, rows).unwrap();
                }
                let d = max_relative_difference(g, &want).unwrap();
                assert!(
                    d < gradient_tolerance,
                    "{path}, {variant}: gradient of {name} differs by {d:e} of its largest"
                );
                compared += 1;
            }
            assert_eq!(compared, 11, "every gradient of the fixture compared");
        });
    }
}

#[test]
fn a_baseline_step_without_auto_masking_matches_monodepth2_to_float32_rounding() {
    // Measured: 3e-5-2e-4 of each tensor's largest gradient, up to 9e-4 for the sums with
    // much cancellation (the depth encoder's bn1 weight, the pose decoder's squeeze bias: the
    // pose is a small difference of large activations, and PyTorch's own float32 pose is
    // 5e-4 of its largest component off its float64 one here).
    check_step("unmasked", false, 1e-3);
}

#[test]
fn a_baseline_step_with_auto_masking_matches_monodepth2() {
    // The loss to 1e-5; the gradients to 1e-2: at the border clamp's kink a handful of
    // pixels take the side that float32 rounding decides (measured: 3.5e-3 of the scale-0
    // disparity decoder's largest gradient on the fused path, 2e-3 of the depth encoder's
    // bn1 weight on the composed path; without auto-masking those pixels go to the other
    // source's reprojection and the difference is gone, as the test above shows).
    check_step("masked", true, 1e-2);
}
