//! Frozen inference on whole images of any size: reflection padding to a multiple of 32,
//! tiles with overlap when an image is large, output clamped to [0, 1]. It never tracks
//! gradients, so it can sit inside a training step.

use crate::error::{DenoiseError, Result};
use crate::image::{Image, ImageTensors};
use crate::subsample::check_images;
use crate::unet::{SIDE_MULTIPLE, Unet};
use candle_core::Tensor;

/// A tile along one axis: the input span `[start, start + len)` and the output span
/// `[keep_from, keep_to)` written from it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tile {
    /// First input index.
    pub start: usize,
    /// Input length.
    pub len: usize,
    /// First output index taken from this tile.
    pub keep_from: usize,
    /// One past the last output index taken from this tile.
    pub keep_to: usize,
}

/// Tiles covering `0..n` with tiles of `tile` and at least `overlap` between neighbours; the
/// kept spans partition `0..n` and each boundary lies in the middle of an overlap.
pub fn tiles(n: usize, tile: usize, overlap: usize) -> Vec<Tile> {
    if n <= tile || tile <= overlap {
        return vec![Tile { start: 0, len: n, keep_from: 0, keep_to: n }];
    }
    let count = (n - overlap).div_ceil(tile - overlap);
    let starts: Vec<usize> = (0..count).map(|k| (k * (n - tile) + (count - 1) / 2) / (count - 1)).collect();
    (0..count)
        .map(|k| {
            let keep_from = if k == 0 { 0 } else { (starts[k] + starts[k - 1] + tile) / 2 };
            let keep_to = if k + 1 == count { n } else { (starts[k + 1] + starts[k] + tile) / 2 };
            Tile { start: starts[k], len: tile, keep_from, keep_to }
        })
        .collect()
}

/// Indices `0..n + pad` reflecting at the ends (numpy's `reflect`), for any pad.
fn reflect_indices(n: usize, pad: usize) -> Vec<u32> {
    (0..n + pad)
        .map(|i| {
            if n == 1 {
                return 0;
            }
            let period = 2 * (n - 1);
            let j = i % period;
            (if j < n { j } else { period - j }) as u32
        })
        .collect()
}

/// The frozen denoiser the trainer calls on its loss images.
#[derive(Clone, Debug)]
pub struct Denoiser {
    net: Unet,
    tile: usize,
    overlap: usize,
}

impl Denoiser {
    /// A frozen copy of `net`, processing images up to 512x512 in one piece and larger
    /// ones in 512-pixel tiles overlapping by 64.
    pub fn new(net: &Unet) -> Self {
        Denoiser { net: net.frozen(), tile: 512, overlap: 64 }
    }

    /// Changes the tiling (both multiples of 32; `overlap < tile`).
    pub fn with_tiling(mut self, tile: usize, overlap: usize) -> Result<Self> {
        if tile == 0 || !tile.is_multiple_of(SIDE_MULTIPLE) || !overlap.is_multiple_of(SIDE_MULTIPLE) || overlap >= tile
        {
            return Err(DenoiseError::invalid(
                "tile/overlap",
                format!("need multiples of {SIDE_MULTIPLE} with overlap < tile, got {tile}/{overlap}"),
            ));
        }
        self.tile = tile;
        self.overlap = overlap;
        Ok(self)
    }

    /// Runs the network on a batch whose sides need padding to a multiple of 32.
    fn run_padded(&self, x: &Tensor) -> Result<Tensor> {
        let (_, _, h, w) = x.dims4()?;
        let (ph, pw) = (h.next_multiple_of(SIDE_MULTIPLE) - h, w.next_multiple_of(SIDE_MULTIPLE) - w);
        let dev = x.device();
        let padded = if ph + pw == 0 {
            x.clone()
        } else {
            let rows = Tensor::new(reflect_indices(h, ph), dev)?;
            let cols = Tensor::new(reflect_indices(w, pw), dev)?;
            x.index_select(&rows, 2)?.index_select(&cols, 3)?
        };
        Ok(self.net.forward(&padded)?.narrow(2, 0, h)?.narrow(3, 0, w)?)
    }

    /// Denoises `[B,3,H,W]` images (values nominally in [0, 1]) of any size.
    pub fn denoise(&self, images: &Tensor) -> Result<Tensor> {
        let (_, c, h, w) = check_images(images, "images")?;
        if c != 3 {
            return Err(DenoiseError::invalid("images", format!("must have 3 channels, got {:?}", images.dims())));
        }
        let x = images.detach().to_dtype(candle_core::DType::F32)?;
        let (rows, cols) = (tiles(h, self.tile, self.overlap), tiles(w, self.tile, self.overlap));
        let out = if rows.len() == 1 && cols.len() == 1 {
            self.run_padded(&x)?
        } else {
            let mut bands = Vec::with_capacity(rows.len());
            for r in &rows {
                let mut pieces = Vec::with_capacity(cols.len());
                for c in &cols {
                    let tile = x.narrow(2, r.start, r.len)?.narrow(3, c.start, c.len)?;
                    let y = self.run_padded(&tile)?;
                    pieces.push(y.narrow(2, r.keep_from - r.start, r.keep_to - r.keep_from)?.narrow(
                        3,
                        c.keep_from - c.start,
                        c.keep_to - c.keep_from,
                    )?);
                }
                bands.push(Tensor::cat(&pieces, 3)?);
            }
            Tensor::cat(&bands, 2)?
        };
        Ok(out.clamp(0f32, 1f32)?.to_dtype(images.dtype())?)
    }
}

/// Denoises every PNG / JPEG of `input` into `output` (same file names, PNG), `batch`
/// images of one size at a time; files already in `output` are kept, so an interrupted
/// run resumes and a dataset's denoised frames are computed once and cached. Returns the
/// number of images written.
pub fn denoise_folder(
    denoiser: &Denoiser,
    input: &std::path::Path,
    output: &std::path::Path,
    batch: usize,
    device: &candle_core::Device,
) -> Result<usize> {
    if batch == 0 {
        return Err(DenoiseError::invalid("batch", "must be at least 1"));
    }
    std::fs::create_dir_all(output).map_err(|e| DenoiseError::io(output, e))?;
    let todo: Vec<std::path::PathBuf> = crate::image::image_paths(input)?
        .into_iter()
        .filter(|p| !output.join(p.with_extension("png").file_name().unwrap_or_default()).exists())
        .collect();
    let mut written = 0;
    for chunk in todo.chunks(batch) {
        let images = chunk.iter().map(|p| Ok(Image::open(p)?)).collect::<Result<Vec<_>>>()?;
        // Images of one size go through the network together.
        let mut groups: Vec<(usize, usize, Vec<usize>)> = Vec::new();
        for (i, img) in images.iter().enumerate() {
            match groups.iter_mut().find(|g| (g.0, g.1) == (img.width, img.height)) {
                Some(g) => g.2.push(i),
                None => groups.push((img.width, img.height, vec![i])),
            }
        }
        for (_, _, members) in groups {
            let tensors = members.iter().map(|&i| images[i].to_tensor(device)).collect::<Result<Vec<_>>>()?;
            let out = denoiser.denoise(&Tensor::cat(&tensors, 0)?)?;
            for (k, &i) in members.iter().enumerate() {
                let name = chunk[i].with_extension("png");
                let path = output.join(name.file_name().unwrap_or_default());
                Image::from_tensor(&out, k)?.save_png(&path)?;
                written += 1;
            }
        }
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Kept spans partition the axis, lie inside their tiles, and stay at least half
        /// the overlap away from a tile edge that is not the image edge.
        #[test]
        fn tiles_partition_the_axis(n in 1usize..3000, tile_units in 2usize..20, overlap_units in 1usize..4) {
            let (tile, overlap) = (tile_units * 32, (overlap_units * 32).min(tile_units * 32 - 32));
            let t = tiles(n, tile, overlap);
            prop_assert_eq!(t[0].keep_from, 0);
            prop_assert_eq!(t.last().unwrap().keep_to, n);
            for (k, x) in t.iter().enumerate() {
                prop_assert!(x.start + x.len <= n);
                prop_assert!(x.keep_from < x.keep_to);
                prop_assert!(x.start <= x.keep_from && x.keep_to <= x.start + x.len);
                if k > 0 {
                    prop_assert_eq!(x.keep_from, t[k - 1].keep_to);
                    prop_assert!(x.keep_from - x.start >= overlap / 2);
                }
                if k + 1 < t.len() {
                    prop_assert!(x.start + x.len - x.keep_to >= overlap / 2);
                }
            }
        }
    }

    #[test]
    fn reflection_matches_numpy() {
        // numpy.pad(np.arange(4), (0, 7), 'reflect') = 0 1 2 3 2 1 0 1 2 3 2
        assert_eq!(reflect_indices(4, 7), vec![0, 1, 2, 3, 2, 1, 0, 1, 2, 3, 2]);
        assert_eq!(reflect_indices(1, 3), vec![0, 0, 0, 0]);
    }
}
