//! The building blocks shared by the networks: `allday-layers`' convolutions and
//! normalisation, and Monodepth2's up-convolution path, which the depth decoder and the
//! heads share.

pub use allday_layers::layers::*;

use crate::error::Result;
use crate::params::Builder;
use candle_core::Tensor;

/// Monodepth2's up-convolution path (decoder channels [`DECODER_CHANNELS`]): per level
/// i = 4..0 a ConvBlock, nearest x2 upsampling, the skip from encoder level i-1 (if any),
/// and a second ConvBlock. Shared by the depth decoder and the heads, which name its
/// blocks differently (`name(i, j)` gives block j of level i).
///
/// [`DECODER_CHANNELS`]: crate::DECODER_CHANNELS
#[derive(Clone, Debug)]
pub struct UpconvStack {
    blocks: Vec<[ConvBlock; 2]>, // index 4 - i
    skips: bool,
}

impl UpconvStack {
    /// Builds the path for encoder channels `enc`; without `skips` it reads only the
    /// deepest map.
    pub fn new(b: &Builder, enc: [usize; 5], skips: bool, name: impl Fn(usize, usize) -> String) -> Result<Self> {
        let dec = crate::DECODER_CHANNELS;
        let mut blocks = Vec::new();
        for i in (0..5).rev() {
            let cin0 = if i == 4 { enc[4] } else { dec[i + 1] };
            let cin1 = dec[i] + if skips && i > 0 { enc[i - 1] } else { 0 };
            blocks.push([
                ConvBlock::new(&b.pp(name(i, 0)), cin0, dec[i])?,
                ConvBlock::new(&b.pp(name(i, 1)), cin1, dec[i])?,
            ]);
        }
        Ok(UpconvStack { blocks, skips })
    }

    /// Runs the path from the encoder's five feature maps (with skips) or from the deepest
    /// one alone (without), calling `at_level(i, x)` with the features after each level
    /// i = 4..0 (at 1/2^i of the input resolution).
    pub fn forward(&self, feats: &[Tensor], mut at_level: impl FnMut(usize, &Tensor) -> Result<()>) -> Result<()> {
        let want = if self.skips { 5 } else { 1 };
        if feats.len() != want {
            return Err(crate::NetsError::invalid(
                "feats",
                format!("need {want} encoder feature map(s), got {}", feats.len()),
            ));
        }
        let mut x = feats[feats.len() - 1].clone();
        for i in (0..5).rev() {
            let [c0, c1] = &self.blocks[4 - i];
            x = allday_ops::upsample_nearest(&c0.forward(&x)?, 2)?;
            if self.skips && i > 0 {
                x = Tensor::cat(&[&x, &feats[i - 1]], 1)?;
            }
            x = c1.forward(&x)?;
            at_level(i, &x)?;
        }
        Ok(())
    }
}
