#![doc = include_str!("../README.md")]

mod calib;
mod error;
mod ground_truth;
mod layout;
mod split;
mod velodyne;

pub use calib::{CalibFile, Camera, RectifiedCamera, velo_to_cam};
pub use error::{KittiError, Result};
pub use ground_truth::{DepthImage, read_depth_png, velodyne_depth};
pub use layout::{RawRoot, write_calibration};
pub use split::{SplitEntry, parse_split, read_split};
pub use velodyne::{parse_velodyne, read_velodyne, velodyne_bytes};
