#![doc = include_str!("../README.md")]

mod error;
mod kitti;
mod metrics;
pub mod plot;
mod protocol;
mod report;
pub mod trajectory;

pub use error::{EvalError, Result};
pub use kitti::{KITTI_DEPTH_RANGE, KittiGroundTruth, evaluate_kitti_image, garg_crop};
pub use metrics::{DepthErrors, depth_errors, try_depth_errors};
pub use protocol::{DepthMap, EvalConfig, ImageEvaluation, evaluate_image, median};
pub use report::{COLUMNS, markdown_table};
pub use trajectory::{AteSummary, SNIPPET_FRAMES, ate};
