//! One optimisation step of the depth and motion networks: the paper's loss, Adam with
//! betas (0.9, 0.99), the gradient norm logged, and a non-finite loss or gradient skipping
//! the step instead of corrupting the weights.

use crate::config::{Config, LightingMode};
use crate::error::Result;
use crate::method::{Batch, training_loss};
use allday_lighting::LightingModel;
use allday_nets::{DepthNet, MotionNet, MotionNetConfig, ResnetDepth};
use allday_ops::SeededRng;
use candle_core::Device;
use candle_nn::{AdamW, Optimizer, ParamsAdamW};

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

/// The networks and optimiser of a run.
pub struct Trainer {
    /// Depth network.
    pub depth: DepthNet,
    /// Motion network (pose, and the heads the repairs use).
    pub motion: MotionNet,
    optimiser: AdamW,
    config: Config,
    rng: SeededRng,
    step: usize,
}

impl Trainer {
    /// Networks initialised from `config.seed`, with the heads its repairs need.
    pub fn new(config: &Config, device: &Device) -> Result<Self> {
        let depth_kind = if config.model.encoder == "resnet50" { ResnetDepth::R50 } else { ResnetDepth::R18 };
        let depth = DepthNet::new(depth_kind, device, config.seed)?;
        let lighting = match config.repairs.lighting {
            LightingMode::Off => None,
            LightingMode::ScaleOnly => Some(LightingModel::ScaleOnly),
            LightingMode::Affine => Some(LightingModel::Affine),
        };
        let motion_config = MotionNetConfig {
            depth: depth_kind,
            residual_flow: config.repairs.residual_flow,
            lighting,
            ..Default::default()
        };
        let motion = MotionNet::new(motion_config, device, config.seed.wrapping_add(1))?;
        let mut vars = depth.params().trainable();
        vars.extend(motion.params().trainable());
        let adam = ParamsAdamW {
            lr: config.optim.learning_rate,
            beta1: config.optim.betas[0],
            beta2: config.optim.betas[1],
            eps: 1e-8,
            weight_decay: 0.0,
        };
        let optimiser = AdamW::new(vars, adam)?;
        Ok(Trainer {
            depth,
            motion,
            optimiser,
            config: config.clone(),
            rng: SeededRng::new(config.seed).fork(7),
            step: 0,
        })
    }

    /// One step on `batch`.
    pub fn step(&mut self, batch: &Batch) -> Result<StepReport> {
        let mut rng = self.rng.fork(self.step as u64);
        let losses = training_loss(&self.depth, &self.motion, batch, &self.config, &mut rng)?;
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
            let grads = losses.total.backward()?;
            let mut sq = 0.0f64;
            for v in self.depth.params().trainable().iter().chain(self.motion.params().trainable().iter()) {
                if let Some(g) = grads.get(v.as_tensor()) {
                    sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
                }
            }
            report.grad_norm = sq.sqrt();
            if report.grad_norm.is_finite() {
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
        let batch = Batch {
            target_input: &imgs[1],
            source_inputs: &sources,
            target_loss: &imgs[1],
            source_loss: &sources,
            k: &kt,
            inv_k: &ik,
        };
        let mut config = Config::preset("full").unwrap();
        config.optim.learning_rate = 5e-4;
        let mut trainer = Trainer::new(&config, &dev).unwrap();
        let reports: Vec<StepReport> = (0..30).map(|_| trainer.step(&batch).unwrap()).collect();
        assert!(reports.iter().all(|r| !r.skipped && r.loss.is_finite() && r.grad_norm > 0.0));
        let (first, last) = (reports[0].photometric, reports[29].photometric);
        eprintln!("photometric {first:.4} -> {last:.4}");
        assert!(last < 0.7 * first, "over-fitting one triplet: photometric {first:.4} -> {last:.4}");
    }
}
