#![doc = include_str!("../README.md")]

mod error;
mod metrics;
mod protocol;
mod report;

pub use error::{EvalError, Result};
pub use metrics::{DepthErrors, depth_errors, try_depth_errors};
pub use protocol::{DepthMap, EvalConfig, ImageEvaluation, evaluate_image, median};
pub use report::{COLUMNS, markdown_table};
