//! Evaluation as the paper does it, per condition: the depth errors at tau = 50 m and
//! 30 m, with the prediction capped at tau' = 100 m (Tables 1-2) and at tau' = tau
//! (Table 3); and, on synthetic data, what no peer reports — the heads against truth:
//! Pearson correlation of the predicted contrast C with the true C*_img, the end-point
//! error of the rigid and of the rigid + residual flow against the true flow, and the
//! AUROC of the residual flow's magnitude for the true moving-object mask.

use crate::config::Config;
use crate::data::{Dataset, KittiDataset, SynthDataset, load_batch};
use crate::error::{AlldayError, Result};
use crate::run::predict_depth;
use allday_eval::{
    DepthErrors, DepthMap, EvalConfig, KittiGroundTruth, evaluate_image, evaluate_kitti_image, markdown_table,
};
use allday_geometry::{Padding, reconstruct};
use allday_nets::{DepthNet, MotionNet};
use candle_core::{Device, Tensor};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// What predicts depth.
#[derive(Clone, Copy)]
pub enum Predictor<'a> {
    /// The trained (or untrained) networks.
    Networks {
        /// Depth network.
        depth: &'a DepthNet,
        /// Motion network (for the heads).
        motion: &'a MotionNet,
    },
    /// The same depth everywhere: after median scaling, the ground truth's median — the
    /// yardstick a trained model must beat.
    ConstantDepth,
    /// One fixed depth map for every image, `[H*W]` row-major: the per-pixel median of
    /// the training split's true depth ([`layout_prior`]). It uses truth, so it is a
    /// reference, never a method: a model that beats constant depth but not this has
    /// learnt the street's layout, not to read the image.
    LayoutPrior(&'a [f32]),
    /// Another method's maps, one per sample of the split in its order
    /// ([`ExternalMaps`]: `allday eval --predictions`).
    Maps(&'a ExternalMaps),
}

/// Whether external maps hold depth or disparity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MapKind {
    /// Depth (any scale: evaluation median-scales).
    Depth,
    /// Disparity or inverse depth (any scale), as Monodepth2's `--ext_disp_to_eval` takes.
    Disparity,
}

/// Depth or disparity maps made by any method, one per evaluated sample, at any size:
/// each is resized (bilinear) to the evaluation's resolution, disparity then inverted
/// (0 where it is not positive), and scored exactly as the project's own predictions.
#[derive(Clone, Debug, PartialEq)]
pub struct ExternalMaps {
    kind: MapKind,
    /// (width, height, row-major values) per sample.
    maps: Vec<(usize, usize, Vec<f32>)>,
}

impl ExternalMaps {
    /// Reads `path`: one `.npy` of shape `[N, H, W]` (or `[N, 1, H, W]`), or a folder of
    /// `[H, W]` `.npy` files taken in file-name order; there must be exactly `samples` maps,
    /// and every value finite.
    pub fn read(path: &std::path::Path, kind: MapKind, samples: usize) -> Result<Self> {
        let bad = |p: &std::path::Path, reason: String| AlldayError::Invalid {
            arg: "predictions",
            reason: format!("{}: {reason}", p.display()),
        };
        let mut maps = Vec::new();
        if path.is_dir() {
            let mut files: Vec<std::path::PathBuf> = std::fs::read_dir(path)
                .map_err(|e| bad(path, e.to_string()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "npy"))
                .collect();
            files.sort();
            for file in files {
                let (shape, data) = allday_geometry::npy::read_npy(&file)?;
                let [h, w] = shape[..] else { return Err(bad(&file, format!("shape {shape:?}, expected [H, W]"))) };
                maps.push((w, h, data));
            }
        } else {
            let (shape, data) = allday_geometry::npy::read_npy(path)?;
            let (n, h, w) = match shape[..] {
                [n, h, w] | [n, 1, h, w] => (n, h, w),
                _ => return Err(bad(path, format!("shape {shape:?}, expected [N, H, W] or [N, 1, H, W]"))),
            };
            maps.extend((0..n).map(|i| (w, h, data[i * h * w..(i + 1) * h * w].to_vec())));
        }
        if maps.len() != samples {
            return Err(bad(path, format!("{} maps for the split's {samples} samples", maps.len())));
        }
        for (i, (w, h, m)) in maps.iter().enumerate() {
            if *w == 0 || *h == 0 {
                return Err(bad(path, format!("map {i} is empty")));
            }
            if let Some(v) = m.iter().find(|v| !v.is_finite()) {
                return Err(bad(path, format!("map {i} holds {v}")));
            }
        }
        Ok(ExternalMaps { kind, maps })
    }

    /// Map `index` as disparity at its own size: (width, height, values); Monodepth2's
    /// KITTI protocol resizes a method's disparity straight to the ground truth's size.
    fn disparity(&self, index: usize) -> Result<(usize, usize, Vec<f32>)> {
        let (mw, mh, map) = self.maps.get(index).ok_or_else(|| AlldayError::Invalid {
            arg: "predictions",
            reason: format!("no map for sample {index} ({} maps)", self.maps.len()),
        })?;
        Ok(match self.kind {
            MapKind::Depth => (*mw, *mh, map.iter().map(|d| 1.0 / d).collect()),
            MapKind::Disparity => (*mw, *mh, map.clone()),
        })
    }

    /// Map `index` as depth at `w x h`.
    fn depth(&self, index: usize, w: usize, h: usize) -> Result<Vec<f32>> {
        let (mw, mh, map) = self.maps.get(index).ok_or_else(|| AlldayError::Invalid {
            arg: "predictions",
            reason: format!("no map for sample {index} ({} maps)", self.maps.len()),
        })?;
        let t = Tensor::from_slice(map, (1, 1, *mh, *mw), &Device::Cpu)?;
        let resized = allday_ops::resize_bilinear(&t, h, w)?.flatten_all()?.to_vec1::<f32>()?;
        Ok(match self.kind {
            MapKind::Depth => resized,
            MapKind::Disparity => resized.into_iter().map(|d| if d > 0.0 { 1.0 / d } else { 0.0 }).collect(),
        })
    }
}

/// Samples [`layout_prior`] reads at most, evenly spaced (its memory is samples x pixels).
pub const LAYOUT_PRIOR_SAMPLES: usize = 256;

/// The layout prior of `data` (a training split): per pixel, the median of the finite,
/// positive true depths over its samples (at most [`LAYOUT_PRIOR_SAMPLES`], evenly
/// spaced); pixels never valid get the median of all.
pub fn layout_prior(data: &dyn Dataset) -> Result<Vec<f32>> {
    let mut columns: Vec<Vec<f32>> = Vec::new();
    let n = data.len();
    let picks = n.min(LAYOUT_PRIOR_SAMPLES);
    for index in (0..picks).map(|i| i * n / picks) {
        let Some(truth) = data.depth_truth(index)? else { continue };
        if columns.is_empty() {
            columns = vec![Vec::new(); truth.len()];
        }
        if truth.len() != columns.len() {
            return Err(AlldayError::Invalid {
                arg: "data",
                reason: format!("sample {index}: {} depth pixels, earlier samples {}", truth.len(), columns.len()),
            });
        }
        for (column, &d) in columns.iter_mut().zip(&truth) {
            if d.is_finite() && d > 0.0 {
                column.push(d);
            }
        }
    }
    if columns.is_empty() {
        return Err(AlldayError::Invalid { arg: "data", reason: "no sample has depth ground truth".into() });
    }
    // The evaluation's own median (numpy's: the mean of the two middle values).
    let median_of = |v: &[f32]| allday_eval::median(&mut v.iter().map(|&d| d as f64).collect::<Vec<_>>());
    let prior: Vec<Option<f64>> = columns.iter().map(|c| median_of(c)).collect();
    let valid: Vec<f32> = prior.iter().flatten().map(|&d| d as f32).collect();
    let fallback = median_of(&valid)
        .ok_or_else(|| AlldayError::Invalid { arg: "data", reason: "no valid true depth in any sample".into() })?;
    Ok(prior.iter().map(|p| p.unwrap_or(fallback) as f32).collect())
}

/// The depth `predictor` gives for row `row` of a batch whose network prediction (if
/// any) is `depth`, `w*h` values.
fn predicted_plane(
    predictor: Predictor<'_>,
    depth: Option<&Tensor>,
    (row, index): (usize, usize),
    w: usize,
    h: usize,
) -> Result<Vec<f32>> {
    match (predictor, depth) {
        (Predictor::Networks { .. }, Some(d)) => plane(d, row),
        (Predictor::Maps(maps), _) => maps.depth(index, w, h),
        (Predictor::LayoutPrior(prior), _) if prior.len() == w * h => Ok(prior.to_vec()),
        (Predictor::LayoutPrior(prior), _) => Err(AlldayError::Invalid {
            arg: "layout prior",
            reason: format!("{} pixels, the evaluation's images have {w}x{h}", prior.len()),
        }),
        _ => Ok(vec![1.0; w * h]),
    }
}

/// The four protocols: (name, config).
pub fn protocols() -> [(&'static str, EvalConfig); 4] {
    [
        ("tau=50 m, tau'=100 m", EvalConfig::up_to(50.0)),
        ("tau=30 m, tau'=100 m", EvalConfig::up_to(30.0)),
        ("tau=50 m, tau'=50 m", EvalConfig::capped_at_range(50.0)),
        ("tau=30 m, tau'=30 m", EvalConfig::capped_at_range(30.0)),
    ]
}

/// The heads against the synthetic truth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HeadMetrics {
    /// Pearson correlation of C with C*_img on the pixels where C* is defined.
    pub lighting_pearson: Option<f64>,
    /// Mean end-point error (pixels) of the rigid flow (depth + pose) against the true flow.
    pub rigid_epe: Option<f64>,
    /// The same with the residual flow added.
    pub total_epe: Option<f64>,
    /// AUROC of |residual flow| as a detector of moving pixels.
    pub moving_auroc: Option<f64>,
    /// Zhou et al.'s ATE over 5-frame snippets of consecutive test frames: mean and std of
    /// t_ate (m) and r_ate (rad), and the snippets (allday_eval::trajectory).
    pub ate: Option<AteJson>,
    /// The same ATE for predicting no motion (every relative pose the identity) on the
    /// same snippets: the reference a trained pose must beat.
    #[serde(default)]
    pub ate_no_motion: Option<AteJson>,
}

/// [`allday_eval::AteSummary`] for JSON.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AteJson {
    /// Snippets evaluated.
    pub snippets: usize,
    /// Mean t_ate, metres.
    pub t_mean: f64,
    /// Std of t_ate.
    pub t_std: f64,
    /// Mean r_ate, radians.
    pub r_mean: f64,
    /// Std of r_ate.
    pub r_std: f64,
}

/// The results of one condition.
#[derive(Clone, Debug, Serialize)]
pub struct ConditionResult {
    /// Test samples.
    pub samples: usize,
    /// Mean depth errors per protocol name.
    pub depth: BTreeMap<String, DepthErrorsJson>,
    /// The heads (networks on synthetic data only).
    pub heads: Option<HeadMetrics>,
}

/// [`DepthErrors`] with the paper's column names, for JSON.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct DepthErrorsJson {
    /// Abs Rel.
    pub abs_rel: f64,
    /// Sq Rel.
    pub sq_rel: f64,
    /// RMSE.
    pub rmse: f64,
    /// RMSE log.
    pub rmse_log: f64,
    /// delta < 1.25.
    pub d1: f64,
    /// delta < 1.25^2.
    pub d2: f64,
    /// delta < 1.25^3.
    pub d3: f64,
}

impl From<DepthErrors> for DepthErrorsJson {
    fn from(e: DepthErrors) -> Self {
        let [abs_rel, sq_rel, rmse, rmse_log, d1, d2, d3] = e.to_array();
        DepthErrorsJson { abs_rel, sq_rel, rmse, rmse_log, d1, d2, d3 }
    }
}

impl DepthErrorsJson {
    fn to_errors(self) -> DepthErrors {
        DepthErrors {
            abs_rel: self.abs_rel,
            sq_rel: self.sq_rel,
            rmse: self.rmse,
            rmse_log: self.rmse_log,
            a1: self.d1,
            a2: self.d2,
            a3: self.d3,
        }
    }
}

/// Results by condition (`day`, `dusk`, `night`).
pub type Evaluation = BTreeMap<String, ConditionResult>;

/// Pearson correlation of paired values (None for fewer than 2 or a constant side).
pub fn pearson(a: &[f64], b: &[f64]) -> Option<f64> {
    let n = a.len().min(b.len());
    if n < 2 {
        return None;
    }
    let (ma, mb) = (a.iter().sum::<f64>() / n as f64, b.iter().sum::<f64>() / n as f64);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    (saa > 0.0 && sbb > 0.0).then(|| sab / (saa * sbb).sqrt())
}

/// Area under the ROC curve of `scores` for `labels` (the Mann-Whitney statistic, ties
/// counted half); None without both classes.
pub fn auroc(scores: &[f64], labels: &[bool]) -> Option<f64> {
    let mut pairs: Vec<(f64, bool)> = scores.iter().copied().zip(labels.iter().copied()).collect();
    let positives = pairs.iter().filter(|p| p.1).count();
    let negatives = pairs.len() - positives;
    if positives == 0 || negatives == 0 {
        return None;
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Sum of the positives' ranks, with tied scores sharing their mean rank.
    let (mut rank_sum, mut i) = (0.0, 0);
    while i < pairs.len() {
        let mut j = i;
        while j < pairs.len() && pairs[j].0 == pairs[i].0 {
            j += 1;
        }
        let mean_rank = (i + j + 1) as f64 / 2.0;
        rank_sum += mean_rank * pairs[i..j].iter().filter(|p| p.1).count() as f64;
        i = j;
    }
    let (p, n) = (positives as f64, negatives as f64);
    Some((rank_sum - p * (p + 1.0) / 2.0) / (p * n))
}

/// Accumulates the heads' per-pixel values over a split.
#[derive(Default)]
struct HeadAccumulator {
    c_pred: Vec<f64>,
    c_true: Vec<f64>,
    rigid_epe: (f64, usize),
    total_epe: (f64, usize),
    scores: Vec<f64>,
    moving: Vec<bool>,
    motions: Vec<MotionPair>,
}

/// (sequence, target time, next time, predicted, true) motion `T_{target <- next}`.
type MotionPair = (usize, u64, u64, Isometry3<f64>, Isometry3<f64>);

/// The ATE over runs of consecutive motions (each run's next frame is the following
/// run's target), snippets of [`allday_eval::SNIPPET_FRAMES`] frames pooled over runs.
fn trajectory_error(mut motions: Vec<MotionPair>) -> Result<Option<AteJson>> {
    motions.sort_by_key(|m| (m.0, m.1));
    let mut snippets = Vec::new();
    let mut start = 0;
    for end in 1..=motions.len() {
        let breaks =
            end == motions.len() || motions[end].0 != motions[end - 1].0 || motions[end].1 != motions[end - 1].2;
        if breaks {
            let run = &motions[start..end];
            if run.len() >= allday_eval::SNIPPET_FRAMES - 1 {
                let truth: Vec<_> = run.iter().map(|m| m.4).collect();
                let pred: Vec<_> = run.iter().map(|m| m.3).collect();
                snippets.extend(allday_eval::ate(&truth, &pred, allday_eval::SNIPPET_FRAMES)?.1);
            }
            start = end;
        }
    }
    Ok(allday_eval::trajectory::summarize(&snippets).map(|a| AteJson {
        snippets: a.snippets,
        t_mean: a.t_mean,
        t_std: a.t_std,
        r_mean: a.r_mean,
        r_std: a.r_std,
    }))
}

impl HeadAccumulator {
    fn finish(self) -> Result<HeadMetrics> {
        let mean = |(s, n): (f64, usize)| (n > 0).then(|| s / n as f64);
        Ok(HeadMetrics {
            lighting_pearson: pearson(&self.c_pred, &self.c_true),
            rigid_epe: mean(self.rigid_epe),
            total_epe: mean(self.total_epe),
            moving_auroc: auroc(&self.scores, &self.moving),
            ate_no_motion: trajectory_error(
                self.motions.iter().map(|m| (m.0, m.1, m.2, Isometry3::identity(), m.4)).collect(),
            )?,
            ate: trajectory_error(self.motions)?,
        })
    }
}

fn plane(t: &Tensor, row: usize) -> Result<Vec<f32>> {
    Ok(t.get(row)?.flatten_all()?.to_vec1::<f32>()?)
}

/// The heads of one batch against the truth of its samples (target and next frame), into
/// the accumulator of each sample's condition.
#[allow(clippy::too_many_arguments)]
fn accumulate_heads(
    heads: &mut BTreeMap<String, HeadAccumulator>,
    conditions: &[String],
    motion: &MotionNet,
    depth: &Tensor,
    batch: &crate::data::TensorBatch,
    next: usize,
    truths: &[crate::data::SynthTruth],
    motion_truths: &[(usize, u64, u64, Isometry3<f64>)],
) -> Result<()> {
    let (target, source) = (&batch.inputs[0], &batch.inputs[next]);
    let m = crate::method::motion_to_source(motion, target, source, 1, true, false)?;
    // T_{next <- target}: it carries target points into the next frame.
    let pose = m.pose;
    let predicted = allday_geometry::se3::from_tensor(&pose)?;
    for ((truth, condition), pred) in motion_truths.iter().zip(conditions).zip(&predicted) {
        let (seq, t, n, gt) = *truth;
        heads.entry(condition.clone()).or_default().motions.push((seq, t, n, pred.inverse(), gt));
    }
    let (_, _, h, w) = depth.dims4()?;
    let rigid = reconstruct(source, depth, &batch.k, &batch.inv_k, &pose, None, Padding::Zeros)?.coords;
    let residual = match &m.flow {
        Some(f) => Some(allday_flow::upsample_flow(&f[0], h, w)?.permute((0, 2, 3, 1))?.contiguous()?),
        None => None,
    };
    let contrast = match &m.lighting {
        Some(l) => Some(l.contrast.mean_keepdim(1)?),
        None => None,
    };
    for (row, (truth, condition)) in truths.iter().zip(conditions).enumerate() {
        let acc = heads.entry(condition.clone()).or_default();
        let coords = plane(&rigid, row)?;
        let res = residual.as_ref().map(|r| plane(r, row)).transpose()?;
        for (p, flow) in truth.flow.iter().enumerate() {
            let (x, y) = ((p % w) as f64, (p / w) as f64);
            let rigid_flow = [coords[2 * p] as f64 - x, coords[2 * p + 1] as f64 - y];
            let (u, v) = (flow[0] as f64, flow[1] as f64);
            if u.is_finite() && v.is_finite() {
                acc.rigid_epe.0 += ((rigid_flow[0] - u).powi(2) + (rigid_flow[1] - v).powi(2)).sqrt();
                acc.rigid_epe.1 += 1;
                if let Some(r) = &res {
                    let t = [rigid_flow[0] + r[2 * p] as f64, rigid_flow[1] + r[2 * p + 1] as f64];
                    acc.total_epe.0 += ((t[0] - u).powi(2) + (t[1] - v).powi(2)).sqrt();
                    acc.total_epe.1 += 1;
                }
            }
            if let Some(r) = &res {
                acc.scores.push((r[2 * p] as f64).hypot(r[2 * p + 1] as f64));
                acc.moving.push(truth.moving[p]);
            }
        }
        if let Some(c) = &contrast {
            let c = plane(c, row)?;
            for (pred, truth) in c.iter().zip(&truth.lighting_image) {
                if truth.is_finite() {
                    acc.c_pred.push(*pred as f64);
                    acc.c_true.push(*truth as f64);
                }
            }
        }
    }
    Ok(())
}

/// Adds one image's errors under each protocol (images with no valid pixel are left out).
fn score_image(errors: &mut [Vec<DepthErrors>], truth: &[f32], pred: &[f32], w: usize, h: usize) -> Result<()> {
    let gt = DepthMap::new(truth, w, h, "truth")?;
    for (p, (_, protocol)) in protocols().iter().enumerate() {
        match evaluate_image(gt, DepthMap::new(pred, w, h, "pred")?, protocol) {
            Ok(e) => errors[p].push(e.errors),
            Err(allday_eval::EvalError::NoValidPixels { .. }) => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(())
}

fn condition_result(samples: usize, errors: Vec<Vec<DepthErrors>>, heads: Option<HeadMetrics>) -> ConditionResult {
    let depth = protocols()
        .iter()
        .zip(errors)
        .filter_map(|((name, _), e)| DepthErrors::mean(&e).map(|m| (name.to_string(), m.into())))
        .collect();
    ConditionResult { samples, depth, heads }
}

/// Evaluates `predictor` on the samples of any dataset with depth truth (prepared RobotCar
/// with its LiDAR ground truth), reported under each sample's [`Dataset::condition`] (a
/// mixed dataset's part), else under `condition`; samples without truth are skipped.
pub fn evaluate_dataset(
    predictor: Predictor<'_>,
    config: &Config,
    data: &dyn Dataset,
    condition: &str,
    device: &Device,
) -> Result<Evaluation> {
    let mut by_condition: BTreeMap<String, (Vec<Vec<DepthErrors>>, usize)> = BTreeMap::new();
    let mut samples = 0;
    let indices: Vec<usize> = (0..data.len()).collect();
    let stream = allday_ops::SeededRng::new(0);
    for chunk in indices.chunks(config.data.batch_size.max(1)) {
        let batch = load_batch(data, chunk, &stream, false, false, device)?;
        let (_, _, h, w) = batch.inputs[0].dims4()?;
        let depth = match predictor {
            Predictor::Networks { depth, .. } => Some(predict_depth(depth, &batch.inputs[0], config)?),
            Predictor::ConstantDepth | Predictor::LayoutPrior(_) | Predictor::Maps(_) => None,
        };
        for (row, &index) in chunk.iter().enumerate() {
            let Some(truth) = data.depth_truth(index)? else { continue };
            samples += 1;
            let name = data.condition(index).unwrap_or(condition).to_string();
            let entry = by_condition.entry(name).or_insert_with(|| (vec![Vec::new(); protocols().len()], 0));
            entry.1 += 1;
            let pred = predicted_plane(predictor, depth.as_ref(), (row, index), w, h)?;
            score_image(&mut entry.0, &truth, &pred, w, h)?;
        }
    }
    if samples == 0 {
        return Err(AlldayError::Invalid { arg: "data", reason: "no sample has depth ground truth".into() });
    }
    Ok(by_condition.into_iter().map(|(name, (errors, n))| (name, condition_result(n, errors, None))).collect())
}

/// The protocol name of KITTI's Eigen split (Velodyne ground truth).
pub const KITTI_EIGEN: &str = "KITTI Eigen: Garg crop, 1e-3 < d < 80 m, disparity upsampled";
/// The protocol name of KITTI's improved ground truth.
pub const KITTI_IMPROVED: &str = "KITTI improved ground truth: d > 0, disparity upsampled";

/// Evaluates `predictor` on a KITTI split with the ground truth `allday kitti ground-truth`
/// wrote, by Monodepth2's protocol at the truth's own resolution
/// ([`allday_eval::evaluate_kitti_image`]: the prediction's disparity upsampled, the Garg
/// crop for the Eigen split); samples without truth are skipped.
pub fn evaluate_kitti(
    predictor: Predictor<'_>,
    config: &Config,
    data: &KittiDataset,
    device: &Device,
) -> Result<Evaluation> {
    let mut errors: BTreeMap<&'static str, Vec<DepthErrors>> = BTreeMap::new();
    let mut samples = 0;
    let indices: Vec<usize> = (0..data.len()).collect();
    let stream = allday_ops::SeededRng::new(0);
    for chunk in indices.chunks(config.data.batch_size.max(1)) {
        let truths = chunk.iter().map(|&i| data.native_ground_truth(i)).collect::<std::result::Result<Vec<_>, _>>()?;
        if truths.iter().all(Option::is_none) {
            continue;
        }
        let batch = load_batch(data, chunk, &stream, false, false, device)?;
        let (_, _, h, w) = batch.inputs[0].dims4()?;
        let depth = match predictor {
            Predictor::Networks { depth, .. } => Some(predict_depth(depth, &batch.inputs[0], config)?),
            Predictor::ConstantDepth | Predictor::LayoutPrior(_) | Predictor::Maps(_) => None,
        };
        for (row, (&index, truth)) in chunk.iter().zip(truths).enumerate() {
            let Some((truth, kind)) = truth else { continue };
            samples += 1;
            let (dw, dh, disparity) = match predictor {
                Predictor::Maps(maps) => maps.disparity(index)?,
                _ => (
                    w,
                    h,
                    predicted_plane(predictor, depth.as_ref(), (row, index), w, h)?.iter().map(|d| 1.0 / d).collect(),
                ),
            };
            let gt = DepthMap::new(&truth.data, truth.width, truth.height, "truth")?;
            let name = match kind {
                KittiGroundTruth::Eigen => KITTI_EIGEN,
                KittiGroundTruth::Improved => KITTI_IMPROVED,
            };
            match evaluate_kitti_image(gt, DepthMap::new(&disparity, dw, dh, "pred")?, kind, true) {
                Ok(e) => errors.entry(name).or_default().push(e.errors),
                Err(allday_eval::EvalError::NoValidPixels { .. }) => {}
                Err(e) => return Err(e.into()),
            }
        }
    }
    if samples == 0 {
        return Err(AlldayError::Invalid {
            arg: "data",
            reason: format!(
                "no sample of the split has ground truth under {} (run `allday kitti ground-truth`)",
                crate::data::ground_truth_dir(&config.data.split_dir).display()
            ),
        });
    }
    let depth =
        errors.into_iter().filter_map(|(n, e)| DepthErrors::mean(&e).map(|m| (n.to_string(), m.into()))).collect();
    Ok(BTreeMap::from([("kitti".to_string(), ConditionResult { samples, depth, heads: None })]))
}

/// Evaluates `predictor` on every sample of `data` (a synthetic split), per condition.
pub fn evaluate_synth(
    predictor: Predictor<'_>,
    config: &Config,
    data: &SynthDataset,
    device: &Device,
) -> Result<Evaluation> {
    let protocols = protocols();
    let next = crate::session::offsets(config).iter().position(|&o| o == 1);
    let mut by_condition: BTreeMap<String, (Vec<Vec<DepthErrors>>, usize)> = BTreeMap::new();
    let mut heads: BTreeMap<String, HeadAccumulator> = BTreeMap::new();
    let indices: Vec<usize> = (0..data.len()).collect();
    let stream = allday_ops::SeededRng::new(0);
    for chunk in indices.chunks(config.data.batch_size.max(1)) {
        let batch = load_batch(data, chunk, &stream, false, false, device)?;
        let truths = chunk.iter().map(|&i| data.truth(i)).collect::<std::result::Result<Vec<_>, _>>()?;
        let (_, _, h, w) = batch.inputs[0].dims4()?;
        let depth = match predictor {
            Predictor::Networks { depth, .. } => Some(predict_depth(depth, &batch.inputs[0], config)?),
            Predictor::ConstantDepth | Predictor::LayoutPrior(_) | Predictor::Maps(_) => None,
        };
        for (row, &index) in chunk.iter().enumerate() {
            let condition = data.condition(index)?.to_string();
            let entry = by_condition.entry(condition).or_insert_with(|| (vec![Vec::new(); protocols.len()], 0));
            entry.1 += 1;
            let pred = predicted_plane(predictor, depth.as_ref(), (row, index), w, h)?;
            score_image(&mut entry.0, &truths[row].depth, &pred, w, h)?;
        }
        if let (Predictor::Networks { motion, .. }, Some(d), Some(next)) = (predictor, &depth, next) {
            let conditions = chunk
                .iter()
                .map(|&i| data.condition(i).map(str::to_string))
                .collect::<std::result::Result<Vec<_>, _>>()?;
            let motion_truths =
                chunk.iter().map(|&i| data.motion_truth(i)).collect::<std::result::Result<Vec<_>, _>>()?;
            accumulate_heads(&mut heads, &conditions, motion, d, &batch, next, &truths, &motion_truths)?;
        }
    }
    if by_condition.is_empty() {
        return Err(AlldayError::Invalid { arg: "data", reason: "the split holds no samples".into() });
    }
    let networks = matches!(predictor, Predictor::Networks { .. });
    by_condition
        .into_iter()
        .map(|(condition, (errors, samples))| {
            let h = networks.then(|| heads.remove(&condition).unwrap_or_default().finish()).transpose()?;
            Ok((condition, condition_result(samples, errors, h)))
        })
        .collect()
}

/// A Markdown report of several predictors' evaluations: one table per condition and
/// protocol, and the heads.
pub fn markdown(results: &[(&str, &Evaluation)]) -> String {
    let mut out = String::new();
    let conditions: std::collections::BTreeSet<&String> = results.iter().flat_map(|(_, e)| e.keys()).collect();
    let names = protocols().map(|(name, _)| name).into_iter().chain([KITTI_EIGEN, KITTI_IMPROVED]);
    for condition in conditions {
        for protocol in names.clone() {
            let rows: Vec<(&str, DepthErrors)> = results
                .iter()
                .filter_map(|(name, e)| Some((*name, e.get(condition)?.depth.get(protocol)?.to_errors())))
                .collect();
            if rows.is_empty() {
                continue;
            }
            let samples = results.iter().find_map(|(_, e)| e.get(condition)).map_or(0, |c| c.samples);
            out.push_str(&format!(
                "**{condition}** ({samples} test frames), {protocol}\n\n{}\n",
                markdown_table(&rows)
            ));
        }
        let heads: Vec<(&str, HeadMetrics)> =
            results.iter().filter_map(|(name, e)| Some((*name, e.get(condition)?.heads?))).collect();
        if !heads.is_empty() {
            let f = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.3}"));
            out.push_str(&format!(
                "**{condition}**, heads against truth\n\n| Model | Pearson(C, C*_img) | EPE rigid (px) | EPE rigid + residual (px) | AUROC moving | t_ate (m) | r_ate (rad) | t_ate, no motion (m) |\n|---|---:|---:|---:|---:|---:|---:|---:|\n"
            ));
            for (name, h) in heads {
                let (t_ate, r_ate) = match h.ate {
                    Some(a) => {
                        (format!("{:.4} ± {:.4}", a.t_mean, a.t_std), format!("{:.5} ± {:.5}", a.r_mean, a.r_std))
                    }
                    None => ("–".to_string(), "–".to_string()),
                };
                out.push_str(&format!(
                    "| {name} | {} | {} | {} | {} | {t_ate} | {r_ate} | {} |\n",
                    f(h.lighting_pearson),
                    f(h.rigid_epe),
                    f(h.total_epe),
                    f(h.moving_auroc),
                    f(h.ate_no_motion.map(|a| a.t_mean)),
                ));
            }
            out.push('\n');
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn external_maps_read_stacks_and_invert_disparity() {
        let scratch = tempfile::Builder::new().prefix("allday-maps-").tempdir().unwrap();
        let dir = scratch.path().to_path_buf();
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("disp.npy");
        // Two 2x2 disparity maps; a non-positive disparity means no depth.
        allday_geometry::npy::write_npy(&file, &[2, 2, 2], &[0.5, 0.25, 2.0, 0.0, 1.0, 1.0, 1.0, 1.0]).unwrap();
        let maps = ExternalMaps::read(&file, MapKind::Disparity, 2).unwrap();
        assert_eq!(maps.depth(0, 2, 2).unwrap(), [2.0, 4.0, 0.5, 0.0]);
        assert_eq!(ExternalMaps::read(&file, MapKind::Depth, 2).unwrap().depth(1, 2, 2).unwrap(), [1.0; 4]);
        let err = ExternalMaps::read(&file, MapKind::Depth, 3).unwrap_err().to_string();
        assert!(err.contains("disp.npy") && err.contains("2 maps for the split's 3 samples"), "{err}");
        allday_geometry::npy::write_npy(&file, &[4], &[1.0, f32::NAN, 1.0, 1.0]).unwrap();
        assert!(ExternalMaps::read(&file, MapKind::Depth, 1).unwrap_err().to_string().contains("shape [4]"));
        allday_geometry::npy::write_npy(&file, &[1, 2, 2], &[1.0, f32::NAN, 1.0, 1.0]).unwrap();
        assert!(ExternalMaps::read(&file, MapKind::Depth, 1).unwrap_err().to_string().contains("NaN"));
    }

    #[test]
    fn trajectory_error_pools_snippets_of_consecutive_runs() {
        let step = |k: u64| Isometry3::translation(0.0, 0.0, 1.0 + 0.01 * k as f64);
        // Sequence 0: frames 0..7 consecutive (6 motions), then a gap, then 2 motions;
        // sequence 1: 4 motions. Predictions are right up to a scale of 0.5.
        let mut motions = Vec::new();
        for (seq, frames) in [(0usize, 0u64..7), (0, 20..23), (1, 0..5)] {
            let ts: Vec<u64> = frames.collect();
            for w in ts.windows(2) {
                let gt = step(w[0]);
                let pred = Isometry3::from_parts((gt.translation.vector * 0.5).into(), gt.rotation);
                motions.push((seq, w[0], w[1], pred, gt));
            }
        }
        motions.reverse(); // any order
        let ate = trajectory_error(motions).unwrap().unwrap();
        // 6 motions give 3 snippets, 2 give none, 4 give 1.
        assert_eq!(ate.snippets, 4);
        assert!(ate.t_mean < 1e-12 && ate.r_mean < 1e-12);
        assert!(trajectory_error(Vec::new()).unwrap().is_none());
    }

    #[test]
    fn the_no_motion_reference_is_the_ate_of_standing_still() {
        // One run of 4 motions of 1 m along z: one 5-frame snippet at 0, 1, 2, 3, 4 m.
        // Standing still predicts 0 for every frame: t_ate = sqrt(0+1+4+9+16) / 5.
        let step = Isometry3::translation(0.0, 0.0, 1.0);
        let acc =
            HeadAccumulator { motions: (0..4u64).map(|t| (0, t, t + 1, step, step)).collect(), ..Default::default() };
        let heads = acc.finish().unwrap();
        assert!(heads.ate.unwrap().t_mean < 1e-12, "the exact prediction");
        let still = heads.ate_no_motion.unwrap();
        assert_eq!(still.snippets, 1);
        assert!((still.t_mean - 30f64.sqrt() / 5.0).abs() < 1e-12, "got {}", still.t_mean);
    }

    /// Three 2x1 "images" of depth truth; sample() is never called by the prior.
    struct Truths(Vec<Vec<f32>>);

    impl Dataset for Truths {
        fn len(&self) -> usize {
            self.0.len()
        }
        fn sample(&self, _: usize) -> std::result::Result<crate::data::Sample, crate::data::DataError> {
            unreachable!("the layout prior reads only depth truth")
        }
        fn depth_truth(&self, index: usize) -> std::result::Result<Option<Vec<f32>>, crate::data::DataError> {
            Ok(Some(self.0[index].clone()))
        }
    }

    #[test]
    fn the_layout_prior_is_the_per_pixel_median_of_valid_truth() {
        // Pixel 0: 4, 1, 9 -> 4. Pixel 1: only 7 is valid (0 and NaN are not) -> 7.
        let data = Truths(vec![vec![4.0, 0.0], vec![1.0, f32::NAN], vec![9.0, 7.0]]);
        assert_eq!(layout_prior(&data).unwrap(), vec![4.0, 7.0]);
        // A pixel never valid takes the median of the others (numpy's: 4 for 2 and 6).
        let data = Truths(vec![vec![2.0, 0.0, 6.0], vec![2.0, 0.0, 6.0]]);
        assert_eq!(layout_prior(&data).unwrap(), vec![2.0, 4.0, 6.0]);
        let ragged = Truths(vec![vec![1.0, 2.0], vec![1.0]]);
        assert!(layout_prior(&ragged).unwrap_err().to_string().contains("sample 1"));
        assert!(layout_prior(&Truths(Vec::new())).is_err());
    }

    #[test]
    fn auroc_and_pearson_on_known_cases() {
        assert_eq!(auroc(&[0.1, 0.2, 0.8, 0.9], &[false, false, true, true]), Some(1.0));
        assert_eq!(auroc(&[0.9, 0.8, 0.2, 0.1], &[false, false, true, true]), Some(0.0));
        assert_eq!(auroc(&[0.5, 0.5, 0.5, 0.5], &[false, true, false, true]), Some(0.5));
        // One inversion among 2 x 2 pairs.
        assert_eq!(auroc(&[0.1, 0.3, 0.2, 0.9], &[false, false, true, true]), Some(0.75));
        assert_eq!(auroc(&[0.1, 0.2], &[true, true]), None);
        let a = [1.0, 2.0, 3.0, 4.0];
        assert!((pearson(&a, &[2.0, 4.0, 6.0, 8.0]).unwrap() - 1.0).abs() < 1e-12);
        assert!((pearson(&a, &[8.0, 6.0, 4.0, 2.0]).unwrap() + 1.0).abs() < 1e-12);
        assert_eq!(pearson(&a, &[1.0; 4]), None);
    }
}
