//! Neighbor2Neighbor's UNet (`arch_unet.py`, without the blind-spot variant), with its
//! parameter names, so a converted official checkpoint loads.
//!
//! Encoder: conv 3->48, conv 48->48, max-pool 2, then four times conv 48->48 + max-pool, and
//! conv 48->48 at 1/32. Decoder: a 2x2 stride-2 transposed conv concatenated with the
//! matching skip (the pooled features, and finally the input), two 3x3 convs (96 channels),
//! then 1x1 convs 96->96->96->3 (the last linear). LeakyReLU(0.2) after every other conv.
//! All convs 3x3 with zero padding 1 unless noted; init Kaiming-normal (fan-in) x 0.1, zero bias.

use crate::error::{DenoiseError, Result};
use allday_layers::layers::{Conv, ConvInit};
use allday_layers::{Builder, InitKind, Params};
use allday_ops::{MaxPool2d, max_pool2d};
use candle_core::{DType, Device, Tensor};
use std::collections::HashMap;
use std::path::Path;

/// Where the shipped model lives in this crate (named in errors).
const SHIPPED_NAME: &str = "allday-denoise/models/n2n-synth.safetensors";
/// The shipped model's safetensors bytes.
static SHIPPED_BYTES: &[u8] = include_bytes!("../models/n2n-synth.safetensors");

/// Input sides must be multiples of this (five 2x2 poolings).
pub const SIDE_MULTIPLE: usize = 32;
/// Encoder width.
pub const FEATURES: usize = 48;
const SLOPE: f64 = 0.2;
/// Neighbor2Neighbor's init: Kaiming-normal over the fan-in, times 0.1.
pub const N2N_INIT_SCALE: f64 = 0.1;

/// `nn.ConvTranspose2d(cin, cout, 2, stride 2)`: non-overlapping, so one matrix product
/// followed by a depth-to-space rearrangement (differentiable on every device).
#[derive(Clone, Debug)]
pub struct UpConv {
    weight: Tensor,
    bias: Tensor,
}

impl UpConv {
    fn new(b: &Builder, cin: usize, cout: usize, scale: f64) -> Result<Self> {
        let weight = b.get(&[cin, cout, 2, 2], "weight", InitKind::KaimingNormalFanIn { scale })?;
        let bias = b.get(&[cout], "bias", InitKind::Const(0.0))?;
        Ok(UpConv { weight, bias })
    }

    /// The layer from a `[Cin, Cout, 2, 2]` weight and a `[Cout]` bias.
    pub fn from_tensors(weight: Tensor, bias: Tensor) -> Result<Self> {
        let (_, cout, kh, kw) = weight.dims4()?;
        if (kh, kw) != (2, 2) || bias.dims() != [cout] {
            return Err(DenoiseError::invalid(
                "weight/bias",
                format!("need [Cin, Cout, 2, 2] and [Cout], got {:?} and {:?}", weight.dims(), bias.dims()),
            ));
        }
        Ok(UpConv { weight, bias })
    }

    fn detached(&self) -> Self {
        UpConv { weight: self.weight.detach(), bias: self.bias.detach() }
    }

    /// `[B,Cin,H,W]` to `[B,Cout,2H,2W]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, cin, h, w) = x.dims4()?;
        let cout = self.weight.dim(1)?;
        let rows = x.permute((0, 2, 3, 1))?.reshape((b * h * w, cin))?;
        let y = rows.matmul(&self.weight.reshape((cin, cout * 4))?)?;
        let y = y.reshape((b, h, w, cout, 2, 2))?.permute((0, 3, 1, 4, 2, 5))?.reshape((b, cout, 2 * h, 2 * w))?;
        Ok(y.broadcast_add(&self.bias.reshape((1, cout, 1, 1))?)?)
    }

    /// The same through candle's `conv_transpose2d` (the composed reference).
    pub fn forward_composed(&self, x: &Tensor) -> Result<Tensor> {
        let cout = self.weight.dim(1)?;
        let y = x.conv_transpose2d(&self.weight, 0, 0, 2, 1)?;
        Ok(y.broadcast_add(&self.bias.reshape((1, cout, 1, 1))?)?)
    }
}

/// The UNet: 3 channels in, 3 out, 48 encoder features.
#[derive(Clone, Debug)]
pub struct Unet {
    params: Params,
    enc: Vec<Conv>,
    ups: Vec<UpConv>,
    dec: Vec<Conv>,
    nin: Vec<Conv>,
}

fn leaky(x: &Tensor) -> Result<Tensor> {
    Ok(candle_nn::ops::leaky_relu(x, SLOPE)?)
}

impl Unet {
    /// The network with zero tensors (initialise or load next).
    fn build(device: &Device, scale: f64) -> Result<Self> {
        let (params, b) = Params::new(device, DType::F32);
        let init = ConvInit::KaimingFanIn(scale);
        let conv3 = |name: String, cin: usize, cout: usize| Conv::new(&b.pp(name), cin, cout, 3, 1, 1, true, init);
        let conv1 = |name: &str, cin: usize, cout: usize| Conv::new(&b.pp(name), cin, cout, 1, 1, 0, true, init);
        let f = FEATURES;
        let mut enc = vec![conv3("enc_conv0".into(), 3, f)?];
        for i in 1..=6 {
            enc.push(conv3(format!("enc_conv{i}"), f, f)?);
        }
        let mut ups = Vec::new();
        let mut dec = Vec::new();
        for level in (1..=5).rev() {
            let cin = if level == 5 { f } else { 2 * f };
            ups.push(UpConv::new(&b.pp(format!("up{level}")).pp("deconv"), cin, cin, scale)?);
            if level > 1 {
                let skip = f;
                dec.push(conv3(format!("dec_conv{level}a"), cin + skip, 2 * f)?);
                dec.push(conv3(format!("dec_conv{level}b"), 2 * f, 2 * f)?);
            }
        }
        dec.push(conv3("dec_conv1a".into(), 2 * f + 3, 96)?);
        dec.push(conv3("dec_conv1b".into(), 96, 96)?);
        let nin = vec![conv1("nin_a", 96, 96)?, conv1("nin_b", 96, 96)?, conv1("nin_c", 96, 3)?];
        Ok(Unet { params, enc, ups, dec, nin })
    }

    /// A freshly initialised network as Neighbor2Neighbor's (Kaiming fan-in x 0.1, zero
    /// biases), from `seed`.
    pub fn initialised(seed: u64, device: &Device) -> Result<Self> {
        Self::initialised_scaled(seed, N2N_INIT_SCALE, device)
    }

    /// A freshly initialised network with Kaiming fan-in weights times `scale` (1 is plain
    /// Kaiming, which trains much faster in short runs than N2N's 0.1: see docs/denoising.md).
    pub fn initialised_scaled(seed: u64, scale: f64, device: &Device) -> Result<Self> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(DenoiseError::invalid("scale", format!("must be positive, got {scale}")));
        }
        let net = Self::build(device, scale)?;
        net.params.initialise(seed)?;
        Ok(net)
    }

    /// Loads a checkpoint (safetensors, or the authors' `.pth` directly) with
    /// Neighbor2Neighbor's names (`enc_conv0.weight`, ..., `up5.deconv.weight`, ...,
    /// `nin_c.bias`); a `module.` prefix (DataParallel) is accepted.
    pub fn load(path: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let path = path.as_ref();
        let file = allday_layers::params::read_tensors(path)?;
        Self::from_checkpoint(path, &file, device)
    }

    /// The denoiser that ships with allday: Neighbor2Neighbor trained by
    /// `examples/train_shipped.rs` on noisy synthetic dusk and night frames only (no clean
    /// image seen), embedded in the library. Its PSNR table is in docs/denoising.md; pair it
    /// with [`Guard::SHIPPED`](crate::Guard::SHIPPED) for loss images.
    pub fn shipped(device: &Device) -> Result<Self> {
        let origin = Path::new(SHIPPED_NAME);
        let file = candle_core::safetensors::load_buffer(SHIPPED_BYTES, &Device::Cpu)
            .map_err(|e| DenoiseError::file(origin, e))?;
        Self::from_checkpoint(origin, &file, device)
    }

    /// Identifies the shipped model's bytes (FNV-1a 64), so caches made with another
    /// version are rebuilt.
    pub fn shipped_id() -> String {
        let hash =
            SHIPPED_BYTES.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
        format!("{SHIPPED_NAME} (fnv1a64 {hash:016x})")
    }

    fn from_checkpoint(origin: &Path, file: &HashMap<String, Tensor>, device: &Device) -> Result<Self> {
        let net = Self::build(device, N2N_INIT_SCALE)?;
        let prefixed = file.keys().any(|k| k.starts_with("module."));
        net.params.load_tensors(
            origin,
            file,
            |k| Some(if prefixed { format!("module.{k}") } else { k.to_string() }),
            |_, t, _| Ok(t),
        )?;
        Ok(net)
    }

    /// Saves the parameters (atomically) with the same names.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        Ok(self.params.save(path)?)
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// A frozen copy: same weights, detached, so nothing it computes tracks gradients.
    pub fn frozen(&self) -> Unet {
        Unet {
            params: self.params.clone(),
            enc: self.enc.iter().map(Conv::detached).collect(),
            ups: self.ups.iter().map(UpConv::detached).collect(),
            dec: self.dec.iter().map(Conv::detached).collect(),
            nin: self.nin.iter().map(Conv::detached).collect(),
        }
    }

    /// Runs the network on `[B,3,H,W]` with H and W multiples of [`SIDE_MULTIPLE`].
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (_, c, h, w) =
            x.dims4().map_err(|_| DenoiseError::invalid("x", format!("must be [B,3,H,W], got {:?}", x.dims())))?;
        if c != 3 || h % SIDE_MULTIPLE != 0 || w % SIDE_MULTIPLE != 0 || h == 0 || w == 0 {
            return Err(DenoiseError::invalid(
                "x",
                format!("must be [B,3,H,W] with H, W positive multiples of {SIDE_MULTIPLE}, got {:?}", x.dims()),
            ));
        }
        let pool =
            |t: &Tensor| -> Result<Tensor> { Ok(max_pool2d(t, MaxPool2d { kernel: 2, stride: 2, padding: 0 })?) };
        let mut skips = vec![x.clone()];
        let mut t = leaky(&self.enc[0].forward(x)?)?;
        t = pool(&leaky(&self.enc[1].forward(&t)?)?)?;
        skips.push(t.clone());
        for i in 2..=5 {
            t = pool(&leaky(&self.enc[i].forward(&t)?)?)?;
            if i < 5 {
                skips.push(t.clone());
            }
        }
        t = leaky(&self.enc[6].forward(&t)?)?;
        // skips: input, 1/2, 1/4, 1/8, 1/16.
        for (i, up) in self.ups.iter().enumerate() {
            let skip = &skips[4 - i];
            t = Tensor::cat(&[&up.forward(&t)?, skip], 1)?;
            t = leaky(&self.dec[2 * i].forward(&t)?)?;
            t = leaky(&self.dec[2 * i + 1].forward(&t)?)?;
        }
        t = leaky(&self.nin[0].forward(&t)?)?;
        t = leaky(&self.nin[1].forward(&t)?)?;
        Ok(self.nin[2].forward(&t)?)
    }
}
