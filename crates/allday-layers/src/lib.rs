#![doc = include_str!("../README.md")]

mod error;
pub mod layers;
pub mod params;

pub use error::{LayersError, Result};
pub use params::{Builder, InitKind, Params};
