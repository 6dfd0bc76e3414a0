//! torchvision's ResNet-18 / ResNet-50 as Monodepth2's encoder: N stacked frames in,
//! the five feature maps out.

use crate::error::{NetsError, Result};
use crate::layers::{Conv, ConvInit, Norm};
use crate::params::Builder;
use allday_ops::{MaxPool2d, OpsError, check, max_pool2d};
use candle_core::Tensor;

/// Which ResNet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ResnetDepth {
    /// ResNet-18: basic blocks [2, 2, 2, 2]; features [64, 64, 128, 256, 512].
    R18,
    /// ResNet-50: bottleneck blocks [3, 4, 6, 3]; features [64, 256, 512, 1024, 2048].
    R50,
}

impl ResnetDepth {
    /// Channels of the five feature maps.
    pub fn channels(self) -> [usize; 5] {
        match self {
            ResnetDepth::R18 => [64, 64, 128, 256, 512],
            ResnetDepth::R50 => [64, 256, 512, 1024, 2048],
        }
    }

    fn blocks(self) -> [usize; 4] {
        match self {
            ResnetDepth::R18 => [2, 2, 2, 2],
            ResnetDepth::R50 => [3, 4, 6, 3],
        }
    }
}

/// Monodepth2's input normalisation: `(x - 0.45) / 0.225`.
pub const INPUT_MEAN: f64 = 0.45;
/// See [`INPUT_MEAN`].
pub const INPUT_STD: f64 = 0.225;

#[derive(Clone, Debug)]
struct Block {
    convs: Vec<(Conv, Norm)>,
    downsample: Option<(Conv, Norm)>,
}

impl Block {
    fn basic(b: &Builder, cin: usize, cout: usize, stride: usize) -> Result<Self> {
        let convs = vec![
            (
                Conv::new(&b.pp("conv1"), cin, cout, 3, stride, 1, false, ConvInit::Kaiming)?,
                Norm::new(&b.pp("bn1"), cout)?,
            ),
            (Conv::new(&b.pp("conv2"), cout, cout, 3, 1, 1, false, ConvInit::Kaiming)?, Norm::new(&b.pp("bn2"), cout)?),
        ];
        Ok(Block { convs, downsample: Self::downsample(b, cin, cout, stride)? })
    }

    /// torchvision's Bottleneck (v1.5: the stride sits on the 3x3 conv).
    fn bottleneck(b: &Builder, cin: usize, width: usize, stride: usize) -> Result<Self> {
        let cout = 4 * width;
        let convs = vec![
            (
                Conv::new(&b.pp("conv1"), cin, width, 1, 1, 0, false, ConvInit::Kaiming)?,
                Norm::new(&b.pp("bn1"), width)?,
            ),
            (
                Conv::new(&b.pp("conv2"), width, width, 3, stride, 1, false, ConvInit::Kaiming)?,
                Norm::new(&b.pp("bn2"), width)?,
            ),
            (
                Conv::new(&b.pp("conv3"), width, cout, 1, 1, 0, false, ConvInit::Kaiming)?,
                Norm::new(&b.pp("bn3"), cout)?,
            ),
        ];
        Ok(Block { convs, downsample: Self::downsample(b, cin, cout, stride)? })
    }

    fn downsample(b: &Builder, cin: usize, cout: usize, stride: usize) -> Result<Option<(Conv, Norm)>> {
        if stride == 1 && cin == cout {
            return Ok(None);
        }
        let d = b.pp("downsample");
        Ok(Some((
            Conv::new(&d.pp("0"), cin, cout, 1, stride, 0, false, ConvInit::Kaiming)?,
            Norm::new(&d.pp("1"), cout)?,
        )))
    }

    fn forward(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let skip = match &self.downsample {
            Some((conv, bn)) => conv.forward_norm(bn, x, train, false)?,
            None => x.clone(),
        };
        let mut y = x.clone();
        let last = self.convs.len() - 1;
        for (i, (conv, bn)) in self.convs.iter().enumerate() {
            // The last batch norm, the skip connection and the ReLU are one fused op; the
            // other batch norms are fused with their convolution.
            y = if i != last {
                conv.forward_norm(bn, &y, train, true)?
            } else {
                bn.forward_add_relu(&conv.forward(&y)?, &skip, train)?
            };
        }
        Ok(y)
    }
}

/// A ResNet encoder over `frames` stacked RGB frames (3N input channels), with
/// torchvision's parameter names under its builder (`conv1.weight`, `bn1.*`,
/// `layer1.0.conv1.weight`, ...).
#[derive(Clone, Debug)]
pub struct ResnetEncoder {
    depth: ResnetDepth,
    frames: usize,
    conv1: Conv,
    bn1: Norm,
    layers: Vec<Vec<Block>>,
}

impl ResnetEncoder {
    /// Builds the encoder under `b` for `frames` stacked frames.
    pub fn new(b: &Builder, depth: ResnetDepth, frames: usize) -> Result<Self> {
        if frames == 0 {
            return Err(NetsError::invalid("frames", "need at least one frame"));
        }
        let conv1 = Conv::new(&b.pp("conv1"), 3 * frames, 64, 7, 2, 3, false, ConvInit::Kaiming)?;
        let bn1 = Norm::new(&b.pp("bn1"), 64)?;
        let widths = [64, 128, 256, 512];
        let mut cin = 64;
        let mut layers = Vec::new();
        for (li, (&n, &width)) in depth.blocks().iter().zip(&widths).enumerate() {
            let lb = b.pp(format!("layer{}", li + 1));
            let mut blocks = Vec::new();
            for bi in 0..n {
                let stride = if bi == 0 && li > 0 { 2 } else { 1 };
                let block = match depth {
                    ResnetDepth::R18 => Block::basic(&lb.pp(bi), cin, width, stride)?,
                    ResnetDepth::R50 => Block::bottleneck(&lb.pp(bi), cin, width, stride)?,
                };
                cin = match depth {
                    ResnetDepth::R18 => width,
                    ResnetDepth::R50 => 4 * width,
                };
                blocks.push(block);
            }
            layers.push(blocks);
        }
        Ok(ResnetEncoder { depth, frames, conv1, bn1, layers })
    }

    /// Which ResNet this is.
    pub fn depth(&self) -> ResnetDepth {
        self.depth
    }

    /// Number of stacked input frames.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The stem's batch norm (`bn1`), e.g. to read its running statistics.
    pub fn bn1(&self) -> &Norm {
        &self.bn1
    }

    /// Checks `x` is `[B, 3N, H, W]` with H, W divisible by 32.
    pub fn check_input(&self, x: &Tensor, arg: &'static str) -> Result<()> {
        let d = check::tensor(x, arg, 4, "[B,3N,H,W]")?;
        if d[1] != 3 * self.frames {
            return Err(OpsError::Shape {
                arg,
                expected: format!("[B,{},H,W] ({} stacked RGB frames)", 3 * self.frames, self.frames),
                got: d.to_vec(),
            }
            .into());
        }
        if d[2] % 32 != 0 || d[3] % 32 != 0 {
            return Err(NetsError::invalid(
                arg,
                format!("height and width must be multiples of 32, got {}x{}", d[2], d[3]),
            ));
        }
        Ok(())
    }

    /// [`check_input`](Self::check_input) plus the decoders' minimum size: their
    /// reflection-padded 3x3 convs at 1/32 resolution need at least 2 pixels, so H and W
    /// must be at least 64 (as in PyTorch, where `ReflectionPad2d` fails otherwise).
    pub fn check_decodable(&self, x: &Tensor, arg: &'static str) -> Result<()> {
        self.check_input(x, arg)?;
        let d = x.dims();
        if d[2] < 64 || d[3] < 64 {
            return Err(NetsError::invalid(
                arg,
                format!("the decoders need at least 64x64 pixels, got {}x{}", d[2], d[3]),
            ));
        }
        Ok(())
    }

    /// The five feature maps of `x` `[B,3N,H,W]` in [0, 1]: after the stem's ReLU (H/2)
    /// and after each of the four layers (H/4 .. H/32).
    pub fn forward(&self, x: &Tensor, train: bool) -> Result<Vec<Tensor>> {
        self.check_input(x, "x")?;
        let x = x.affine(1.0 / INPUT_STD, -INPUT_MEAN / INPUT_STD)?;
        let f0 = self.conv1.forward_norm(&self.bn1, &x, train, true)?;
        let mut y = max_pool2d(&f0, MaxPool2d::RESNET_STEM)?;
        let mut feats = vec![f0];
        for layer in &self.layers {
            for block in layer {
                y = block.forward(&y, train)?;
            }
            feats.push(y.clone());
        }
        Ok(feats)
    }
}
