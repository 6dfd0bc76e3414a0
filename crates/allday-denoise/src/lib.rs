#![doc = include_str!("../README.md")]

mod error;
pub mod guard;
pub mod image;
pub mod infer;
pub mod loss;
pub mod quality;
pub mod subsample;
pub mod train;
pub mod unet;

pub use error::{DenoiseError, Result};
pub use guard::{Guard, Guarded, blend, noise_sigma};
pub use image::{Image, ImageTensors};
pub use infer::{Denoiser, denoise_folder};
pub use loss::{N2nLoss, n2n_loss};
pub use subsample::{NeighbourChoice, PAIRS};
#[allow(deprecated)]
pub use train::Trainer;
pub use train::{DenoiserTrainer, Noise, StepLog, TrainConfig};
pub use unet::Unet;
