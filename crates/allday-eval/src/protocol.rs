//! The per-image evaluation protocol of the paper's supplementary (Monodepth2's, with
//! its ranges): ground truth valid in `(min_depth, max_depth]`; per-image median
//! scaling; the scaled prediction clamped to `[min_depth, cap]`; the prediction first
//! upsampled (bilinear) to the ground truth's resolution.

use crate::error::{EvalError, Result};
use crate::metrics::{DepthErrors, try_depth_errors};

/// The evaluation ranges and switches.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalConfig {
    /// Ground truth must exceed this (metres); also the lower clamp of the prediction.
    pub min_depth: f64,
    /// tau: ground truth must not exceed this (metres).
    pub max_depth: f64,
    /// tau': the scaled prediction is clamped to at most this (metres).
    pub pred_cap: f64,
    /// Per-image median scaling (monocular models have no metric scale).
    pub median_scaling: bool,
}

impl Default for EvalConfig {
    /// The paper's main protocol: tau = 50 m, tau' = 100 m, median scaling.
    fn default() -> Self {
        EvalConfig { min_depth: 1e-3, max_depth: 50.0, pred_cap: 100.0, median_scaling: true }
    }
}

impl EvalConfig {
    /// tau = `max_depth` with the cap tau' = 100 m (the paper's Tables 1 and 2 use 50 m and 30 m).
    pub fn up_to(max_depth: f64) -> Self {
        EvalConfig { max_depth, ..Default::default() }
    }

    /// tau' = tau (the paper's Table 3 protocol, as its peers evaluate).
    pub fn capped_at_range(max_depth: f64) -> Self {
        EvalConfig { max_depth, pred_cap: max_depth, ..Default::default() }
    }

    fn validate(&self) -> Result<()> {
        let ok = self.min_depth.is_finite()
            && self.min_depth >= 0.0
            && self.max_depth.is_finite()
            && self.max_depth > self.min_depth
            && self.pred_cap.is_finite()
            && self.pred_cap > self.min_depth;
        if !ok {
            return Err(EvalError::invalid(
                "config",
                format!("need 0 <= min_depth < max_depth, pred_cap (finite), got {self:?}"),
            ));
        }
        Ok(())
    }
}

/// A row-major depth map in metres (0 or negative = no value).
#[derive(Clone, Copy, Debug)]
pub struct DepthMap<'a> {
    /// `height * width` values, row-major.
    pub data: &'a [f32],
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

impl<'a> DepthMap<'a> {
    /// A map over `data`, checked against its size; `arg` names it in errors.
    pub fn new(data: &'a [f32], width: usize, height: usize, arg: &'static str) -> Result<Self> {
        if width == 0 || height == 0 || data.len() != width * height {
            return Err(EvalError::invalid(arg, format!("{} values cannot be a {width}x{height} map", data.len())));
        }
        Ok(DepthMap { data, width, height })
    }
}

/// What one image contributed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageEvaluation {
    /// The errors of this image.
    pub errors: DepthErrors,
    /// The median-scaling factor applied (1 without median scaling).
    pub scale: f64,
    /// Number of valid ground-truth pixels.
    pub valid_pixels: usize,
}

/// numpy's median (the mean of the two middle values for an even count).
pub fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let n = values.len();
    let (_, &mut hi, _) = values.select_nth_unstable_by(n / 2, f64::total_cmp);
    if n % 2 == 1 {
        return Some(hi);
    }
    let lo = values[..n / 2].iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some(0.5 * (lo + hi))
}

/// Evaluates one predicted depth map against ground truth by the protocol of `config`.
/// The prediction may have any resolution; it is resized bilinearly to the ground
/// truth's. NaN in either map is an error naming it.
pub fn evaluate_image(gt: DepthMap<'_>, pred: DepthMap<'_>, config: &EvalConfig) -> Result<ImageEvaluation> {
    config.validate()?;
    if let Some(i) = gt.data.iter().position(|v| v.is_nan()) {
        return Err(EvalError::invalid("gt", format!("NaN at index {i}")));
    }
    if let Some(i) = pred.data.iter().position(|v| !v.is_finite()) {
        return Err(EvalError::invalid("pred", format!("non-finite value at index {i}")));
    }
    let resized;
    let pred_data = if (pred.width, pred.height) == (gt.width, gt.height) {
        pred.data
    } else {
        resized = allday_base::resize_bilinear_plane(pred.data, pred.height, pred.width, gt.height, gt.width)
            .map_err(|e| EvalError::invalid("pred", e.to_string()))?;
        &resized
    };
    let (mut g, mut p) = (Vec::new(), Vec::new());
    for (&gv, &pv) in gt.data.iter().zip(pred_data) {
        let gv = gv as f64;
        if gv > config.min_depth && gv <= config.max_depth {
            g.push(gv);
            p.push(pv as f64);
        }
    }
    if g.is_empty() {
        return Err(EvalError::NoValidPixels { min: config.min_depth, max: config.max_depth });
    }
    let scale = if config.median_scaling {
        let (mg, mp) = (median(&mut g.clone()), median(&mut p.clone()));
        match (mg, mp) {
            (Some(mg), Some(mp)) if mp > 0.0 => mg / mp,
            _ => return Err(EvalError::invalid("pred", "median of the prediction is not positive")),
        }
    } else {
        1.0
    };
    let gf: Vec<f32> = g.iter().map(|&v| v as f32).collect();
    let pf: Vec<f32> = p.iter().map(|&v| (v * scale).clamp(config.min_depth, config.pred_cap) as f32).collect();
    let errors = try_depth_errors(&gf, &pf)?;
    Ok(ImageEvaluation { errors, scale, valid_pixels: g.len() })
}
