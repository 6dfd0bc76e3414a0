//! Neighbor2Neighbor's random neighbour sub-sampler.
//!
//! The image is tiled into 2x2 cells with slots 0 = (0,0), 1 = (0,1), 2 = (1,0), 3 = (1,1)
//! (row-major). Each cell draws one of the 8 ordered pairs of 4-adjacent slots — (0,1),
//! (0,2), (1,3), (2,3) and their reverses, no diagonals — the same for every channel; the
//! pair's first slot goes to the half-resolution image g1, its second to g2.

use crate::error::{DenoiseError, Result};
use allday_ops::SeededRng;
use candle_core::{DType, Tensor};

/// The 8 ordered pairs of horizontally or vertically adjacent slots of a 2x2 cell.
pub const PAIRS: [(u8, u8); 8] = [(0, 1), (1, 0), (0, 2), (2, 0), (1, 3), (3, 1), (2, 3), (3, 2)];

/// The pair chosen for every cell of a batch: `[B, H/2, W/2]` indices into [`PAIRS`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NeighbourChoice {
    /// Batch size.
    pub batch: usize,
    /// Cells per column (H / 2).
    pub rows: usize,
    /// Cells per row (W / 2).
    pub cols: usize,
    /// One index into [`PAIRS`] per cell, row-major per image.
    pub pairs: Vec<u8>,
}

impl NeighbourChoice {
    /// Draws a uniform choice for a batch of `batch` images of `height x width` (both even).
    pub fn random(batch: usize, height: usize, width: usize, rng: &mut SeededRng) -> Result<Self> {
        if !height.is_multiple_of(2) || !width.is_multiple_of(2) || height == 0 || width == 0 {
            return Err(DenoiseError::invalid(
                "image",
                format!("the sub-sampler needs even, non-zero sides, got {height}x{width}"),
            ));
        }
        let (rows, cols) = (height / 2, width / 2);
        let pairs = (0..batch * rows * cols).map(|_| (rng.next_f64() * 8.0) as u8 % 8).collect();
        Ok(NeighbourChoice { batch, rows, cols, pairs })
    }

    /// Full-resolution (row, column) of the pixel that image `which` (0 = g1, 1 = g2) takes
    /// for cell (`r`, `c`) of image `b`; `None` outside the batch.
    pub fn source(&self, b: usize, r: usize, c: usize, which: usize) -> Option<(usize, usize)> {
        if b >= self.batch || r >= self.rows || c >= self.cols {
            return None;
        }
        let (first, second) = PAIRS[*self.pairs.get((b * self.rows + r) * self.cols + c)? as usize % 8];
        let slot = if which == 0 { first } else { second } as usize;
        Some((2 * r + slot / 2, 2 * c + slot % 2))
    }

    /// Flat indices (into a `[H/2, W/2, 4]` per-image cell layout) of g1's or g2's slots, as
    /// a `[B, 1, H/2, W/2, 1]` u32 tensor for `gather`.
    fn slot_index(&self, which: usize, device: &candle_core::Device) -> Result<Tensor> {
        let idx: Vec<u32> = self
            .pairs
            .iter()
            .map(|&p| {
                let (a, b) = PAIRS[p as usize];
                (if which == 0 { a } else { b }) as u32
            })
            .collect();
        Ok(Tensor::from_vec(idx, (self.batch, 1, self.rows, self.cols, 1), device)?)
    }

    /// The two sub-images `(g1(y), g2(y))` of `y` `[B,C,H,W]`, each `[B,C,H/2,W/2]`.
    pub fn apply(&self, y: &Tensor) -> Result<(Tensor, Tensor)> {
        let (b, c, h, w) = y.dims4()?;
        if (b, h, w) != (self.batch, 2 * self.rows, 2 * self.cols) {
            return Err(DenoiseError::invalid(
                "y",
                format!("choice is for [{}, _, {}, {}], got {:?}", self.batch, 2 * self.rows, 2 * self.cols, y.dims()),
            ));
        }
        // [B,C,H,W] -> [B,C,H/2,2,W/2,2] -> [B,C,H/2,W/2,2,2] -> [B,C,H/2,W/2,4] (slot = 2 dy + dx).
        let cells = y
            .reshape((b, c, self.rows, 2, self.cols, 2))?
            .permute((0, 1, 2, 4, 3, 5))?
            .reshape((b, c, self.rows, self.cols, 4))?
            .contiguous()?;
        let pick = |which: usize| -> Result<Tensor> {
            let index =
                self.slot_index(which, y.device())?.broadcast_as((b, c, self.rows, self.cols, 1))?.contiguous()?;
            Ok(cells.gather(&index, 4)?.squeeze(4)?)
        };
        Ok((pick(0)?, pick(1)?))
    }
}

/// Checks that `t` is a floating-point `[B,C,H,W]` tensor with even sides.
pub(crate) fn check_images(t: &Tensor, arg: &'static str) -> Result<(usize, usize, usize, usize)> {
    let dims = t.dims4().map_err(|_| DenoiseError::invalid(arg, format!("must be [B,C,H,W], got {:?}", t.dims())))?;
    if !matches!(t.dtype(), DType::F32 | DType::F64) {
        return Err(DenoiseError::invalid(arg, format!("must be f32 or f64, got {:?}", t.dtype())));
    }
    Ok(dims)
}
