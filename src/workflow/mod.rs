//! Experiment workflows on top of the trainer and the evaluation: each returns its numbers
//! and writes its report; the binary only adds progress bars.
//!
//! - [`quickstart`]: render a street, train the full model for a bounded time, evaluate it;
//! - [`ablate`]: the paper's Table 2 on the synthetic night street;
//! - [`robotcar`]: preparing a RobotCar traversal, its LiDAR ground truth, the paper's
//!   splits, a VO report;
//! - [`kitti`]: KITTI's depth ground truth for a split list;
//! - [`study`]: what the reports share (rendering, evaluation of a checkpoint, depth
//!   strips, Markdown with an HTML rendering).

pub mod ablate;
pub mod kitti;
pub mod quickstart;
pub mod robotcar;
pub mod study;
