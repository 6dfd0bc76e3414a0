//! The paper's two extra heads on the MotionNet: the residual-flow decoder (§3.3) and the
//! lighting-change decoder (§3.2). Both end in a zero-initialised layer, so an untrained
//! head is exactly a no-op: zero flow (pure rigid reprojection) and the identity lighting
//! transform.

use crate::depth::DECODER_CHANNELS;
use crate::error::{NetsError, Result};
use crate::layers::{Conv, Conv3x3, ConvBlock, ConvInit, UpconvStack};
use crate::params::Builder;
use allday_lighting::{LightingChange, LightingModel, LightingParams, lighting_from_raw};
use allday_ops::resize_bilinear;
use candle_core::Tensor;

/// Residual-flow decoder: a Monodepth2-style up-convolution path over the MotionNet
/// encoder's features with skips, and at each scale s = 3..0 a refinement in the spirit
/// of Li et al. 2021 — the coarser flow upsampled (x2 in value: pixels of its own scale),
/// concatenated with the decoder features, a ConvBlock, and a zero-initialised 1x1 conv
/// whose output is added to the upsampled flow. Outputs `[B,2M,H/2^s,W/2^s]` in pixels of
/// scale s, for `M` maps (one per direction the MotionNet predicts, [`MotionNetConfig`]'s
/// `both_directions`): channels `2m..2m+2` are map m.
/// Names: `up.{i}.{0,1}.conv.conv.*`, `refine.{s}.conv.conv.*`, `out.{s}.*`.
///
/// [`MotionNetConfig`]: crate::MotionNetConfig
#[derive(Clone, Debug)]
pub struct ResidualFlowDecoder {
    upconvs: UpconvStack,
    refine: Vec<ConvBlock>, // index s
    out: Vec<Conv>,         // index s
    maps: usize,
}

impl ResidualFlowDecoder {
    /// Builds the decoder under `b` for encoder feature channels `enc`, predicting `maps`
    /// flow maps (1 or 2).
    pub fn new(b: &Builder, enc: [usize; 5], maps: usize) -> Result<Self> {
        check_maps(maps)?;
        let upconvs = UpconvStack::new(b, enc, true, |i, j| format!("up.{i}.{j}"))?;
        let refine = (0..4)
            .map(|s| ConvBlock::new(&b.pp("refine").pp(s), DECODER_CHANNELS[s] + 2 * maps, DECODER_CHANNELS[s]))
            .collect::<std::result::Result<_, _>>()?;
        let out = (0..4)
            .map(|s| Conv::new(&b.pp("out").pp(s), DECODER_CHANNELS[s], 2 * maps, 1, 1, 0, true, ConvInit::Zero))
            .collect::<std::result::Result<_, _>>()?;
        Ok(ResidualFlowDecoder { upconvs, refine, out, maps })
    }

    /// Residual flows at scales 0..3 from the encoder's five feature maps, `[B,2M,h,w]`.
    pub fn forward(&self, feats: &[Tensor]) -> Result<Vec<Tensor>> {
        let mut flows: Vec<Tensor> = Vec::with_capacity(4);
        self.upconvs.forward(feats, |i, x| {
            if i == 4 {
                return Ok(());
            }
            let (b, _, h, w) = x.dims4()?;
            let up = match flows.last() {
                Some(f) => (resize_bilinear(f, h, w)? * 2.0)?,
                None => Tensor::zeros((b, 2 * self.maps, h, w), x.dtype(), x.device())?,
            };
            let r = self.refine[i].forward(&Tensor::cat(&[x, &up], 1)?)?;
            flows.push((up + self.out[i].forward(&r)?)?);
            Ok(())
        })?;
        flows.reverse(); // scales 0..3
        Ok(flows)
    }
}

/// Lighting-change decoder: reads only the deepest MotionNet feature map (as the paper
/// specifies) and upsamples by itself through Monodepth2-style up-convolutions without
/// skips to one full-resolution map per pair; a zero-initialised `Conv3x3` gives the raw
/// contrast (and brightness) channels, mapped to `(C, B)` by `allday-lighting`.
/// One full-resolution map is applied at every loss scale, since every scale's loss is
/// computed at full resolution. With `maps = 2` (both directions) the raw output holds
/// two changes, channels `K m..K (m+1)` for map m. Names: `up.{i}.{0,1}.conv.conv.*`,
/// `out.conv.*`.
#[derive(Clone, Debug)]
pub struct LightingDecoder {
    upconvs: UpconvStack,
    out: Conv3x3,
    model: LightingModel,
    params: LightingParams,
    maps: usize,
    skips: bool,
}

impl LightingDecoder {
    /// Builds the decoder under `b` for deepest features of `enc_channels` channels,
    /// predicting `maps` lighting changes (1 or 2).
    pub fn new(
        b: &Builder,
        enc_channels: usize,
        model: LightingModel,
        params: LightingParams,
        maps: usize,
    ) -> Result<Self> {
        let enc = [0, 0, 0, 0, enc_channels]; // no skips: only the deepest map is read
        Self::with_input(b, enc, false, model, params, maps)
    }

    /// The decoder reading every encoder level through skips (`enc`: their channels), like
    /// the depth decoder, instead of the deepest map alone: a deviation from the paper, for
    /// the diagnostic that asks whether the 1/32-resolution input limits the head.
    pub fn with_skips(
        b: &Builder,
        enc: [usize; 5],
        model: LightingModel,
        params: LightingParams,
        maps: usize,
    ) -> Result<Self> {
        Self::with_input(b, enc, true, model, params, maps)
    }

    fn with_input(
        b: &Builder,
        enc: [usize; 5],
        skips: bool,
        model: LightingModel,
        params: LightingParams,
        maps: usize,
    ) -> Result<Self> {
        check_maps(maps)?;
        let upconvs = UpconvStack::new(b, enc, skips, |i, j| format!("up.{i}.{j}"))?;
        let out = Conv3x3::new(&b.pp("out"), DECODER_CHANNELS[0], model.channels() * maps, ConvInit::Zero)?;
        Ok(LightingDecoder { upconvs, out, model, params, maps, skips })
    }

    /// Whether it reads every encoder level (skips) or only the deepest.
    pub fn reads_skips(&self) -> bool {
        self.skips
    }

    /// The raw output `[B,K M,H,W]` (K = 1 scale-only, 2 affine; M maps) at the input
    /// resolution, from the deepest feature map alone (`feats` of one map) or, with skips,
    /// from all five.
    pub fn forward_raw(&self, feats: &[Tensor]) -> Result<Tensor> {
        let mut top = None;
        self.upconvs.forward(feats, |i, x| {
            if i == 0 {
                top = Some(x.clone());
            }
            Ok(())
        })?;
        Ok(self.out.forward(&top.ok_or_else(|| NetsError::invalid("last", "no output"))?)?)
    }

    /// The lighting changes `(C, B)`, one per map, from the encoder's feature maps (the
    /// deepest alone unless the decoder reads skips).
    pub fn forward(&self, feats: &[Tensor]) -> Result<Vec<LightingChange>> {
        let feats = if self.skips { feats } else { &feats[feats.len().saturating_sub(1)..] };
        let raw = self.forward_raw(feats)?;
        let k = self.model.channels();
        (0..self.maps).map(|m| Ok(lighting_from_raw(&raw.narrow(1, k * m, k)?, self.model, self.params)?)).collect()
    }
}

fn check_maps(maps: usize) -> Result<()> {
    if maps == 1 || maps == 2 {
        Ok(())
    } else {
        Err(NetsError::invalid("maps", format!("a head predicts 1 or 2 maps, got {maps}")))
    }
}
