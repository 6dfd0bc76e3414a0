#![doc = include_str!("../README.md")]

pub mod checkpoint;
mod depth;
mod error;
mod heads;
pub mod layers;
mod motion;
mod network;
pub mod params;
mod pose;
mod resnet;

pub use allday_layers::LayersError;
pub use depth::{DECODER_CHANNELS, DepthDecoder, DepthNet, disp_to_depth};
pub use error::{NetsError, Result};
pub use heads::{LightingDecoder, ResidualFlowDecoder};
pub use motion::{DenseMaps, MotionNet, MotionNetConfig, MotionOutput};
pub use params::{Builder, InitKind, Params};
pub use pose::{PoseDecoder, PoseNet};
pub use resnet::{INPUT_MEAN, INPUT_STD, ResnetDepth, ResnetEncoder};
