//! Learning does not regress: the baseline trained self-supervised for a few dozen steps on
//! fixed batches of a synthetic day street must predict depth clearly better than a
//! constant, and its pose must point the way the car drives for both neighbours. Issue 22
//! had a model whose loss fell while its depth got worse than a constant, because its
//! pose never learned the direction of motion; a test of the loss alone passed.

use allday::config::Config;
use allday::method::{Batch, motion_to_source};
use allday::metrics::{DepthMap, EvalConfig, evaluate_image};
use allday::synth::{Condition, Frame, Sequence, SynthConfig};
use allday::train::Trainer;
use allday_geometry::IntrinsicsTensors;
use candle_core::{Device, Tensor};
use nalgebra::Vector3;

const W: usize = 128;
const H: usize = 64;

fn chw(frames: &[&Frame], dev: &Device) -> Tensor {
    let n = W * H;
    let mut data = vec![0f32; frames.len() * 3 * n];
    for (b, f) in frames.iter().enumerate() {
        for (i, p) in f.rgb.data.iter().enumerate() {
            for c in 0..3 {
                data[(b * 3 + c) * n + i] = p[c];
            }
        }
    }
    Tensor::from_vec(data, (frames.len(), 3, H, W), dev).unwrap()
}

/// Fixed batches: (t-1, t, t+1) images and the targets' truth (depth, T_{t-1<-t}, T_{t+1<-t}).
struct Fixed {
    batches: Vec<[Tensor; 3]>,
    depths: Vec<Vec<f32>>,
    motions: Vec<[Vector3<f64>; 2]>,
}

fn fixed_batches(dev: &Device, batches: usize, per_batch: usize) -> (Fixed, Sequence) {
    let config =
        SynthConfig { seed: 11, condition: Condition::Day, width: W, height: H, frames: 60, ..Default::default() };
    let seq = Sequence::new(&config).unwrap();
    let frames: Vec<Frame> = seq.frames().collect();
    let targets: Vec<usize> = (1..frames.len() - 1).filter(|&i| frames[i].speed > 2.0).step_by(2).collect();
    assert!(targets.len() >= batches * per_batch, "{} moving targets", targets.len());
    let mut fixed = Fixed { batches: Vec::new(), depths: Vec::new(), motions: Vec::new() };
    for chunk in targets.chunks(per_batch).take(batches) {
        let pick = |d: isize| chunk.iter().map(|&i| &frames[(i as isize + d) as usize]).collect::<Vec<_>>();
        fixed.batches.push([chw(&pick(-1), dev), chw(&pick(0), dev), chw(&pick(1), dev)]);
        for &i in chunk {
            let to = |s: &Frame| (s.world_from_camera.inverse() * frames[i].world_from_camera).translation.vector;
            fixed.depths.push(frames[i].depth.data.clone());
            fixed.motions.push([to(&frames[i - 1]), to(&frames[i + 1])]);
        }
    }
    (fixed, seq)
}

fn abs_rel(truth: &[f32], pred: &[f32]) -> f64 {
    let gt = DepthMap::new(truth, W, H, "truth").unwrap();
    evaluate_image(gt, DepthMap::new(pred, W, H, "pred").unwrap(), &EvalConfig::up_to(50.0)).unwrap().errors.abs_rel
}

#[test]
fn a_few_dozen_steps_beat_constant_depth_and_the_pose_knows_its_direction() {
    let dev = Device::Cpu;
    let (fixed, seq) = fixed_batches(&dev, 2, 4);
    let k = seq.intrinsics();
    let (kt, ik) = (k.to_tensor(4, &dev).unwrap(), k.inverse_to_tensor(4, &dev).unwrap());
    let mut config = Config::preset("baseline").unwrap();
    (config.data.width, config.data.height, config.data.batch_size) = (W, H, 4);
    config.seed = 3;
    let mut trainer = Trainer::new(&config, &dev).unwrap();
    let steps = 80;
    for step in 0..steps {
        let [prev, target, next] = &fixed.batches[step % fixed.batches.len()];
        let sources = [prev.clone(), next.clone()];
        let batch = Batch::same_frames(target, &sources, &[-1, 1], &kt, &ik);
        let report = trainer.step(&batch).unwrap();
        assert!(!report.skipped, "step {step} skipped");
    }
    let (mut model, mut constant, mut cosines) = (0.0, 0.0, [0.0f64; 2]);
    for (b, [prev, target, next]) in fixed.batches.iter().enumerate() {
        let depth = allday::run::predict_depth(&trainer.depth, target, &config).unwrap();
        for row in 0..4 {
            let i = b * 4 + row;
            let pred = depth.get(row).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            model += abs_rel(&fixed.depths[i], &pred);
            constant += abs_rel(&fixed.depths[i], &vec![1.0; W * H]);
        }
        for (side, (source, offset)) in [(prev, -1), (next, 1)].into_iter().enumerate() {
            let m = motion_to_source(&trainer.motion, target, source, offset, false, false).unwrap();
            for (row, pose) in allday::geometry::se3::from_tensor(&m.pose).unwrap().iter().enumerate() {
                let (pred, truth) = (pose.translation.vector, fixed.motions[b * 4 + row][side]);
                cosines[side] += pred.dot(&truth) / (pred.norm() * truth.norm()).max(1e-12);
            }
        }
    }
    let n = fixed.depths.len() as f64;
    let (model, constant) = (model / n, constant / n);
    let cosines = cosines.map(|c| c / n);
    eprintln!(
        "after {steps} steps: Abs Rel {model:.3} (constant depth {constant:.3}); translation cosine t-1 {:.2}, t+1 {:.2}",
        cosines[0], cosines[1]
    );
    assert!(cosines.iter().all(|&c| c > 0.8), "the pose does not point the way the car drives: cosines {cosines:?}");
    assert!(model < 0.75 * constant, "Abs Rel {model:.3} is not clearly below constant depth's {constant:.3}");
}
