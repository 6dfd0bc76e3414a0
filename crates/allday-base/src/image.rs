//! RGB images on the host: the frames the renderer writes, the data loader reads, the
//! denoiser cleans and the trainer batches — one row-major `[f32; 3]` type for all of
//! them (the `[B,3,H,W]` tensors are `allday_denoise::ImageTensors`).

use crate::error::{BaseError, Result};
use std::path::Path;

/// A row-major RGB image of `f32`: values in [0, 1] for clean images (noisy ones may leave
/// it).
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Pixels, row by row.
    pub pixels: Vec<[f32; 3]>,
}

impl Image {
    /// An image from its pixels; `pixels.len()` must be `width * height`, both positive.
    pub fn new(width: usize, height: usize, pixels: Vec<[f32; 3]>) -> Result<Self> {
        if pixels.len() != width * height || width == 0 || height == 0 {
            return Err(BaseError::invalid("pixels", format!("{} pixels for {width}x{height}", pixels.len())));
        }
        Ok(Image { width, height, pixels })
    }

    /// Reads a PNG or other 8/16-bit image file as RGB in [0, 1].
    pub fn open(path: &Path) -> Result<Self> {
        let img = image::open(path).map_err(|e| BaseError::image(path, e))?.to_rgb32f();
        let (w, h) = img.dimensions();
        Image::new(w as usize, h as usize, img.pixels().map(|p| p.0).collect())
    }

    /// Writes the image as an 8-bit PNG (values clamped to [0, 1]).
    pub fn save_png(&self, path: &Path) -> Result<()> {
        if !self.is_consistent() {
            let (n, w, h) = (self.pixels.len(), self.width, self.height);
            return Err(BaseError::invalid("pixels", format!("{n} pixels for {w}x{h}")));
        }
        let img = image::RgbImage::from_fn(self.width as u32, self.height as u32, |x, y| {
            let p = self.pixels[y as usize * self.width + x as usize];
            image::Rgb(p.map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8))
        });
        img.save(path).map_err(|e| BaseError::image(path, e))
    }

    /// The pixels of the `size x size` crop at (`x0`, `y0`), optionally flipped
    /// horizontally and/or vertically; `None` where the crop leaves the image.
    pub fn crop(&self, x0: usize, y0: usize, size: usize, flip_x: bool, flip_y: bool) -> Option<Vec<[f32; 3]>> {
        if x0 + size > self.width || y0 + size > self.height || !self.is_consistent() {
            return None;
        }
        let mut out = Vec::with_capacity(size * size);
        for y in 0..size {
            let sy = y0 + if flip_y { size - 1 - y } else { y };
            for x in 0..size {
                let sx = x0 + if flip_x { size - 1 - x } else { x };
                out.push(self.pixels[sy * self.width + sx]);
            }
        }
        Some(out)
    }

    /// Whether the pixels fill the size (the fields are public, so a literal may not).
    fn is_consistent(&self) -> bool {
        self.pixels.len() == self.width * self.height && self.width > 0 && self.height > 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_png_round_trips_to_8_bits_and_bad_files_keep_their_causes() {
        let dir = tempfile::tempdir().unwrap();
        let img =
            Image::new(3, 2, vec![[0.0, 0.5, 1.0], [1.5, -0.2, 0.25], [0.1; 3], [0.2; 3], [0.3; 3], [0.4; 3]]).unwrap();
        let path = dir.path().join("a.png");
        img.save_png(&path).unwrap();
        let back = Image::open(&path).unwrap();
        assert_eq!((back.width, back.height), (3, 2));
        // Clamped to [0, 1], then 8 bits: within half a level.
        assert!((back.pixels[1][0] - 1.0).abs() < 1e-6 && back.pixels[1][1] == 0.0);
        assert!((back.pixels[0][1] - 0.5).abs() <= 0.5 / 255.0 + 1e-6);
        let fake = dir.path().join("not-an-image.png");
        std::fs::write(&fake, b"text, not a PNG").unwrap();
        match Image::open(&fake).unwrap_err() {
            e @ BaseError::Image { .. } => {
                assert!(std::error::Error::source(&e).is_some(), "the decoder's error is kept")
            }
            other => panic!("expected an image error, got {other:?}"),
        }
        assert!(Image::new(2, 2, vec![[0.0; 3]; 3]).is_err());
        let short = Image { width: 2, height: 2, pixels: vec![[0.0; 3]; 3] };
        assert!(matches!(short.save_png(&dir.path().join("b.png")), Err(BaseError::Invalid { arg: "pixels", .. })));
        assert!(short.crop(0, 0, 2, false, false).is_none());
    }

    #[test]
    fn crops_flip_and_stay_inside() {
        let img = Image::new(3, 2, (0..6).map(|i| [i as f32; 3]).collect()).unwrap();
        let firsts = |v: Vec<[f32; 3]>| v.iter().map(|p| p[0]).collect::<Vec<_>>();
        assert_eq!(firsts(img.crop(1, 0, 2, false, false).unwrap()), [1.0, 2.0, 4.0, 5.0]);
        assert_eq!(firsts(img.crop(1, 0, 2, true, true).unwrap()), [5.0, 4.0, 2.0, 1.0]);
        assert!(img.crop(2, 0, 2, false, false).is_none());
    }
}
