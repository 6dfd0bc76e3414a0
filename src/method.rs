//! The training loss of the paper, as docs/conventions.md states it: bidirectional
//! warping of the (denoised) loss images with the predicted depth and pose, the residual
//! flow added to the rigid reprojection, the lighting transform, the per-pixel minimum
//! with auto-masking over all 4 scales, edge-aware smoothness and flow sparsity.

use crate::config::{Config, LightingMode};
use crate::error::{AlldayError, Result};
use allday_geometry::{Padding, reconstruct, transformation_from_parameters};
use allday_nets::{DenseMaps, DepthNet, MotionNet, disp_to_depth};
use allday_ops::{SeededRng, resize_bilinear};
use allday_photometric::{
    edge_aware_second_order_smoothness, edge_aware_smoothness, invalid_to_infinity, mean_of_finite, min_reprojection,
    photometric_error,
};
use candle_core::Tensor;

/// One batch as the loss needs it. Network inputs may be colour-jittered; the loss images
/// are the un-jittered (and, with the denoising repair, denoised) frames.
pub struct Batch<'a> {
    /// Target frame for the networks, `[B,3,H,W]`.
    pub target_input: &'a Tensor,
    /// Source frames for the networks (t-1, t+1).
    pub source_inputs: &'a [Tensor],
    /// Each source's frame offset from the target (-1, +1): its temporal side.
    pub source_offsets: &'a [i32],
    /// Target frame for the loss.
    pub target_loss: &'a Tensor,
    /// Source frames for the loss, same order.
    pub source_loss: &'a [Tensor],
    /// Intrinsics `[B,3,3]` at the input resolution.
    pub k: &'a Tensor,
    /// Their inverse.
    pub inv_k: &'a Tensor,
}

impl<'a> Batch<'a> {
    /// A batch whose network inputs are also its loss images (no jitter, no denoising).
    pub fn same_frames(
        target: &'a Tensor,
        sources: &'a [Tensor],
        source_offsets: &'a [i32],
        k: &'a Tensor,
        inv_k: &'a Tensor,
    ) -> Self {
        Batch {
            target_input: target,
            source_inputs: sources,
            source_offsets,
            target_loss: target,
            source_loss: sources,
            k,
            inv_k,
        }
    }
}

/// The loss and its parts (the parts as plain numbers for logging).
pub struct Losses {
    /// What to differentiate.
    pub total: Tensor,
    /// Photometric term, averaged over scales.
    pub photometric: f64,
    /// Smoothness term (weighted), averaged over scales.
    pub smoothness: f64,
    /// Sparsity term (weighted).
    pub sparsity: f64,
}

/// What the motion network says about one source: the ego-motion and the dense heads.
pub struct SourceMotion {
    /// T_{s<-t} `[B,4,4]`: carries target camera points into the source camera.
    pub pose: Tensor,
    /// Residual flow on the target's grid, per scale (when the network has the head).
    pub flow: Option<Vec<Tensor>>,
    /// Lighting change on the target's grid (when the network has the head).
    pub lighting: Option<allday_lighting::LightingChange>,
}

/// The motion from `target` to the source `offset` frames away, with Monodepth2's pose
/// convention: the network reads the pair in temporal order, and a previous frame's
/// transform is inverted. Fed (target, source) for both neighbours, the pose has to infer
/// the direction of motion from the input order alone; it did not learn to, and the two
/// sources' translation gradients cancelled (issue 22). The dense heads (`dense`) stay on
/// the target's grid: for a later source they come from the same pass; for an earlier one
/// a head that predicts both directions ([`allday_nets::MotionNetConfig`]) gives its maps
/// for the temporal-order pass's second frame, and the others come from a second,
/// target-first pass.
pub fn motion_to_source(
    motion: &MotionNet,
    target: &Tensor,
    source: &Tensor,
    offset: i32,
    dense: bool,
    train: bool,
) -> Result<SourceMotion> {
    let pose = |(aa, t): (Tensor, Tensor), invert: bool| -> Result<Tensor> {
        Ok(transformation_from_parameters(&aa.squeeze(1)?, &t.squeeze(1)?, invert)?)
    };
    match offset {
        0 => Err(AlldayError::Invalid {
            arg: "source_offsets",
            reason: "a source cannot be the target (offset 0)".into(),
        }),
        o if o > 0 => {
            let m = motion.forward(target, source, train)?;
            Ok(SourceMotion { pose: pose((m.axisangle, m.translation), false)?, flow: m.flow, lighting: m.lighting })
        }
        _ => {
            let (two_way_flow, two_way_lighting) = motion.both_directions();
            if !dense || !(two_way_flow || two_way_lighting) {
                let pose = pose(motion.pose(source, target, train)?, true)?;
                let (flow, lighting) = if dense {
                    let m = motion.forward(target, source, train)?;
                    (m.flow, m.lighting)
                } else {
                    (None, None)
                };
                return Ok(SourceMotion { pose, flow, lighting });
            }
            let m = motion.forward(source, target, train)?;
            let pose = pose((m.axisangle, m.translation), true)?;
            let reverse = m.reverse.unwrap_or(DenseMaps { flow: None, lighting: None });
            let (has_flow, has_lighting) = motion.dense_heads();
            let (mut flow, mut lighting) = (reverse.flow, reverse.lighting);
            if (has_flow && flow.is_none()) || (has_lighting && lighting.is_none()) {
                let first = motion.forward(target, source, train)?;
                flow = flow.or(first.flow);
                lighting = lighting.or(first.lighting);
            }
            Ok(SourceMotion { pose, flow, lighting })
        }
    }
}

/// The paper's loss for `batch` with the repairs `config` switches on; `train` selects
/// batch statistics (and their running update) over the running statistics.
pub fn training_loss(
    depth_net: &DepthNet,
    motion: &MotionNet,
    batch: &Batch,
    config: &Config,
    rng: &mut SeededRng,
    train: bool,
) -> Result<Losses> {
    let (_, _, h, w) = batch.target_input.dims4()?;
    let sources = batch.source_inputs.len();
    if batch.source_loss.len() != sources || batch.source_offsets.len() != sources || sources == 0 {
        return Err(AlldayError::Invalid {
            arg: "batch",
            reason: "need one loss image and one offset per source, and at least one source".into(),
        });
    }
    let masked = config.loss.in_bounds_mask;
    let disps = depth_net.forward(batch.target_input, train)?;
    // A diverged network (or a NaN in the input) gives non-finite disparities, which the
    // geometry would reject as bad input; here they make a non-finite loss instead, so
    // that the trainer skips and counts the step (one host read for all scales).
    let probe = disps.iter().map(|d| d.sum_all()).collect::<std::result::Result<Vec<_>, _>>()?;
    if !Tensor::stack(&probe, 0)?.sum_all()?.to_dtype(candle_core::DType::F64)?.to_scalar::<f64>()?.is_finite() {
        return Ok(Losses {
            total: Tensor::new(f32::NAN, batch.target_input.device())?.to_dtype(batch.target_input.dtype())?,
            photometric: f64::NAN,
            smoothness: f64::NAN,
            sparsity: f64::NAN,
        });
    }
    let dense = config.repairs.residual_flow || config.repairs.lighting != LightingMode::Off;
    let motions = batch
        .source_inputs
        .iter()
        .zip(batch.source_offsets)
        .map(|(s, &offset)| motion_to_source(motion, batch.target_input, s, offset, dense, train))
        .collect::<Result<Vec<_>>>()?;
    // The unwarped sources' errors (auto-masking) are the same at every scale: computed
    // once, where Monodepth2 recomputes them per scale. Their noise is drawn per scale.
    let identity = if config.repairs.auto_masking {
        batch
            .source_loss
            .iter()
            .map(|src| photometric_error(src, batch.target_loss, config.loss.ssim_weight))
            .collect::<std::result::Result<Vec<_>, _>>()?
    } else {
        Vec::new()
    };
    let (mut photometric, mut smoothness, mut lighting_fit) = (Vec::new(), Vec::new(), Vec::new());
    let scales = config.model.scales.min(disps.len());
    for (s, disp) in disps.iter().take(scales).enumerate() {
        let full = resize_bilinear(disp, h, w)?;
        let depth = disp_to_depth(&full, config.model.min_depth, config.model.max_depth)?;
        let mut reprojection = Vec::new();
        for (m, source) in motions.iter().zip(batch.source_loss) {
            let pose = &m.pose;
            let flow = match (&m.flow, config.repairs.residual_flow) {
                // reconstruct takes the offset as [B,H,W,2], pixels, x first.
                (Some(f), true) => Some(allday_flow::upsample_flow(&f[s], h, w)?.permute((0, 2, 3, 1))?),
                _ => None,
            };
            let padding = if masked { Padding::Zeros } else { Padding::Border };
            let rec = reconstruct(source, &depth, batch.k, batch.inv_k, pose, flow.as_ref(), padding)?;
            let warped = match (&m.lighting, config.repairs.lighting) {
                (Some(l), mode) if mode != LightingMode::Off => {
                    if s == 0 && config.loss.lighting_fit > 0.0 {
                        // The head's own fit: every in-bounds pixel, the geometry detached.
                        let fit = photometric_error(
                            &l.apply(&rec.image.detach())?,
                            batch.target_loss,
                            config.loss.ssim_weight,
                        )?;
                        lighting_fit.push(mean_of_finite(&invalid_to_infinity(&fit, &rec.mask)?)?);
                    }
                    l.apply(&rec.image)?
                }
                _ => rec.image,
            };
            let error = photometric_error(&warped, batch.target_loss, config.loss.ssim_weight)?;
            reprojection.push(if masked { invalid_to_infinity(&error, &rec.mask)? } else { error });
        }
        let min = min_reprojection(&reprojection, &identity, rng)?;
        photometric.push(mean_of_finite(&min.loss)?);
        let (dh, dw) = (disp.dim(2)?, disp.dim(3)?);
        let image_s = if s == 0 { batch.target_loss.clone() } else { resize_bilinear(batch.target_loss, dh, dw)? };
        let normalised = disp.broadcast_div(&disp.mean_keepdim(2)?.mean_keepdim(3)?)?;
        let smooth = match config.loss.smoothness_order {
            2 => edge_aware_second_order_smoothness(&normalised, &image_s)?,
            _ => edge_aware_smoothness(&normalised, &image_s)?,
        };
        let smooth = (smooth * (config.loss.smoothness / 2f64.powi(s as i32)))?;
        smoothness.push(smooth);
    }
    let n = photometric.len() as f64;
    let photo = (Tensor::stack(&photometric, 0)?.sum_all()? / n)?;
    let smooth = (Tensor::stack(&smoothness, 0)?.sum_all()? / n)?;
    let mut total = (&photo + &smooth)?;
    if !lighting_fit.is_empty() {
        let n = lighting_fit.len() as f64;
        total = (total + (Tensor::stack(&lighting_fit, 0)?.sum_all()? * (config.loss.lighting_fit / n))?)?;
    }
    let mut sparsity = 0.0;
    if config.repairs.residual_flow {
        for m in &motions {
            if let Some(f) = &m.flow {
                let reduction = config.loss.sparsity_reduction.into();
                let l = (allday_flow::sparsity_loss_reduced(f, reduction)? * config.loss.sparsity)?;
                sparsity += l.to_scalar::<f32>()? as f64;
                total = (total + l)?;
            }
        }
    }
    Ok(Losses {
        photometric: photo.to_scalar::<f32>()? as f64,
        smoothness: smooth.to_scalar::<f32>()? as f64,
        sparsity,
        total,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use allday_geometry::Intrinsics;
    use allday_geometry::IntrinsicsTensors;
    use allday_nets::{MotionNetConfig, ResnetDepth};
    use allday_ops::RandomTensors;
    use candle_core::{DType, Device};

    fn grads_of(prefix: &str, motion: &MotionNet, grads: &candle_core::backprop::GradStore) -> f64 {
        motion
            .params()
            .named()
            .iter()
            .filter(|(k, _)| k.starts_with(prefix))
            .filter_map(|(_, v)| grads.get(v.as_tensor()))
            .map(|g| g.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() as f64)
            .sum()
    }

    /// A `[1,3,H,W]` target, its two sources (t-1, t+1) and intrinsics (f = 50 px).
    struct Frames {
        target: Tensor,
        sources: [Tensor; 2],
        k: Tensor,
        inv_k: Tensor,
    }

    impl Frames {
        fn new(target: Tensor, sources: [Tensor; 2]) -> Self {
            let (_, _, h, w) = target.dims4().unwrap();
            let k = Intrinsics::new(50.0, 50.0, (w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0, w, h).unwrap();
            let dev = target.device().clone();
            Frames { k: k.to_tensor(1, &dev).unwrap(), inv_k: k.inverse_to_tensor(1, &dev).unwrap(), target, sources }
        }

        /// The same frames as network inputs and loss images.
        fn batch(&self) -> Batch<'_> {
            Batch::same_frames(&self.target, &self.sources, &[-1, 1], &self.k, &self.inv_k)
        }
    }

    fn close(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap()
    }

    #[test]
    fn the_pose_reads_pairs_in_temporal_order_and_dense_heads_target_first() {
        // Issue 22: with (target, source) for both neighbours the pose never learned the
        // direction of motion. This pins Monodepth2's convention: the earlier frame first,
        // the previous source's transform inverted; the heads on the target's grid.
        let dev = Device::Cpu;
        let (h, w) = (64, 64);
        let mut rng = SeededRng::new(5);
        let img = |rng: &mut SeededRng| rng.uniform((2, 3, h, w), 0.0, 1.0, DType::F32, &dev).unwrap();
        let (prev, target, next) = (img(&mut rng), img(&mut rng), img(&mut rng));
        let motion = MotionNet::new(MotionNetConfig::default(), &dev, 9).unwrap();
        let pose_of = |a: &Tensor, b: &Tensor, invert: bool| {
            let (aa, t) = motion.pose(a, b, false).unwrap();
            transformation_from_parameters(&aa.squeeze(1).unwrap(), &t.squeeze(1).unwrap(), invert).unwrap()
        };
        let earlier = motion_to_source(&motion, &target, &prev, -1, true, false).unwrap();
        let later = motion_to_source(&motion, &target, &next, 1, true, false).unwrap();
        assert!(close(&earlier.pose, &pose_of(&prev, &target, true)) < 1e-6, "t-1: not inv(T(prev, target))");
        assert!(close(&later.pose, &pose_of(&target, &next, false)) < 1e-6, "t+1: not T(target, next)");
        // The reverted convention is distinguishable: (target, prev) gives another pose.
        assert!(close(&earlier.pose, &pose_of(&target, &prev, false)) > 1e-6);
        let heads = motion.forward(&target, &prev, false).unwrap();
        let (flow, light) = (earlier.flow.unwrap(), earlier.lighting.unwrap());
        assert_eq!(close(&flow[0], &heads.flow.unwrap()[0]), 0.0, "t-1 flow is not target-first");
        assert_eq!(close(&light.contrast, &heads.lighting.unwrap().contrast), 0.0, "t-1 lighting is not target-first");
        let bare = motion_to_source(&motion, &target, &prev, -1, false, false).unwrap();
        assert!(bare.flow.is_none() && bare.lighting.is_none());
        assert!(motion_to_source(&motion, &target, &prev, 0, true, false).is_err());
    }

    #[test]
    fn a_two_way_head_serves_the_previous_frame_from_its_temporal_order_pass() {
        // One pass (prev, target) gives the inverted pose and the two-way head's map on its
        // second frame's grid; the next frame's pass (target, next) its first-grid maps.
        let dev = Device::Cpu;
        let (h, w) = (64, 64);
        let mut rng = SeededRng::new(6);
        let img = |rng: &mut SeededRng| rng.uniform((2, 3, h, w), 0.0, 1.0, DType::F32, &dev).unwrap();
        let (prev, target, next) = (img(&mut rng), img(&mut rng), img(&mut rng));
        // The lighting head two-way, the flow head target-first.
        let config = MotionNetConfig { lighting_both_directions: true, ..Default::default() };
        let motion = MotionNet::new(config, &dev, 9).unwrap();
        // Off the zero initialisation, so the two directions' maps differ.
        for (name, v) in motion.params().named() {
            if name.starts_with("lighting.out") || name.starts_with("flow.out") {
                let noise = SeededRng::new(name.len() as u64).uniform(v.dims(), -0.05, 0.05, DType::F32, &dev).unwrap();
                v.set(&noise).unwrap();
            }
        }
        let earlier = motion_to_source(&motion, &target, &prev, -1, true, false).unwrap();
        let later = motion_to_source(&motion, &target, &next, 1, true, false).unwrap();
        let pass = motion.forward(&prev, &target, false).unwrap();
        let expected_pose = transformation_from_parameters(
            &pass.axisangle.squeeze(1).unwrap(),
            &pass.translation.squeeze(1).unwrap(),
            true,
        )
        .unwrap();
        assert!(close(&earlier.pose, &expected_pose) < 1e-6, "t-1: not inv(T(prev, target))");
        let reverse = pass.reverse.unwrap();
        assert!(reverse.flow.is_none(), "the flow head is target-first");
        let (flow, light) = (earlier.flow.unwrap(), earlier.lighting.unwrap());
        assert_eq!(flow[0].dims(), &[2, 2, h, w]);
        let target_first = motion.forward(&target, &prev, false).unwrap();
        assert_eq!(close(&flow[3], &target_first.flow.unwrap()[3]), 0.0, "t-1 flow is not target-first");
        assert_eq!(close(&light.contrast, &reverse.lighting.unwrap().contrast), 0.0, "t-1 C: not the second grid's");
        assert!(close(&light.contrast, &pass.lighting.unwrap().contrast) > 1e-4, "the two grids' maps coincide");
        let forward = motion.forward(&target, &next, false).unwrap();
        assert_eq!(close(&later.lighting.unwrap().contrast, &forward.lighting.unwrap().contrast), 0.0);
        assert_eq!(close(&later.flow.unwrap()[0], &forward.flow.unwrap()[0]), 0.0);
    }

    #[test]
    fn the_lighting_fit_reaches_the_head_where_auto_masking_does_not_and_leaves_depth_alone() {
        // Sources identical to the target: the unwarped source wins every pixel, so the
        // main term sends the lighting head nothing (the night road's deadlock, issue 22).
        let dev = Device::Cpu;
        let (h, w) = (64, 64);
        let t = SeededRng::new(4).uniform((1, 3, h, w), 0.0, 1.0, DType::F32, &dev).unwrap();
        let frames = Frames::new(t.clone(), [t.clone(), t]);
        let batch = frames.batch();
        let depth = DepthNet::new(ResnetDepth::R18, &dev, 1).unwrap();
        let motion = MotionNet::new(MotionNetConfig::default(), &dev, 2).unwrap();
        // Move the lighting head off its exact identity so its fit has a gradient.
        for (name, v) in motion.params().named() {
            if name.starts_with("lighting.out") {
                v.set(&(v.as_tensor().ones_like().unwrap() * 0.05).unwrap()).unwrap();
            }
        }
        let run = |fit: f64| {
            let mut config = Config::preset("full").unwrap();
            config.loss.lighting_fit = fit;
            let losses = training_loss(&depth, &motion, &batch, &config, &mut SeededRng::new(7), true).unwrap();
            let grads = losses.total.backward().unwrap();
            let depth_grad: f64 = depth
                .params()
                .named()
                .iter()
                .filter_map(|(_, v)| grads.get(v.as_tensor()))
                .map(|g| g.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() as f64)
                .sum();
            (grads_of("lighting", &motion, &grads), depth_grad)
        };
        let ((light_off, depth_off), (light_on, depth_on)) = (run(0.0), run(1.0));
        assert_eq!(light_off, 0.0, "auto-masking let the main term reach the head");
        assert!(light_on > 0.0, "the fit sends the head no gradient");
        assert!(
            (depth_on - depth_off).abs() <= 1e-6 * depth_off.max(1e-12),
            "the fit moved depth: {depth_off} vs {depth_on}"
        );
    }

    #[test]
    fn repairs_switch_the_computation_and_heads_learn_only_when_on() {
        let dev = Device::Cpu;
        let (h, w) = (64, 64);
        let mut rng = SeededRng::new(3);
        let img = |rng: &mut SeededRng| rng.uniform((1, 3, h, w), 0.0, 1.0, DType::F32, &dev).unwrap();
        let (t, a, b) = (img(&mut rng), img(&mut rng), img(&mut rng));
        let frames = Frames::new(t, [a, b]);
        let batch = frames.batch();
        let depth = DepthNet::new(ResnetDepth::R18, &dev, 1).unwrap();
        let motion = MotionNet::new(MotionNetConfig::default(), &dev, 2).unwrap();
        let mut totals = Vec::new();
        for preset in ["full", "baseline"] {
            let config = Config::preset(preset).unwrap();
            let losses = training_loss(&depth, &motion, &batch, &config, &mut SeededRng::new(7), true).unwrap();
            let total = losses.total.to_scalar::<f32>().unwrap();
            assert!(total.is_finite() && losses.photometric > 0.0 && losses.smoothness >= 0.0, "{preset}: {total}");
            let grads = losses.total.backward().unwrap();
            let (light, flow) = (grads_of("lighting", &motion, &grads), grads_of("flow", &motion, &grads));
            if preset == "full" {
                assert!(light > 0.0 && flow > 0.0, "full: heads get no gradient ({light}, {flow})");
                assert!(losses.sparsity >= 0.0);
            } else {
                assert_eq!((light, flow), (0.0, 0.0), "baseline: heads must not learn");
                assert_eq!(losses.sparsity, 0.0);
            }
            totals.push(total);
        }
        // The heads start as the identity (zero flow, C = 1, B = 0), so the full model starts
        // exactly where the baseline does; only their gradients differ.
        assert!((totals[0] - totals[1]).abs() < 1e-4, "full {} vs baseline {}", totals[0], totals[1]);
    }
}
