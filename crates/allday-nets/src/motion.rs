//! The paper's MotionNet: a 2-frame encoder reading (target, source) with the pose head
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
}

impl Default for MotionNetConfig {
    /// The paper's full model: ResNet-18, residual flow, affine lighting.
    fn default() -> Self {
        MotionNetConfig {
            depth: ResnetDepth::R18,
            residual_flow: true,
            lighting: Some(LightingModel::Affine),
            lighting_params: LightingParams::default(),
        }
    }
}

/// What the MotionNet predicts for one (target, source) pair, all on the target's grid.
#[derive(Clone, Debug)]
pub struct MotionOutput {
    /// Axis-angle of T_{s<-t}, `[B,1,3]` (x0.01 applied).
    pub axisangle: Tensor,
    /// Translation of T_{s<-t}, `[B,1,3]`.
    pub translation: Tensor,
    /// Residual flow at scales 0..3, `[B,2,H/2^s,W/2^s]` in pixels of scale s.
    pub flow: Option<Vec<Tensor>>,
    /// The lighting change, full resolution.
    pub lighting: Option<LightingChange>,
}

/// The paper's MotionNet. It always reads `cat(I_t, I_s)`, target first, and predicts
/// T_{s<-t} directly for both sources, so its flow and lighting maps live on the target's
/// pixel grid. Names: `encoder.*` (torchvision), `pose.net.*`, `flow.*`, `lighting.*`.
#[derive(Clone, Debug)]
pub struct MotionNet {
    params: Params,
    encoder: ResnetEncoder,
    pose: PoseDecoder,
    flow: Option<ResidualFlowDecoder>,
    lighting: Option<LightingDecoder>,
}

impl MotionNet {
    /// A new network with the heads of `config`, initialised from `seed`.
    pub fn new(config: MotionNetConfig, device: &Device, seed: u64) -> Result<Self> {
        let (params, b) = Params::new(device, DType::F32);
        let enc = config.depth.channels();
        let encoder = ResnetEncoder::new(&b.pp("encoder"), config.depth, 2)?;
        let pose = PoseDecoder::new(&b.pp("pose"), enc[4], 1)?;
        let flow = config.residual_flow.then(|| ResidualFlowDecoder::new(&b.pp("flow"), enc)).transpose()?;
        let lighting = config
            .lighting
            .map(|m| LightingDecoder::new(&b.pp("lighting"), enc[4], m, config.lighting_params))
            .transpose()?;
        params.initialise(seed)?;
        Ok(MotionNet { params, encoder, pose, flow, lighting })
    }

    /// Initialises the encoder from torchvision ResNet weights (conv1 repeated over the
    /// two frames and halved).
    pub fn load_torchvision_encoder(&self, path: impl AsRef<std::path::Path>) -> Result<()> {
        crate::checkpoint::load_torchvision(&self.params, "encoder.", 2, path)
    }

    /// Predicts T_{s<-t}, the residual flow and the lighting change for the pair
    /// (`target`, `source`), both `[B,3,H,W]` in [0, 1].
    pub fn forward(&self, target: &Tensor, source: &Tensor, train: bool) -> Result<MotionOutput> {
        let d = check::tensor(target, "target", 4, "[B,3,H,W]")?;
        if d[1] != 3 {
            return Err(NetsError::invalid("target", format!("expected 3 channels, got {}", d[1])));
        }
        if source.dims() != d {
            return Err(OpsError::Shape {
                arg: "source",
                expected: format!("{d:?} (shape of `target`)"),
                got: source.dims().to_vec(),
            }
            .into());
        }
        let pair = Tensor::cat(&[target, source], 1)?;
        if self.flow.is_some() || self.lighting.is_some() {
            self.encoder.check_decodable(&pair, "target")?;
        }
        let feats = self.encoder.forward(&pair, train)?;
        let (aa, t) = self.pose.forward(&feats[4])?;
        let b = d[0];
        let flow = self.flow.as_ref().map(|f| f.forward(&feats)).transpose()?;
        let lighting = self.lighting.as_ref().map(|l| l.forward(&feats[4])).transpose()?;
        Ok(MotionOutput { axisangle: aa.reshape((b, 1, 3))?, translation: t.reshape((b, 1, 3))?, flow, lighting })
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }
}
