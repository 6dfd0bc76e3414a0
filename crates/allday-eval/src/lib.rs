//! Depth evaluation exactly as Monodepth2 and *When the Sun Goes Down* do it: the seven
//! standard errors, per-image median scaling, the ground-truth range `tau` and the
//! prediction cap `tau'`, the mean over images, and a Markdown table in the paper's
//! column order.
//!
//! ```
//! use allday_eval::{DepthErrors, DepthMap, EvalConfig, evaluate_image, markdown_table};
//!
//! let gt = [0.0f32, 5.0, 10.0, 20.0, 60.0, 8.0];
//! let pred = [1.0f32, 2.5, 5.0, 10.0, 30.0, 4.0]; // right up to scale 2
//! let cfg = EvalConfig::default(); // tau = 50 m, tau' = 100 m, median scaling
//! let e = evaluate_image(DepthMap::new(&gt, 3, 2, "gt")?, DepthMap::new(&pred, 3, 2, "pred")?, &cfg)?;
//! assert_eq!(e.valid_pixels, 4); // 0 (no truth) and 60 m (beyond tau) are left out
//! assert!((e.scale - 2.0).abs() < 1e-12 && e.errors.abs_rel < 1e-6 && e.errors.a1 == 1.0);
//! let table = markdown_table(&[("ours", DepthErrors::mean(&[e.errors]).unwrap())]);
//! assert!(table.contains("| ours | 0.000 |"));
//! # Ok::<(), allday_eval::EvalError>(())
//! ```

mod error;
mod metrics;
mod protocol;
mod report;

pub use error::{EvalError, Result};
pub use metrics::{DepthErrors, depth_errors, try_depth_errors};
pub use protocol::{DepthMap, EvalConfig, ImageEvaluation, evaluate_image, median};
pub use report::{COLUMNS, markdown_table};
