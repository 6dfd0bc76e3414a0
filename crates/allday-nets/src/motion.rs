//! The paper's MotionNet: a 2-frame encoder reading a pair of frames, with the pose head
//! and the switchable residual-flow and lighting heads.

use crate::error::{NetsError, Result};
use crate::heads::{LightingDecoder, ResidualFlowDecoder};
use crate::params::Params;
use crate::pose::PoseDecoder;
use crate::resnet::{ResnetDepth, ResnetEncoder};
use allday_lighting::{LightingChange, LightingModel, LightingParams};
use allday_ops::{OpsError, check};
use candle_core::{DType, Device, Tensor};

/// Which heads a [`MotionNet`] has.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionNetConfig {
    /// Encoder depth.
    pub depth: ResnetDepth,
    /// Predict a residual flow (§3.3).
    pub residual_flow: bool,
    /// Predict a lighting change (§3.2), and which model.
    pub lighting: Option<LightingModel>,
    /// Bounds of the lighting parametrisation.
    pub lighting_params: LightingParams,
    /// The flow head predicts for both frames of the pair: the maps on the first frame's
    /// grid (the warp to the second, as always) and, in [`MotionOutput::reverse`], the
    /// maps on the second frame's grid (the warp to the first). Then one pass in temporal
    /// order serves either neighbour of a target, and the head never has to tell from the
    /// images which of its inputs is the target. Off: the paper's single set of maps.
    pub flow_both_directions: bool,
    /// The same for the lighting head.
    pub lighting_both_directions: bool,
    /// The lighting decoder reads every encoder level through skips instead of the
    /// deepest map alone (a deviation from the paper; off).
    pub lighting_skips: bool,
}

impl Default for MotionNetConfig {
    /// The paper's full model: ResNet-18, residual flow, affine lighting.
    fn default() -> Self {
        MotionNetConfig {
            depth: ResnetDepth::R18,
            residual_flow: true,
            lighting: Some(LightingModel::Affine),
            lighting_params: LightingParams::default(),
            flow_both_directions: false,
            lighting_both_directions: false,
            lighting_skips: false,
        }
    }
}

/// What the MotionNet predicts for one pair (a, b): the pose T_{b<-a} and the dense maps on
/// a's grid.
#[derive(Clone, Debug)]
pub struct MotionOutput {
    /// Axis-angle of T_{b<-a}, `[B,1,3]` (x0.01 applied).
    pub axisangle: Tensor,
    /// Translation of T_{b<-a}, `[B,1,3]`.
    pub translation: Tensor,
    /// Residual flow at scales 0..3, `[B,2,H/2^s,W/2^s]` in pixels of scale s, on a's grid.
    pub flow: Option<Vec<Tensor>>,
    /// The lighting change, full resolution, on a's grid (applied to b warped into a).
    pub lighting: Option<LightingChange>,
    /// The dense maps on b's grid, for warping a into b, of the heads that predict both
    /// directions ([`MotionNetConfig::flow_both_directions`], `lighting_both_directions`);
    /// `None` when neither does.
    pub reverse: Option<DenseMaps>,
}

/// The dense heads' maps on one frame's grid.
#[derive(Clone, Debug)]
pub struct DenseMaps {
    /// Residual flow at scales 0..3, `[B,2,H/2^s,W/2^s]` (when that head predicts it).
    pub flow: Option<Vec<Tensor>>,
    /// The lighting change, full resolution (when that head predicts it).
    pub lighting: Option<LightingChange>,
}

/// The paper's MotionNet. It reads `cat(I_a, I_b)` and predicts T_{b<-a}, with its flow
/// and lighting maps on the first frame's pixel grid. The caller chooses the order: the
/// trainer reads pairs in temporal order for the pose (Monodepth2's convention; the
/// previous frame's transform is inverted), so the pose never has to tell the direction
/// of motion from the order of its inputs; the dense heads either come from a second,
/// target-first pass, or, for a head that predicts both directions
/// ([`MotionNetConfig::flow_both_directions`]), from the same temporal-order pass.
/// Names: `encoder.*` (torchvision), `pose.net.*`, `flow.*`, `lighting.*`.
#[derive(Clone, Debug)]
pub struct MotionNet {
    params: Params,
    encoder: ResnetEncoder,
    pose: PoseDecoder,
    flow: Option<ResidualFlowDecoder>,
    lighting: Option<LightingDecoder>,
    flow_both_directions: bool,
    lighting_both_directions: bool,
}

impl MotionNet {
    /// A new network with the heads of `config`, initialised from `seed`.
    pub fn new(config: MotionNetConfig, device: &Device, seed: u64) -> Result<Self> {
        let (params, b) = Params::new(device, DType::F32);
        let enc = config.depth.channels();
        let encoder = ResnetEncoder::new(&b.pp("encoder"), config.depth, 2)?;
        let pose = PoseDecoder::new(&b.pp("pose"), enc[4], 1)?;
        let maps = |both: bool| if both { 2 } else { 1 };
        let flow = config
            .residual_flow
            .then(|| ResidualFlowDecoder::new(&b.pp("flow"), enc, maps(config.flow_both_directions)))
            .transpose()?;
        let lighting = config
            .lighting
            .map(|m| {
                let (b, maps) = (b.pp("lighting"), maps(config.lighting_both_directions));
                if config.lighting_skips {
                    LightingDecoder::with_skips(&b, enc, m, config.lighting_params, maps)
                } else {
                    LightingDecoder::new(&b, enc[4], m, config.lighting_params, maps)
                }
            })
            .transpose()?;
        params.initialise(seed)?;
        Ok(MotionNet {
            params,
            encoder,
            pose,
            flow,
            lighting,
            flow_both_directions: config.flow_both_directions && config.residual_flow,
            lighting_both_directions: config.lighting_both_directions && config.lighting.is_some(),
        })
    }

    /// Initialises the encoder from torchvision ResNet weights (conv1 repeated over the
    /// two frames and halved).
    pub fn load_torchvision_encoder(&self, path: impl AsRef<std::path::Path>) -> Result<()> {
        crate::checkpoint::load_torchvision(&self.params, "encoder.", 2, path)
    }

    /// Predicts T_{s<-t}, the residual flow and the lighting change for the pair
    /// (`target`, `source`), both `[B,3,H,W]` in [0, 1].
    pub fn forward(&self, target: &Tensor, source: &Tensor, train: bool) -> Result<MotionOutput> {
        let pair = Self::pair(target, source)?;
        if self.flow.is_some() || self.lighting.is_some() {
            self.encoder.check_decodable(&pair, "target")?;
        }
        let feats = self.encoder.forward(&pair, train)?;
        let (axisangle, translation) = self.pose_of(&feats[4], target.dim(0)?)?;
        let mut flows = self.flow.as_ref().map(|f| f.forward(&feats)).transpose()?;
        let mut lightings = self.lighting.as_ref().map(|l| l.forward(&feats)).transpose()?;
        let split =
            |f: &[Tensor], m: usize| -> Result<Vec<Tensor>> { f.iter().map(|t| Ok(t.narrow(1, 2 * m, 2)?)).collect() };
        let mut reverse = DenseMaps { flow: None, lighting: None };
        if self.flow_both_directions
            && let Some(f) = flows.take()
        {
            reverse.flow = Some(split(&f, 1)?);
            flows = Some(split(&f, 0)?);
        }
        if self.lighting_both_directions {
            reverse.lighting = lightings.as_mut().and_then(|l| l.pop());
        }
        let (flow, lighting) = (flows, lightings.and_then(|mut l| l.pop()));
        let reverse = (reverse.flow.is_some() || reverse.lighting.is_some()).then_some(reverse);
        Ok(MotionOutput { axisangle, translation, flow, lighting, reverse })
    }

    /// Only the pose of [`MotionNet::forward`] — axis-angle and translation of
    /// T_{second<-first}, `[B,1,3]` each — without running the dense heads.
    pub fn pose(&self, first: &Tensor, second: &Tensor, train: bool) -> Result<(Tensor, Tensor)> {
        let pair = Self::pair(first, second)?;
        let feats = self.encoder.forward(&pair, train)?;
        self.pose_of(&feats[4], first.dim(0)?)
    }

    fn pose_of(&self, deepest: &Tensor, b: usize) -> Result<(Tensor, Tensor)> {
        let (aa, t) = self.pose.forward(deepest)?;
        Ok((aa.reshape((b, 1, 3))?, t.reshape((b, 1, 3))?))
    }

    /// `cat(a, b)` along channels, after checking both are `[B,3,H,W]` of one shape.
    fn pair(a: &Tensor, b: &Tensor) -> Result<Tensor> {
        let d = check::tensor(a, "target", 4, "[B,3,H,W]")?;
        if d[1] != 3 {
            return Err(NetsError::invalid("target", format!("expected 3 channels, got {}", d[1])));
        }
        if b.dims() != d {
            return Err(OpsError::Shape {
                arg: "source",
                expected: format!("{d:?} (shape of `target`)"),
                got: b.dims().to_vec(),
            }
            .into());
        }
        Ok(Tensor::cat(&[a, b], 1)?)
    }

    /// Whether [`MotionNet::forward`]'s `reverse` holds the flow and the lighting change.
    pub fn both_directions(&self) -> (bool, bool) {
        (self.flow_both_directions, self.lighting_both_directions)
    }

    /// Whether the network has the residual-flow head and the lighting head.
    pub fn dense_heads(&self) -> (bool, bool) {
        (self.flow.is_some(), self.lighting.is_some())
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }
}
