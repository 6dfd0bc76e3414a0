#![doc = include_str!("../README.md")]

pub mod calibration;
pub mod demosaic;
pub mod drift;
mod error;
pub mod ground_truth;
pub mod image;
pub mod lidar;
pub mod poses;
pub mod prepare;
pub mod splits;
pub mod text;
pub mod transform;
pub mod traversal;
pub mod undistort;
pub mod write;

pub use calibration::{Camera, CameraModel, extrinsics};
pub use demosaic::{BayerPattern, Demosaic};
pub use error::{Result, RobotcarError};
pub use lidar::{GroundTruthConfig, LidarAccumulator, LmsScan, PixelRule, PoseSource, SparseDepth};
pub use poses::{InsLog, PoseMode, VisualOdometry, VoGap};
pub use prepare::{PrepareConfig, PrepareReport, prepare};
pub use traversal::{PoseFile, Traversal};
pub use undistort::{Lut, LutCheck};
