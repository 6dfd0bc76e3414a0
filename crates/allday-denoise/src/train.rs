//! Training from any set of noisy images (random crops and flips), or from clean images
//! with synthetic noise redrawn every step, with Neighbor2Neighbor's schedule: Adam at 3e-4
//! halved at 20/40/60/80 % of training, gamma ramping linearly to 2.

use crate::error::{DenoiseError, Result};
use crate::image::Image;
use crate::loss::n2n_loss;
use crate::unet::Unet;
use allday_ops::SeededRng;
use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};

/// What the training images are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Noise {
    /// The images are noisy already (the self-supervised case this crate is for).
    AsIs,
    /// Clean images plus Gaussian noise, sigma uniform in [min, max] (in /255 units) per image and step.
    Gaussian {
        /// Smallest sigma, /255.
        min: f64,
        /// Largest sigma, /255.
        max: f64,
    },
    /// Clean images x as Poisson(lambda x) / lambda, lambda uniform in [min, max] per image and step.
    Poisson {
        /// Smallest lambda.
        min: f64,
        /// Largest lambda.
        max: f64,
    },
}

/// Training hyper-parameters (defaults: Neighbor2Neighbor's, with shorter runs).
#[derive(Clone, Debug, PartialEq)]
pub struct TrainConfig {
    /// Optimiser steps.
    pub steps: usize,
    /// Crops per step.
    pub batch: usize,
    /// Crop side, a multiple of 64.
    pub crop: usize,
    /// Initial learning rate (halved at 20, 40, 60 and 80 % of the steps).
    pub learning_rate: f64,
    /// Final weight of the regulariser (ramps linearly from 0).
    pub gamma_max: f64,
    /// Seed of crops, flips, noise and neighbour choices.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig { steps: 2000, batch: 4, crop: 128, learning_rate: 3e-4, gamma_max: 2.0, seed: 0 }
    }
}

impl TrainConfig {
    /// Checks every value; errors name the key.
    pub fn validate(&self) -> Result<()> {
        if self.steps == 0 {
            return Err(DenoiseError::invalid("steps", "must be at least 1"));
        }
        if self.batch == 0 {
            return Err(DenoiseError::invalid("batch", "must be at least 1"));
        }
        if self.crop == 0 || !self.crop.is_multiple_of(64) {
            return Err(DenoiseError::invalid("crop", format!("must be a positive multiple of 64, got {}", self.crop)));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(DenoiseError::invalid(
                "learning_rate",
                format!("must be positive, got {}", self.learning_rate),
            ));
        }
        if !(self.gamma_max.is_finite() && self.gamma_max >= 0.0) {
            return Err(DenoiseError::invalid("gamma_max", format!("must be >= 0, got {}", self.gamma_max)));
        }
        Ok(())
    }

    /// The learning rate at `step` (0-based): halved at each of 20, 40, 60, 80 % of the steps.
    pub fn learning_rate_at(&self, step: usize) -> f64 {
        let halvings =
            [0.2, 0.4, 0.6, 0.8].iter().filter(|&&m| step >= (m * self.steps as f64).round() as usize).count();
        self.learning_rate * 0.5f64.powi(halvings as i32)
    }

    /// Gamma at `step` (0-based): (step + 1) / steps x gamma_max, as N2N's epoch / n_epoch.
    pub fn gamma_at(&self, step: usize) -> f64 {
        (step + 1) as f64 / self.steps as f64 * self.gamma_max
    }
}

/// What one step did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepLog {
    /// Step number (0-based).
    pub step: usize,
    /// Total loss.
    pub loss: f64,
    /// Reconstruction term.
    pub reconstruction: f64,
    /// Regulariser (unweighted).
    pub regularisation: f64,
    /// Learning rate used.
    pub learning_rate: f64,
    /// Gamma used.
    pub gamma: f64,
}

/// A training run of the denoiser in progress (named apart from the depth trainer,
/// `allday::train::Trainer`).
pub struct DenoiserTrainer<'a> {
    net: &'a Unet,
    optimiser: AdamW,
    config: TrainConfig,
    noise: Noise,
    rng: SeededRng,
    step: usize,
}

/// The old name of [`DenoiserTrainer`].
#[deprecated(since = "0.1.0", note = "renamed DenoiserTrainer (allday::train::Trainer is the depth trainer)")]
pub type Trainer<'a> = DenoiserTrainer<'a>;

impl<'a> DenoiserTrainer<'a> {
    /// Starts training `net` (its parameters are updated in place).
    pub fn new(net: &'a Unet, config: TrainConfig, noise: Noise) -> Result<Self> {
        config.validate()?;
        let adam = ParamsAdamW { lr: config.learning_rate, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0 };
        let optimiser = AdamW::new(net.params().trainable(), adam)?;
        let rng = SeededRng::new(config.seed);
        Ok(DenoiserTrainer { net, optimiser, config, noise, rng, step: 0 })
    }

    /// The batch of step `self.step`: random crops with random flips, noise added if asked.
    fn batch(&mut self, images: &[Image], device: &Device) -> Result<Tensor> {
        let s = self.config.crop;
        let mut data = Vec::with_capacity(self.config.batch * 3 * s * s);
        for _ in 0..self.config.batch {
            let img = &images[(self.rng.next_f64() * images.len() as f64) as usize % images.len()];
            let x0 = (self.rng.next_f64() * (img.width - s + 1) as f64) as usize;
            let y0 = (self.rng.next_f64() * (img.height - s + 1) as f64) as usize;
            let (fx, fy) = (self.rng.next_f64() < 0.5, self.rng.next_f64() < 0.5);
            let mut crop = img.crop(x0, y0, s, fx, fy).ok_or_else(|| {
                DenoiseError::invalid(
                    "images",
                    format!("a {}x{} image is smaller than the {s}-pixel crop", img.width, img.height),
                )
            })?;
            match self.noise {
                Noise::AsIs => {}
                Noise::Gaussian { min, max } => {
                    let sigma = (min + (max - min) * self.rng.next_f64()) / 255.0;
                    for p in &mut crop {
                        for v in p.iter_mut() {
                            *v += (sigma * self.rng.next_normal()) as f32;
                        }
                    }
                }
                Noise::Poisson { min, max } => {
                    let lambda = min + (max - min) * self.rng.next_f64();
                    for p in &mut crop {
                        for v in p.iter_mut() {
                            *v = (self.rng.next_poisson(lambda * (*v).max(0.0) as f64) / lambda) as f32;
                        }
                    }
                }
            }
            for c in 0..3 {
                data.extend(crop.iter().map(|p| p[c]));
            }
        }
        Ok(Tensor::from_vec(data, (self.config.batch, 3, s, s), device)?)
    }

    /// One optimiser step on crops of `images`.
    pub fn step(&mut self, images: &[Image]) -> Result<StepLog> {
        let s = self.config.crop;
        if images.is_empty() {
            return Err(DenoiseError::invalid("images", "no training images"));
        }
        if let Some(small) = images.iter().find(|i| i.width < s || i.height < s) {
            return Err(DenoiseError::invalid(
                "images",
                format!("an image of {}x{} is smaller than the {s}x{s} crop", small.width, small.height),
            ));
        }
        let device = self.net.params().trainable().first().map(|v| v.device().clone()).unwrap_or(Device::Cpu);
        let y = self.batch(images, &device)?;
        let learning_rate = self.config.learning_rate_at(self.step);
        let gamma = self.config.gamma_at(self.step);
        self.optimiser.set_learning_rate(learning_rate);
        let mut choice_rng = self.rng.fork(self.step as u64 + 1);
        let loss = n2n_loss(self.net, &y, gamma, &mut choice_rng)?;
        let total = loss.total.to_scalar::<f32>()? as f64;
        if total.is_finite() {
            self.optimiser.backward_step(&loss.total)?;
        }
        let log = StepLog {
            step: self.step,
            loss: total,
            reconstruction: loss.reconstruction,
            regularisation: loss.regularisation,
            learning_rate,
            gamma,
        };
        self.step += 1;
        Ok(log)
    }

    /// Runs the remaining steps, calling `on_step` after each.
    pub fn run(mut self, images: &[Image], mut on_step: impl FnMut(&StepLog)) -> Result<Vec<StepLog>> {
        let mut logs = Vec::with_capacity(self.config.steps);
        while self.step < self.config.steps {
            let log = self.step(images)?;
            on_step(&log);
            logs.push(log);
        }
        Ok(logs)
    }
}
