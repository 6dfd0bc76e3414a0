//! Monodepth2's depth decoder and the depth network (ResNet encoder + decoder).

use crate::error::{NetsError, Result};
use crate::layers::{Conv3x3, ConvInit, UpconvStack};
use crate::params::{Builder, Network, Params};
use crate::resnet::{ResnetDepth, ResnetEncoder};
use allday_ops::check;
use candle_core::{DType, Device, Tensor};
use std::path::Path;

/// Decoder channels at levels 0..4 (Monodepth2's `num_ch_dec`).
pub const DECODER_CHANNELS: [usize; 5] = [16, 32, 64, 128, 256];

/// Monodepth2's `DepthDecoder`: per level i = 4..0 a ConvBlock, nearest x2 upsampling,
/// the skip from encoder level i-1, a second ConvBlock, and at levels 3..0 a sigmoid
/// disparity from a `Conv3x3`. Parameter names as Monodepth2's `decoder.N.*`
/// (`upconv(i, j)` is `N = 2 (4 - i) + j`, `dispconv(s)` is `N = 10 + s`).
#[derive(Clone, Debug)]
pub struct DepthDecoder {
    upconvs: UpconvStack,
    dispconvs: Vec<Conv3x3>, // index s
}

impl DepthDecoder {
    /// Builds the decoder under `b` (whose names are then `N.conv.conv.weight`, ...) for an
    /// encoder with feature channels `enc`.
    pub fn new(b: &Builder, enc: [usize; 5]) -> Result<Self> {
        let upconvs = UpconvStack::new(b, enc, true, |i, j| (2 * (4 - i) + j).to_string())?;
        let dispconvs = (0..4)
            .map(|s| Conv3x3::new(&b.pp(10 + s), DECODER_CHANNELS[s], 1, ConvInit::Default))
            .collect::<std::result::Result<_, _>>()?;
        Ok(DepthDecoder { upconvs, dispconvs })
    }

    /// Sigmoid disparities at scales 0..3 from the encoder's five feature maps.
    pub fn forward(&self, feats: &[Tensor]) -> Result<Vec<Tensor>> {
        let mut disps = vec![None, None, None, None];
        self.upconvs.forward(feats, |i, x| {
            if i < 4 {
                disps[i] = Some(candle_nn::ops::sigmoid(&self.dispconvs[i].forward(x)?)?);
            }
            Ok(())
        })?;
        disps.into_iter().map(|d| d.ok_or_else(|| NetsError::invalid("feats", "missing scale"))).collect()
    }
}

/// Disparity to metric depth as Monodepth2: `1 / (1/max + (1/min - 1/max) * disp)`
/// for a sigmoid `disp` (defaults 0.1 m and 100 m).
pub fn disp_to_depth(disp: &Tensor, min_depth: f64, max_depth: f64) -> Result<Tensor> {
    check::float(disp, "disp")?;
    if !(min_depth > 0.0 && max_depth > min_depth && max_depth.is_finite()) {
        return Err(NetsError::invalid(
            "min_depth/max_depth",
            format!("need 0 < min < max, got {min_depth}, {max_depth}"),
        ));
    }
    let (min_disp, max_disp) = (1.0 / max_depth, 1.0 / min_depth);
    Ok(disp.affine(max_disp - min_disp, min_disp)?.recip()?)
}

/// Monodepth2's depth network: a ResNet encoder (`encoder.*`, torchvision names) and the
/// depth decoder (`decoder.*`).
#[derive(Clone, Debug)]
pub struct DepthNet {
    params: Params,
    encoder: ResnetEncoder,
    decoder: DepthDecoder,
}

impl DepthNet {
    /// A new network with parameters initialised from `seed` (torchvision's ResNet init,
    /// PyTorch's default conv init in the decoder).
    pub fn new(depth: ResnetDepth, device: &Device, seed: u64) -> Result<Self> {
        Self::new_in(depth, device, DType::F32, seed)
    }

    /// [`new`](Self::new) with parameters of `dtype` (f64 to verify numerics).
    pub fn new_in(depth: ResnetDepth, device: &Device, dtype: DType, seed: u64) -> Result<Self> {
        Self::initialised(depth, device, dtype, seed)
    }

    /// Monodepth2's depth network (ResNet-18 encoder + depth decoder) from one safetensors
    /// file holding the keys of its `encoder.pth` ("encoder.*") and `depth.pth`
    /// ("decoder.*"), unrenamed; other keys (encoder.fc.*, height, width, use_stereo,
    /// num_batches_tracked) ignored.
    pub fn load_monodepth2(path: impl AsRef<Path>, device: &Device) -> Result<Self> {
        Self::loaded(path, device)
    }

    /// Initialises the encoder from torchvision ResNet weights (keys `conv1.weight`, ...,
    /// e.g. an ImageNet ResNet converted to safetensors).
    pub fn load_torchvision_encoder(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::checkpoint::load_torchvision(&self.params, "encoder.", self.encoder.frames(), path)
    }

    /// image `[B,3,H,W]` in `[0,1]` -> sigmoid disparities at scales 0..3, `[B,1,H/2^s,W/2^s]`.
    /// `train` = batch norm in training mode (batch statistics; running stats updated).
    pub fn forward(&self, image: &Tensor, train: bool) -> Result<Vec<Tensor>> {
        self.encoder.check_decodable(image, "image")?;
        self.decoder.forward(&self.encoder.forward(image, train)?)
    }

    /// The encoder.
    pub fn encoder(&self) -> &ResnetEncoder {
        &self.encoder
    }

    /// The parameters (names as Monodepth2's).
    pub fn params(&self) -> &Params {
        &self.params
    }
}

impl Network for DepthNet {
    fn build(depth: ResnetDepth, device: &Device, dtype: DType) -> Result<Self> {
        let (params, b) = Params::new(device, dtype);
        let encoder = ResnetEncoder::new(&b.pp("encoder"), depth, 1)?;
        let decoder = DepthDecoder::new(&b.pp("decoder"), depth.channels())?;
        Ok(DepthNet { params, encoder, decoder })
    }

    fn params(&self) -> &Params {
        &self.params
    }
}
