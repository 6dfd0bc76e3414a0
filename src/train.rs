//! One optimisation step of the depth and motion networks: the paper's loss, Adam with
//! betas (0.9, 0.99), the gradient norm logged, and a non-finite loss or gradient skipping
//! the step instead of corrupting the weights.

use crate::config::{Config, DenseHeads, LightingMode};
use crate::error::Result;
use crate::method::{Batch, training_loss};
use crate::optim::{Adam, AdamParams};
use allday_lighting::LightingModel;
use allday_nets::{DepthNet, MotionNet, MotionNetConfig, ResnetDepth};
use allday_ops::SeededRng;
use candle_core::{Device, Var};

/// What one step did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepReport {
    /// Step number (0-based).
    pub step: usize,
    /// Total loss.
    pub loss: f64,
    /// Photometric term.
    pub photometric: f64,
    /// Smoothness term (weighted).
    pub smoothness: f64,
    /// Sparsity term (weighted).
    pub sparsity: f64,
    /// L2 norm of the gradient over every trainable tensor.
    pub grad_norm: f64,
    /// The loss or gradient was not finite: the weights were left unchanged.
    pub skipped: bool,
}

/// The random streams of a run, all derived from its seed, so that a run resumed at step
/// k draws exactly what the uninterrupted run drew from step k on.
#[derive(Clone, Debug)]
pub struct Streams {
    root: SeededRng,
}

impl Streams {
    /// The streams of `seed`.
    pub fn new(seed: u64) -> Self {
        Streams { root: SeededRng::new(seed) }
    }

    /// The order of the training samples in `epoch`.
    pub fn epoch_order(&self, epoch: usize, len: usize) -> Vec<usize> {
        self.root.child(1).child(epoch as u64).permutation(len)
    }

    /// The augmentation stream of `epoch` (the loader forks it per sample index).
    pub fn augmentation(&self, epoch: usize) -> SeededRng {
        self.root.child(2).child(epoch as u64)
    }

    /// The loss's stream at `step` (auto-masking's tie-breaking noise).
    pub fn loss(&self, step: usize) -> SeededRng {
        self.root.child(3).child(step as u64)
    }

    /// The root state, for the checkpoint's record.
    pub fn root_state(&self) -> allday_ops::RngState {
        self.root.state()
    }
}

/// The networks and optimiser of a run.
pub struct Trainer {
    /// Depth network.
    pub depth: DepthNet,
    /// Motion network (pose, and the heads the repairs use).
    pub motion: MotionNet,
    optimiser: Adam,
    config: Config,
    streams: Streams,
    step: usize,
}

/// Builds the motion network `config` asks for (heads only where a repair needs them).
pub fn motion_net(config: &Config, device: &Device) -> Result<MotionNet> {
    let lighting = match config.repairs.lighting {
        LightingMode::Off => None,
        LightingMode::ScaleOnly => Some(LightingModel::ScaleOnly),
        LightingMode::Affine => Some(LightingModel::Affine),
    };
    let motion_config = MotionNetConfig {
        depth: depth_kind(config),
        residual_flow: config.repairs.residual_flow,
        lighting,
        flow_both_directions: config.model.dense_heads == DenseHeads::BothDirections,
        lighting_both_directions: config.model.dense_heads != DenseHeads::TargetFirst,
        lighting_skips: config.model.lighting_skips,
        ..Default::default()
    };
    Ok(MotionNet::new(motion_config, device, config.seed.wrapping_add(1))?)
}

/// The encoder depth `config.model.encoder` names.
pub fn depth_kind(config: &Config) -> ResnetDepth {
    if config.model.encoder == "resnet50" { ResnetDepth::R50 } else { ResnetDepth::R18 }
}

impl Trainer {
    /// Networks initialised from `config.seed`, with the heads its repairs need.
    pub fn new(config: &Config, device: &Device) -> Result<Self> {
        let depth = DepthNet::new(depth_kind(config), device, config.seed)?;
        let motion = motion_net(config, device)?;
        let adam = AdamParams {
            learning_rate: config.optim.learning_rate,
            beta1: config.optim.betas[0],
            beta2: config.optim.betas[1],
            eps: 1e-8,
        };
        let optimiser = Adam::new(Self::trainable(&depth, &motion), adam)?;
        Ok(Trainer { depth, motion, optimiser, config: config.clone(), streams: Streams::new(config.seed), step: 0 })
    }

    /// Every trainable tensor by checkpoint name (`depth.*`, `motion.*`).
    fn trainable(depth: &DepthNet, motion: &MotionNet) -> Vec<(String, Var)> {
        let named = |prefix: &str, params: &allday_nets::Params| {
            let keep: Vec<Var> = params.trainable();
            params
                .named()
                .into_iter()
                .filter(|(_, v)| keep.iter().any(|k| k.as_tensor().id() == v.as_tensor().id()))
                .map(|(k, v)| (format!("{prefix}.{k}"), v))
                .collect::<Vec<_>>()
        };
        let mut vars = named("depth", depth.params());
        vars.extend(named("motion", motion.params()));
        vars
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The run's random streams.
    pub fn streams(&self) -> &Streams {
        &self.streams
    }

    /// Steps taken (the next step's number).
    pub fn steps_done(&self) -> usize {
        self.step
    }

    /// The optimiser (its moments go into checkpoints).
    pub fn optimiser(&self) -> &Adam {
        &self.optimiser
    }

    /// Restores the step counter and the optimiser's moments from a checkpoint.
    pub fn restore(
        &mut self,
        step: usize,
        moments: &std::collections::HashMap<String, candle_core::Tensor>,
        adam_steps: usize,
    ) -> Result<()> {
        self.optimiser.restore(moments, adam_steps)?;
        self.step = step;
        Ok(())
    }

    /// Sets the learning rate (the schedule's step decay).
    pub fn set_learning_rate(&mut self, learning_rate: f64) {
        self.optimiser.set_learning_rate(learning_rate);
    }

    /// One step on `batch`.
    pub fn step(&mut self, batch: &Batch) -> Result<StepReport> {
        let mut rng = self.streams.loss(self.step);
        let losses = training_loss(&self.depth, &self.motion, batch, &self.config, &mut rng, true)?;
        let loss = losses.total.to_scalar::<f32>()? as f64;
        let mut report = StepReport {
            step: self.step,
            loss,
            photometric: losses.photometric,
            smoothness: losses.smoothness,
            sparsity: losses.sparsity,
            grad_norm: f64::NAN,
            skipped: true,
        };
        if loss.is_finite() {
            let grads = crate::ops::backward(&losses.total)?;
            let norm = self.optimiser.gradient_norm(&grads)?;
            report.grad_norm = norm;
            if norm.is_finite() {
                self.optimiser.step(&grads)?;
                report.skipped = false;
            }
        }
        self.step += 1;
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use allday_geometry::IntrinsicsTensors;
    use allday_ops::RandomTensors;
    use allday_synth::{Condition, Sequence, SynthConfig};
    use candle_core::Tensor;

    fn frame_tensor(f: &allday_synth::Plane<[f32; 3]>, dev: &Device) -> Tensor {
        let n = f.width * f.height;
        let mut chw = vec![0f32; 3 * n];
        for (i, p) in f.data.iter().enumerate() {
            for c in 0..3 {
                chw[c * n + i] = p[c];
            }
        }
        Tensor::from_vec(chw, (1, 3, f.height, f.width), dev).unwrap()
    }

    #[test]
    fn overfitting_one_triplet_lowers_the_photometric_loss() {
        let dev = Device::Cpu;
        let synth =
            SynthConfig { condition: Condition::Day, width: 96, height: 64, frames: 8, seed: 4, ..Default::default() };
        let seq = Sequence::new(&synth).unwrap();
        let frames: Vec<_> = seq.frames().skip(4).take(3).collect();
        let imgs: Vec<Tensor> = frames.iter().map(|f| frame_tensor(&f.clean, &dev)).collect();
        let k = seq.intrinsics();
        let (kt, ik) = (k.to_tensor(1, &dev).unwrap(), k.inverse_to_tensor(1, &dev).unwrap());
        let sources = [imgs[0].clone(), imgs[2].clone()];
        let batch = Batch::same_frames(&imgs[1], &sources, &[-1, 1], &kt, &ik);
        let mut config = Config::preset("full").unwrap();
        config.optim.learning_rate = 5e-4;
        let mut trainer = Trainer::new(&config, &dev).unwrap();
        let reports: Vec<StepReport> = (0..30).map(|_| trainer.step(&batch).unwrap()).collect();
        assert!(reports.iter().all(|r| !r.skipped && r.loss.is_finite() && r.grad_norm > 0.0));
        let (first, last) = (reports[0].photometric, reports[29].photometric);
        eprintln!("photometric {first:.4} -> {last:.4}");
        assert!(last < 0.7 * first, "over-fitting one triplet: photometric {first:.4} -> {last:.4}");
    }

    /// The loss and every gradient of the full model on a batch of two, on the path a GPU
    /// runs (every op composed from candle's primitives: `use_fused_kernels` is false off
    /// the CPU) against the fused CPU kernels. Holds the CUDA path's maths on a machine
    /// without a GPU; tests/gpu.rs and scripts/gpu-check.sh hold its kernels.
    ///
    /// The loss has kinks (ReLU, the minimum over sources, max-pooling) where two correct
    /// paths that round differently can pick different sides: on one of three random
    /// batches (seed 3) one pose-decoder channel's gradient differs by 20 % and with it
    /// the whole motion encoder's by 1-5 %, on the others everything agrees to 1e-4. So a
    /// gradient must agree on at least one of three batches: a wrong op breaks all three.
    #[test]
    fn the_composed_path_a_gpu_runs_gives_the_fused_loss_and_gradients() {
        let dev = Device::Cpu;
        let mut config = Config::preset("full").unwrap();
        (config.data.width, config.data.height, config.data.batch_size) = (96, 64, 2);
        let k = allday_synth::camera::robotcar_intrinsics(96, 64).unwrap();
        let (kt, ik) = (k.to_tensor(2, &dev).unwrap(), k.inverse_to_tensor(2, &dev).unwrap());
        let mut best: std::collections::HashMap<String, f32> = Default::default();
        for seed in [3, 4, 5] {
            let mut rng = SeededRng::new(seed);
            let mut frame = || rng.uniform((2, 3, 64, 96), 0.0, 1.0, candle_core::DType::F32, &dev).unwrap();
            let (earlier, target, later) = (frame(), frame(), frame());
            let sources = [earlier, later];
            let batch = Batch::same_frames(&target, &sources, &[-1, 1], &kt, &ik);
            let run = || {
                let trainer = Trainer::new(&config, &dev).unwrap();
                let losses =
                    training_loss(&trainer.depth, &trainer.motion, &batch, &config, &mut SeededRng::new(5), true)
                        .unwrap();
                let grads = crate::ops::backward(&losses.total).unwrap();
                let grads: Vec<(String, Option<Tensor>)> = Trainer::trainable(&trainer.depth, &trainer.motion)
                    .into_iter()
                    .map(|(name, var)| (name, grads.get(var.as_tensor()).cloned()))
                    .collect();
                (losses.total.to_scalar::<f32>().unwrap(), grads)
            };
            let (fused_loss, fused) = run();
            let (composed_loss, composed) = allday_ops::KernelPolicy::composed().scope(run);
            assert!((fused_loss - composed_loss).abs() <= 1e-5 * fused_loss.abs(), "{fused_loss} vs {composed_loss}");
            for ((name, a), (_, b)) in fused.iter().zip(&composed) {
                let (Some(a), Some(b)) = (a, b) else {
                    assert_eq!(a.is_some(), b.is_some(), "{name}: a gradient on one path only");
                    continue;
                };
                let relative = allday_testkit::max_relative_difference(b, a).unwrap() as f32;
                let entry = best.entry(name.clone()).or_insert(f32::INFINITY);
                *entry = entry.min(relative);
            }
        }
        assert!(best.len() > 100, "only {} gradients compared", best.len());
        let worst = best.iter().max_by(|a, b| a.1.total_cmp(b.1)).unwrap();
        assert!(*worst.1 < 1e-4, "{}: fused and composed gradients differ by {:e} on every batch", worst.0, worst.1);
    }
}
