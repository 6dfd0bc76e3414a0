//! RGB images on the host (f32 in [0, 1] for clean images; noisy ones may leave it), their
//! loading, and conversion to and from `[B,3,H,W]` tensors.

use crate::error::{DenoiseError, Result};
use candle_core::{Device, Tensor};
use std::path::{Path, PathBuf};

/// A row-major RGB image of `f32`.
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
    /// An image from its pixels; `pixels.len()` must be `width * height`.
    pub fn new(width: usize, height: usize, pixels: Vec<[f32; 3]>) -> Result<Self> {
        if pixels.len() != width * height || width == 0 || height == 0 {
            return Err(DenoiseError::invalid("pixels", format!("{} pixels for {width}x{height}", pixels.len())));
        }
        Ok(Image { width, height, pixels })
    }

    /// Reads a PNG or other 8/16-bit image file as RGB in [0, 1].
    pub fn open(path: &Path) -> Result<Self> {
        let img = image::open(path).map_err(|e| DenoiseError::image(path, e))?.to_rgb32f();
        let (w, h) = img.dimensions();
        let pixels = img.pixels().map(|p| p.0).collect();
        Image::new(w as usize, h as usize, pixels)
    }

    /// Writes the image as an 8-bit PNG (values clamped to [0, 1]).
    pub fn save_png(&self, path: &Path) -> Result<()> {
        let img = image::RgbImage::from_fn(self.width as u32, self.height as u32, |x, y| {
            let p = self.pixels[y as usize * self.width + x as usize];
            image::Rgb(p.map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8))
        });
        img.save(path).map_err(|e| DenoiseError::image(path, e))
    }

    /// The `[1,3,H,W]` tensor of this image.
    pub fn to_tensor(&self, device: &Device) -> Result<Tensor> {
        let n = self.width * self.height;
        let mut chw = vec![0f32; 3 * n];
        for (i, p) in self.pixels.iter().enumerate() {
            for c in 0..3 {
                chw[c * n + i] = p[c];
            }
        }
        Ok(Tensor::from_vec(chw, (1, 3, self.height, self.width), device)?)
    }

    /// Image `index` of a `[B,3,H,W]` tensor.
    pub fn from_tensor(t: &Tensor, index: usize) -> Result<Self> {
        let (_, c, h, w) = t.dims4()?;
        if c != 3 {
            return Err(DenoiseError::invalid("t", format!("must have 3 channels, got {:?}", t.dims())));
        }
        let chw: Vec<f32> = t.get(index)?.to_dtype(candle_core::DType::F32)?.flatten_all()?.to_vec1()?;
        let n = w * h;
        Image::new(w, h, (0..n).map(|i| [chw[i], chw[n + i], chw[2 * n + i]]).collect())
    }

    /// The `size x size` crop at (`x0`, `y0`), optionally flipped horizontally and/or vertically.
    pub fn crop(&self, x0: usize, y0: usize, size: usize, flip_x: bool, flip_y: bool) -> Vec<[f32; 3]> {
        let mut out = Vec::with_capacity(size * size);
        for y in 0..size {
            let sy = y0 + if flip_y { size - 1 - y } else { y };
            for x in 0..size {
                let sx = x0 + if flip_x { size - 1 - x } else { x };
                out.push(self.pixels[sy * self.width + sx]);
            }
        }
        out
    }
}

/// Whether `path` names an image the readers take (PNG or JPEG, any case).
pub fn is_image_file(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
}

/// The PNG / JPEG files of a folder, sorted by name (possibly none).
pub fn image_paths(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| DenoiseError::io(dir, e))?;
    let mut paths: Vec<PathBuf> =
        entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| is_image_file(p)).collect();
    paths.sort();
    Ok(paths)
}

/// Every PNG / JPEG in a folder (sorted by name), read as RGB in [0, 1].
pub fn load_folder(dir: &Path) -> Result<Vec<Image>> {
    let paths = image_paths(dir)?;
    if paths.is_empty() {
        return Err(DenoiseError::file(dir, "no PNG or JPEG images in the folder"));
    }
    paths.iter().map(|p| Image::open(p)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unreadable_folders_and_images_keep_their_causes() {
        let missing = Path::new("no/such/folder");
        match image_paths(missing) {
            Err(DenoiseError::Io { path, source }) => {
                assert_eq!(path, missing);
                assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
            }
            other => panic!("expected DenoiseError::Io, got {other:?}"),
        }
        let scratch = tempfile::Builder::new().prefix("allday-denoise-image-").tempdir().unwrap();
        let dir = scratch.path().to_path_buf();
        std::fs::create_dir_all(&dir).unwrap();
        let fake = dir.join("not-an-image.png");
        std::fs::write(&fake, b"text, not a PNG").unwrap();
        let err = Image::open(&fake).unwrap_err();
        assert!(matches!(&err, DenoiseError::Image { path, .. } if *path == fake), "{err:?}");
        assert!(std::error::Error::source(&err).is_some(), "the decoder's error is kept");
    }
}
