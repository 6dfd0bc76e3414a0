//! Ego-motion evaluation in the protocol of Zhou et al. (SfMLearner), as the paper's
//! supplementary uses it: the trajectory is cut into overlapping snippets of 5 frames; each
//! snippet's positions are accumulated from the identity, the first positions aligned, and
//! one least-squares scale `s = Σ g·p / Σ p·p` fitted; `t_ate = sqrt(Σ |s p - g|²) / N`
//! (SfMLearner divides by N *outside* the square root; kept for comparability). `r_ate` is
//! this crate's definition, as the protocol has none: the mean over the snippet's frames
//! after the first of the angle of `R_gtᵀ R_pred`, in radians.

use crate::error::{EvalError, Result};
use nalgebra::{Isometry3, Vector3};

/// Frames per snippet in Zhou et al.'s protocol.
pub const SNIPPET_FRAMES: usize = 5;

/// Mean and standard deviation over snippets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AteSummary {
    /// Snippets evaluated.
    pub snippets: usize,
    /// Mean `t_ate`, in the ground truth's unit (m).
    pub t_mean: f64,
    /// Its (population) standard deviation.
    pub t_std: f64,
    /// Mean `r_ate`, radians.
    pub r_mean: f64,
    /// Its standard deviation.
    pub r_std: f64,
}

/// One snippet's errors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SnippetError {
    /// `t_ate` of the snippet.
    pub translation: f64,
    /// `r_ate` of the snippet, radians.
    pub rotation: f64,
    /// The fitted scale.
    pub scale: f64,
}

/// Accumulates `motions` (each the pose of frame `k + 1` in frame `k`, `T_{k <- k+1}`) from
/// the identity: the poses of the frames in the first frame.
pub fn accumulate(motions: &[Isometry3<f64>]) -> Vec<Isometry3<f64>> {
    let mut pose = Isometry3::identity();
    let mut out = vec![pose];
    for m in motions {
        pose *= m;
        out.push(pose);
    }
    out
}

/// The errors of one snippet, from its ground-truth and predicted frame poses (in its first frame).
pub fn snippet_error(gt: &[Isometry3<f64>], pred: &[Isometry3<f64>]) -> Result<SnippetError> {
    if gt.len() != pred.len() || gt.len() < 2 {
        return Err(EvalError::invalid(
            "pred",
            format!("{} predicted poses for {} ground-truth ones (at least 2)", pred.len(), gt.len()),
        ));
    }
    let g: Vec<Vector3<f64>> = gt.iter().map(|p| p.translation.vector).collect();
    let offset = g[0] - pred[0].translation.vector;
    let p: Vec<Vector3<f64>> = pred.iter().map(|q| q.translation.vector + offset).collect();
    let (gp, pp): (f64, f64) = g.iter().zip(&p).fold((0.0, 0.0), |(a, b), (g, p)| (a + g.dot(p), b + p.dot(p)));
    let scale = if pp > 0.0 { gp / pp } else { 1.0 };
    let sq: f64 = g.iter().zip(&p).map(|(g, p)| (p * scale - g).norm_squared()).sum();
    let rotation = gt[1..].iter().zip(&pred[1..]).map(|(g, p)| g.rotation.angle_to(&p.rotation)).sum::<f64>()
        / (gt.len() - 1) as f64;
    if !(scale.is_finite() && sq.is_finite() && rotation.is_finite()) {
        return Err(EvalError::invalid("pred", "non-finite pose"));
    }
    Ok(SnippetError { translation: sq.sqrt() / gt.len() as f64, rotation, scale })
}

/// Mean and (population) standard deviation of snippet errors; `None` for no snippets.
pub fn summarize(errors: &[SnippetError]) -> Option<AteSummary> {
    if errors.is_empty() {
        return None;
    }
    let n = errors.len() as f64;
    let mean_std = |f: fn(&SnippetError) -> f64| {
        let mean = errors.iter().map(f).sum::<f64>() / n;
        (mean, (errors.iter().map(|e| (f(e) - mean).powi(2)).sum::<f64>() / n).sqrt())
    };
    let ((t_mean, t_std), (r_mean, r_std)) = (mean_std(|e| e.translation), mean_std(|e| e.rotation));
    Some(AteSummary { snippets: errors.len(), t_mean, t_std, r_mean, r_std })
}

/// ATE over every snippet of `frames` consecutive frames (one per start frame, as SfMLearner's
/// test sequences), from per-frame relative motions `T_{k <- k+1}` of ground truth and prediction.
pub fn ate(
    gt_motions: &[Isometry3<f64>],
    pred_motions: &[Isometry3<f64>],
    frames: usize,
) -> Result<(AteSummary, Vec<SnippetError>)> {
    if gt_motions.len() != pred_motions.len() {
        return Err(EvalError::invalid(
            "pred_motions",
            format!("{} motions for {} ground-truth ones", pred_motions.len(), gt_motions.len()),
        ));
    }
    if frames < 2 || gt_motions.len() < frames - 1 {
        return Err(EvalError::invalid(
            "frames",
            format!(
                "snippets of {frames} frames need at least {} motions, got {}",
                frames.max(2) - 1,
                gt_motions.len()
            ),
        ));
    }
    let errors: Vec<SnippetError> = (0..=gt_motions.len() - (frames - 1))
        .map(|s| {
            snippet_error(&accumulate(&gt_motions[s..s + frames - 1]), &accumulate(&pred_motions[s..s + frames - 1]))
        })
        .collect::<Result<_>>()?;
    let summary = summarize(&errors).ok_or_else(|| EvalError::invalid("frames", "no snippet"))?;
    Ok((summary, errors))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn step(x: f64, z: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(x, 0.0, z), UnitQuaternion::from_euler_angles(0.0, yaw, 0.0))
    }

    #[test]
    fn a_prediction_right_up_to_scale_has_no_error() {
        let gt: Vec<_> = (0..12).map(|k| step(0.02 * k as f64, 1.0, 0.01)).collect();
        let pred: Vec<_> = gt
            .iter()
            .map(|m| Isometry3::from_parts(Translation3::from(m.translation.vector * 0.3), m.rotation))
            .collect();
        let (summary, errors) = ate(&gt, &pred, SNIPPET_FRAMES).unwrap();
        assert_eq!(summary.snippets, 12 - 4 + 1);
        assert!(summary.t_mean < 1e-12 && summary.r_mean < 1e-12);
        assert!((errors[0].scale - 1.0 / 0.3).abs() < 1e-9);
    }

    #[test]
    fn the_sfmlearner_formula_divides_outside_the_root() {
        // Ground truth 1 m forward per frame; the prediction moves sideways by 1 m per frame.
        let gt = accumulate(&[step(0.0, 1.0, 0.0); 4]);
        let pred = accumulate(&[step(1.0, 0.0, 0.0); 4]);
        let e = snippet_error(&gt, &pred).unwrap();
        // g . p = 0, so the scale is 0 and the error is sqrt(0 + 1 + 4 + 9 + 16) / 5.
        assert!(e.scale.abs() < 1e-12);
        assert!((e.translation - 30f64.sqrt() / 5.0).abs() < 1e-12);
    }

    #[test]
    fn rotation_error_is_the_mean_angle_after_the_first_frame() {
        let gt = accumulate(&[step(0.0, 1.0, 0.0); 4]);
        let pred = accumulate(&[step(0.0, 1.0, 0.01); 4]);
        // Accumulated yaw errors 0.01, 0.02, 0.03, 0.04: mean 0.025.
        assert!((snippet_error(&gt, &pred).unwrap().rotation - 0.025).abs() < 1e-9);
    }

    #[test]
    fn mismatched_lengths_are_named() {
        let e = ate(&[step(0.0, 1.0, 0.0); 4], &[step(0.0, 1.0, 0.0); 3], 5).unwrap_err().to_string();
        assert!(e.contains("pred_motions"), "{e}");
        assert!(ate(&[step(0.0, 1.0, 0.0); 3], &[step(0.0, 1.0, 0.0); 3], 5).is_err());
    }
}
