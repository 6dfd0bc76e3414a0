//! KITTI's depth protocol as Monodepth2's `evaluate_depth.py` runs it, where the paper's
//! protocol ([`crate::evaluate_image`]) differs: the prediction is a *disparity* resized
//! (bilinear) to the ground truth's size and only then inverted; ground truth from the
//! Velodyne (the Eigen split) counts in `(1e-3, 80)` m inside the Garg crop, the depth
//! benchmark's annotated maps (the improved ground truth) wherever they are positive; the
//! median-scaled prediction is clamped to `[1e-3, 80]` m.

use crate::error::{EvalError, Result};
use crate::metrics::try_depth_errors;
use crate::protocol::{DepthMap, ImageEvaluation, median};

/// Nearest and farthest depth of the protocol (metres).
pub const KITTI_DEPTH_RANGE: (f64, f64) = (1e-3, 80.0);

/// Which ground truth, and so which mask.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KittiGroundTruth {
    /// The Velodyne projected (`export_gt_depth.py --split eigen`): the Garg crop and the
    /// depth range.
    Eigen,
    /// The depth benchmark's annotated maps (`--split eigen_benchmark`): every positive value.
    Improved,
}

/// The Garg crop of an `h x w` image: rows `[r0, r1)`, columns `[c0, c1)` (Monodepth2's
/// fractions, truncated to integers as its `astype(np.int32)` does).
pub fn garg_crop(h: usize, w: usize) -> (usize, usize, usize, usize) {
    let (h, w) = (h as f64, w as f64);
    ((0.40810811 * h) as usize, (0.99189189 * h) as usize, (0.03594771 * w) as usize, (0.96405229 * w) as usize)
}

/// Scores one prediction, given as disparity (any scale, positive) at any resolution,
/// against KITTI ground truth (metres, 0 = none), with per-image median scaling when
/// `median_scaling` (monocular models).
pub fn evaluate_kitti_image(
    gt: DepthMap<'_>,
    pred_disparity: DepthMap<'_>,
    truth: KittiGroundTruth,
    median_scaling: bool,
) -> Result<ImageEvaluation> {
    if let Some(i) = gt.data.iter().position(|v| !v.is_finite()) {
        return Err(EvalError::invalid("gt", format!("non-finite value at index {i}")));
    }
    if let Some(i) = pred_disparity.data.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
        return Err(EvalError::invalid("pred", format!("disparity at index {i} is not finite and positive")));
    }
    let disp = if (pred_disparity.width, pred_disparity.height) == (gt.width, gt.height) {
        pred_disparity.data.to_vec()
    } else {
        allday_base::resize_bilinear_plane(
            pred_disparity.data,
            pred_disparity.height,
            pred_disparity.width,
            gt.height,
            gt.width,
        )
        .map_err(|e| EvalError::invalid("pred", e.to_string()))?
    };
    let (min, max) = KITTI_DEPTH_RANGE;
    let (r0, r1, c0, c1) = garg_crop(gt.height, gt.width);
    let (mut g, mut p) = (Vec::new(), Vec::new());
    for (i, (&gv, &dv)) in gt.data.iter().zip(&disp).enumerate() {
        let (row, col) = (i / gt.width, i % gt.width);
        let gv = gv as f64;
        let keep = match truth {
            KittiGroundTruth::Eigen => gv > min && gv < max && (r0..r1).contains(&row) && (c0..c1).contains(&col),
            KittiGroundTruth::Improved => gv > 0.0,
        };
        if keep {
            g.push(gv);
            p.push(1.0 / dv as f64);
        }
    }
    if g.is_empty() {
        return Err(EvalError::NoValidPixels { min, max });
    }
    let scale = if median_scaling {
        match (median(&mut g.clone()), median(&mut p.clone())) {
            (Some(mg), Some(mp)) if mp > 0.0 => mg / mp,
            _ => return Err(EvalError::invalid("pred", "median of the prediction is not positive")),
        }
    } else {
        1.0
    };
    let gf: Vec<f32> = g.iter().map(|&v| v as f32).collect();
    let pf: Vec<f32> = p.iter().map(|&v| (v * scale).clamp(min, max) as f32).collect();
    let errors = try_depth_errors(&gf, &pf)?;
    Ok(ImageEvaluation { errors, scale, valid_pixels: g.len() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_garg_crop_of_kittis_image_size() {
        // Monodepth2 on 375x1242: rows 153..371, columns 44..1197.
        assert_eq!(garg_crop(375, 1242), (153, 371, 44, 1197));
    }

    #[test]
    fn only_cropped_in_range_pixels_count_and_the_prediction_is_clamped() {
        // 10x20 truth: 5 m everywhere, one pixel 90 m (out of range), the top rows (outside
        // the crop) 1 m. A disparity of 0.5 (depth 2, median-scaled to 5) scores perfectly.
        let (h, w) = (10, 20);
        let mut gt = vec![5.0f32; h * w];
        gt[..4 * w].iter_mut().for_each(|v| *v = 1.0);
        gt[8 * w + 10] = 90.0;
        let disp = vec![0.5f32; h * w];
        let e = evaluate_kitti_image(
            DepthMap::new(&gt, w, h, "gt").unwrap(),
            DepthMap::new(&disp, w, h, "pred").unwrap(),
            KittiGroundTruth::Eigen,
            true,
        )
        .unwrap();
        let (r0, r1, c0, c1) = garg_crop(h, w);
        assert_eq!((r0, r1, c0, c1), (4, 9, 0, 19));
        assert_eq!(e.valid_pixels, (r1 - r0) * (c1 - c0) - 1);
        assert_eq!(e.scale, 2.5);
        assert!(e.errors.abs_rel.abs() < 1e-12 && e.errors.a1 == 1.0);
        // The improved ground truth counts every positive pixel, the top rows and 90 m
        // included: scaled to the median (5 m), the prediction is off by 4 m on each 1 m
        // pixel and by 85 m on the 90 m one.
        let e = evaluate_kitti_image(
            DepthMap::new(&gt, w, h, "gt").unwrap(),
            DepthMap::new(&disp, w, h, "pred").unwrap(),
            KittiGroundTruth::Improved,
            true,
        )
        .unwrap();
        assert_eq!(e.valid_pixels, h * w);
        let expected = (4.0 * w as f64 * 4.0 + (85.0 / 90.0)) / (h * w) as f64;
        assert!((e.errors.abs_rel - expected).abs() < 1e-6, "{} vs {expected}", e.errors.abs_rel);
    }

    #[test]
    fn disparity_is_resized_before_it_is_inverted() {
        // A 1x2 disparity [1, 0.25] upsampled to 1x4 is [1, 0.8125, 0.4375, 0.25] (half-pixel
        // centres); inverted, the depths of those four pixels. Without median scaling.
        let disp = [1.0f32, 0.25];
        let depths = [1.0, 1.0 / 0.8125, 1.0 / 0.4375, 4.0];
        let gt: Vec<f32> = depths.iter().map(|&d| d as f32).collect();
        let e = evaluate_kitti_image(
            DepthMap::new(&gt, 4, 1, "gt").unwrap(),
            DepthMap::new(&disp, 2, 1, "pred").unwrap(),
            KittiGroundTruth::Improved,
            false,
        )
        .unwrap();
        assert!(e.errors.abs_rel < 1e-6, "{:?}", e.errors);
        let bad = [0.0f32, 1.0];
        assert!(
            evaluate_kitti_image(
                DepthMap::new(&gt, 4, 1, "gt").unwrap(),
                DepthMap::new(&bad, 2, 1, "pred").unwrap(),
                KittiGroundTruth::Improved,
                false
            )
            .is_err()
        );
    }
}
