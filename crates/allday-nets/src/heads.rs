//! The paper's two extra heads on the MotionNet: the residual-flow decoder (§3.3) and the
//! lighting-change decoder (§3.2). Both end in a zero-initialised layer, so an untrained
//! head is exactly a no-op: zero flow (pure rigid reprojection) and the identity lighting
//! transform.

use crate::depth::DECODER_CHANNELS;
use crate::error::{NetsError, Result};
use crate::layers::{Conv, Conv3x3, ConvBlock, ConvInit};
use crate::params::Builder;
use allday_lighting::{LightingChange, LightingModel, LightingParams, lighting_from_raw};
use allday_ops::{resize_bilinear, upsample_nearest};
use candle_core::{DType, Tensor};

/// Residual-flow decoder: a Monodepth2-style up-convolution path over the MotionNet
/// encoder's features with skips, and at each scale s = 3..0 a refinement in the spirit
/// of Li et al. 2021 — the coarser flow upsampled (x2 in value: pixels of its own scale),
/// concatenated with the decoder features, a ConvBlock, and a zero-initialised 1x1 conv
/// whose output is added to the upsampled flow. Outputs `[B,2,H/2^s,W/2^s]` in pixels of
/// scale s. Names: `up.{i}.{0,1}.conv.conv.*`, `refine.{s}.conv.conv.*`, `out.{s}.*`.
#[derive(Clone, Debug)]
pub struct ResidualFlowDecoder {
    upconvs: Vec<[ConvBlock; 2]>, // index 4 - i
    refine: Vec<ConvBlock>,       // index s
    out: Vec<Conv>,               // index s
}

impl ResidualFlowDecoder {
    /// Builds the decoder under `b` for encoder feature channels `enc`.
    pub fn new(b: &Builder, enc: [usize; 5]) -> Result<Self> {
        let mut upconvs = Vec::new();
        for i in (0..5).rev() {
            let cin0 = if i == 4 { enc[4] } else { DECODER_CHANNELS[i + 1] };
            let cin1 = DECODER_CHANNELS[i] + if i > 0 { enc[i - 1] } else { 0 };
            let up = b.pp("up").pp(i);
            upconvs.push([
                ConvBlock::new(&up.pp(0), cin0, DECODER_CHANNELS[i])?,
                ConvBlock::new(&up.pp(1), cin1, DECODER_CHANNELS[i])?,
            ]);
        }
        let refine = (0..4)
            .map(|s| ConvBlock::new(&b.pp("refine").pp(s), DECODER_CHANNELS[s] + 2, DECODER_CHANNELS[s]))
            .collect::<Result<_>>()?;
        let out = (0..4)
            .map(|s| Conv::new(&b.pp("out").pp(s), DECODER_CHANNELS[s], 2, 1, 1, 0, true, ConvInit::Zero))
            .collect::<Result<_>>()?;
        Ok(ResidualFlowDecoder { upconvs, refine, out })
    }

    /// Residual flows at scales 0..3 from the encoder's five feature maps.
    pub fn forward(&self, feats: &[Tensor]) -> Result<Vec<Tensor>> {
        if feats.len() != 5 {
            return Err(NetsError::invalid("feats", format!("need the 5 encoder feature maps, got {}", feats.len())));
        }
        let mut x = feats[4].clone();
        let mut flows: Vec<Tensor> = Vec::with_capacity(4);
        let mut coarser: Option<Tensor> = None;
        for i in (0..5).rev() {
            let [c0, c1] = &self.upconvs[4 - i];
            x = upsample_nearest(&c0.forward(&x)?, 2)?;
            if i > 0 {
                x = Tensor::cat(&[&x, &feats[i - 1]], 1)?;
            }
            x = c1.forward(&x)?;
            if i < 4 {
                let (b, _, h, w) = x.dims4()?;
                let up = match &coarser {
                    Some(f) => (resize_bilinear(f, h, w)? * 2.0)?,
                    None => Tensor::zeros((b, 2, h, w), DType::F32, x.device())?,
                };
                let r = self.refine[i].forward(&Tensor::cat(&[&x, &up], 1)?)?;
                let flow = (up + self.out[i].forward(&r)?)?;
                coarser = Some(flow.clone());
                flows.push(flow);
            }
        }
        flows.reverse(); // scales 0..3
        Ok(flows)
    }
}

/// Lighting-change decoder: reads only the deepest MotionNet feature map (as the paper
/// specifies) and upsamples by itself through Monodepth2-style up-convolutions without
/// skips to one full-resolution map per pair; a zero-initialised `Conv3x3` gives the raw
/// contrast (and brightness) channels, mapped to `(C, B)` by `allday-lighting`.
/// One full-resolution map is applied at every loss scale, since every scale's loss is
/// computed at full resolution. Names: `up.{i}.{0,1}.conv.conv.*`, `out.conv.*`.
#[derive(Clone, Debug)]
pub struct LightingDecoder {
    upconvs: Vec<[ConvBlock; 2]>,
    out: Conv3x3,
    model: LightingModel,
    params: LightingParams,
}

impl LightingDecoder {
    /// Builds the decoder under `b` for deepest features of `enc_channels` channels.
    pub fn new(b: &Builder, enc_channels: usize, model: LightingModel, params: LightingParams) -> Result<Self> {
        let mut upconvs = Vec::new();
        for i in (0..5).rev() {
            let cin0 = if i == 4 { enc_channels } else { DECODER_CHANNELS[i + 1] };
            let up = b.pp("up").pp(i);
            upconvs.push([
                ConvBlock::new(&up.pp(0), cin0, DECODER_CHANNELS[i])?,
                ConvBlock::new(&up.pp(1), DECODER_CHANNELS[i], DECODER_CHANNELS[i])?,
            ]);
        }
        let out = Conv3x3::new(&b.pp("out"), DECODER_CHANNELS[0], model.channels(), ConvInit::Zero)?;
        Ok(LightingDecoder { upconvs, out, model, params })
    }

    /// The raw output `[B,K,H,W]` (K = 1 scale-only, 2 affine) at the input resolution.
    pub fn forward_raw(&self, last: &Tensor) -> Result<Tensor> {
        let mut x = last.clone();
        for [c0, c1] in &self.upconvs {
            x = c1.forward(&upsample_nearest(&c0.forward(&x)?, 2)?)?;
        }
        self.out.forward(&x)
    }

    /// The lighting change `(C, B)` predicted from the deepest feature map.
    pub fn forward(&self, last: &Tensor) -> Result<LightingChange> {
        Ok(lighting_from_raw(&self.forward_raw(last)?, self.model, self.params)?)
    }
}
