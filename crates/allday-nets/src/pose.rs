//! Monodepth2's pose decoder and its separate pose network.

use crate::error::{NetsError, Result};
use crate::layers::{Conv, ConvInit};
use crate::params::{Builder, Network, Params};
use crate::resnet::{ResnetDepth, ResnetEncoder};
use allday_ops::{OpsError, check};
use candle_core::{DType, Device, Tensor};
use std::path::Path;

/// Monodepth2's `PoseDecoder` (one input feature): squeeze 1x1 to 256, two 3x3 convs of
/// 256 with ReLU, 1x1 to 6 per predicted frame, spatial mean, x0.01. Names `net.0..3`.
#[derive(Clone, Debug)]
pub struct PoseDecoder {
    convs: [Conv; 4],
    frames: usize,
}

impl PoseDecoder {
    /// Builds the decoder under `b` for deepest features of `enc_channels` channels,
    /// predicting `frames` poses.
    pub fn new(b: &Builder, enc_channels: usize, frames: usize) -> Result<Self> {
        let n = b.pp("net");
        let d = ConvInit::Default;
        Ok(PoseDecoder {
            convs: [
                Conv::new(&n.pp(0), enc_channels, 256, 1, 1, 0, true, d)?,
                Conv::new(&n.pp(1), 256, 256, 3, 1, 1, true, d)?,
                Conv::new(&n.pp(2), 256, 256, 3, 1, 1, true, d)?,
                Conv::new(&n.pp(3), 256, 6 * frames, 1, 1, 0, true, d)?,
            ],
            frames,
        })
    }

    /// (axisangle, translation), each `[B, frames, 1, 3]`, from the deepest feature map.
    pub fn forward(&self, last: &Tensor) -> Result<(Tensor, Tensor)> {
        let mut x = last.clone();
        for (i, conv) in self.convs.iter().enumerate() {
            x = conv.forward(&x)?;
            if i < 3 {
                x = x.relu()?;
            }
        }
        let b = x.dim(0)?;
        let x = (x.mean(3)?.mean(2)? * 0.01)?.reshape((b, self.frames, 1, 6))?;
        Ok((x.narrow(3, 0, 3)?, x.narrow(3, 3, 3)?))
    }
}

/// Monodepth2's separate pose network: a 2-frame ResNet-18 encoder (`encoder.*`, 6 input
/// channels) and the pose decoder (`net.*`) predicting 2 frames, of which its trainer
/// uses the first.
#[derive(Clone, Debug)]
pub struct PoseNet {
    params: Params,
    encoder: ResnetEncoder,
    decoder: PoseDecoder,
}

impl PoseNet {
    /// A new network initialised from `seed`.
    pub fn new(depth: ResnetDepth, device: &Device, seed: u64) -> Result<Self> {
        Self::new_in(depth, device, DType::F32, seed)
    }

    /// [`new`](Self::new) with parameters of `dtype` (f64 to verify numerics).
    pub fn new_in(depth: ResnetDepth, device: &Device, dtype: DType, seed: u64) -> Result<Self> {
        Self::initialised(depth, device, dtype, seed)
    }

    /// Monodepth2's separate pose network: `pose_encoder.pth` ("encoder.*", 6 input
    /// channels) + `pose.pth` ("net.*") in one safetensors file.
    pub fn load_monodepth2(path: impl AsRef<Path>, device: &Device) -> Result<Self> {
        Self::loaded(path, device)
    }

    /// Initialises the encoder from torchvision ResNet weights; conv1 is repeated over
    /// the two frames and halved, as Monodepth2 does.
    pub fn load_torchvision_encoder(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::checkpoint::load_torchvision(&self.params, "encoder.", 2, path)
    }

    /// The decoder's full output for `pair` `[B,6,H,W]`: `[B,2,1,3]` axis-angles and
    /// translations.
    pub fn forward_pair(&self, pair: &Tensor, train: bool) -> Result<(Tensor, Tensor)> {
        let feats = self.encoder.forward(pair, train)?;
        self.decoder.forward(&feats[4])
    }

    /// (earlier, later) frames `[B,3,H,W]` -> (axisangle `[B,1,3]`, translation `[B,1,3]`) of the
    /// first predicted frame, as Monodepth2's trainer uses it (x0.01 applied).
    pub fn forward(&self, earlier: &Tensor, later: &Tensor, train: bool) -> Result<(Tensor, Tensor)> {
        let d = check::tensor(earlier, "earlier", 4, "[B,3,H,W]")?;
        check::tensor(later, "later", 4, "[B,3,H,W]")?;
        if later.dims() != d {
            return Err(OpsError::Shape {
                arg: "later",
                expected: format!("{d:?} (shape of `earlier`)"),
                got: later.dims().to_vec(),
            }
            .into());
        }
        if d[1] != 3 {
            return Err(NetsError::invalid("earlier", format!("expected 3 channels, got {}", d[1])));
        }
        let (aa, t) = self.forward_pair(&Tensor::cat(&[earlier, later], 1)?, train)?;
        let b = d[0];
        Ok((aa.narrow(1, 0, 1)?.reshape((b, 1, 3))?, t.narrow(1, 0, 1)?.reshape((b, 1, 3))?))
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

impl Network for PoseNet {
    fn build(depth: ResnetDepth, device: &Device, dtype: DType) -> Result<Self> {
        let (params, b) = Params::new(device, dtype);
        let encoder = ResnetEncoder::new(&b.pp("encoder"), depth, 2)?;
        let decoder = PoseDecoder::new(&b, depth.channels()[4], 2)?;
        Ok(PoseNet { params, encoder, decoder })
    }

    fn params(&self) -> &Params {
        &self.params
    }
}
