#![doc = include_str!("../README.md")]

pub mod bvh;
pub mod camera;
pub mod color;
pub mod config;
mod error;
pub mod lights;
pub mod materials;
pub mod pattern;
pub mod recording;
pub mod render;
pub mod route;
pub mod sensor;
mod sequence;
pub mod shapes;
pub mod splits;
pub mod street;
pub mod traffic;
pub mod trajectory;
pub mod world;
pub mod write;

pub use camera::robotcar_intrinsics;
pub use config::{Condition, SynthConfig};
pub use error::{Result, SynthError};
pub use sequence::{Frame, Frames, Plane, Sequence, status};
