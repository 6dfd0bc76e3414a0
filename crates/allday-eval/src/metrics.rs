//! Monodepth2's `compute_errors` and the mean over images.

use crate::error::{EvalError, Result};

/// The seven standard depth errors (Eigen et al.), in the paper's column order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthErrors {
    /// mean |gt - pred| / gt
    pub abs_rel: f64,
    /// mean (gt - pred)^2 / gt
    pub sq_rel: f64,
    /// sqrt(mean (gt - pred)^2), metres
    pub rmse: f64,
    /// sqrt(mean (ln gt - ln pred)^2)
    pub rmse_log: f64,
    /// fraction with max(gt/pred, pred/gt) < 1.25
    pub a1: f64,
    /// ... < 1.25^2
    pub a2: f64,
    /// ... < 1.25^3
    pub a3: f64,
}

impl DepthErrors {
    /// Every field NaN: the value of [`depth_errors`] on empty or mismatched input.
    pub const NAN: DepthErrors = DepthErrors {
        abs_rel: f64::NAN,
        sq_rel: f64::NAN,
        rmse: f64::NAN,
        rmse_log: f64::NAN,
        a1: f64::NAN,
        a2: f64::NAN,
        a3: f64::NAN,
    };

    /// The fields in the paper's column order.
    pub fn to_array(&self) -> [f64; 7] {
        [self.abs_rel, self.sq_rel, self.rmse, self.rmse_log, self.a1, self.a2, self.a3]
    }

    fn from_array(a: [f64; 7]) -> Self {
        DepthErrors { abs_rel: a[0], sq_rel: a[1], rmse: a[2], rmse_log: a[3], a1: a[4], a2: a[5], a3: a[6] }
    }

    /// The mean of per-image errors (Monodepth2's aggregation); `None` for no images.
    pub fn mean(items: &[DepthErrors]) -> Option<DepthErrors> {
        if items.is_empty() {
            return None;
        }
        let mut acc = [0.0; 7];
        for e in items {
            for (a, v) in acc.iter_mut().zip(e.to_array()) {
                *a += v;
            }
        }
        Some(DepthErrors::from_array(acc.map(|a| a / items.len() as f64)))
    }
}

/// Monodepth2's `compute_errors` over already-masked, already-scaled, positive values.
/// Empty or length-mismatched input gives NaN in every field; [`try_depth_errors`] is
/// the `Result` form with the reason.
pub fn depth_errors(gt: &[f32], pred: &[f32]) -> DepthErrors {
    try_depth_errors(gt, pred).unwrap_or(DepthErrors::NAN)
}

/// [`depth_errors`] that says why it cannot compute: empty input, different lengths,
/// or a value that is not finite and positive (named with its index).
pub fn try_depth_errors(gt: &[f32], pred: &[f32]) -> Result<DepthErrors> {
    if gt.is_empty() {
        return Err(EvalError::invalid("gt", "empty"));
    }
    if gt.len() != pred.len() {
        return Err(EvalError::invalid("pred", format!("length {} differs from gt's {}", pred.len(), gt.len())));
    }
    let (mut abs_rel, mut sq_rel, mut se, mut sle) = (0.0, 0.0, 0.0, 0.0);
    let (mut a1, mut a2, mut a3) = (0usize, 0usize, 0usize);
    for (i, (&g, &p)) in gt.iter().zip(pred).enumerate() {
        let (g, p) = (g as f64, p as f64);
        if !(g.is_finite() && g > 0.0) {
            return Err(EvalError::invalid("gt", format!("value {g} at index {i} is not finite and positive")));
        }
        if !(p.is_finite() && p > 0.0) {
            return Err(EvalError::invalid("pred", format!("value {p} at index {i} is not finite and positive")));
        }
        let thresh = (g / p).max(p / g);
        a1 += (thresh < 1.25) as usize;
        a2 += (thresh < 1.25 * 1.25) as usize;
        a3 += (thresh < 1.25 * 1.25 * 1.25) as usize;
        let d = g - p;
        abs_rel += d.abs() / g;
        sq_rel += d * d / g;
        se += d * d;
        sle += (g.ln() - p.ln()).powi(2);
    }
    let n = gt.len() as f64;
    Ok(DepthErrors {
        abs_rel: abs_rel / n,
        sq_rel: sq_rel / n,
        rmse: (se / n).sqrt(),
        rmse_log: (sle / n).sqrt(),
        a1: a1 as f64 / n,
        a2: a2 as f64 / n,
        a3: a3 as f64 / n,
    })
}
