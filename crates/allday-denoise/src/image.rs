//! The denoiser's images (allday-base's RGB `Image`): folders of them, and their
//! conversion to and from `[B,3,H,W]` tensors.

use crate::error::{DenoiseError, Result};
use candle_core::{Device, Tensor};
use std::path::{Path, PathBuf};

pub use allday_base::Image;

/// Images as `[B,3,H,W]` tensors and back.
pub trait ImageTensors: Sized {
    /// `images` (one size, at least one) as a `[N,3,H,W]` tensor.
    fn stack(images: &[&Self], device: &Device) -> Result<Tensor>;
    /// The `[1,3,H,W]` tensor of this image.
    fn to_tensor(&self, device: &Device) -> Result<Tensor> {
        Self::stack(&[self], device)
    }
    /// Image `index` of a `[B,3,H,W]` tensor.
    fn from_tensor(t: &Tensor, index: usize) -> Result<Self>;
}

impl ImageTensors for Image {
    fn stack(images: &[&Self], device: &Device) -> Result<Tensor> {
        let Some(first) = images.first() else {
            return Err(DenoiseError::invalid("images", "need at least one image"));
        };
        let (w, h) = (first.width, first.height);
        if let Some(other) = images.iter().find(|i| (i.width, i.height) != (w, h)) {
            return Err(DenoiseError::invalid(
                "images",
                format!("{}x{} among {w}x{h} images", other.width, other.height),
            ));
        }
        let mut chw = Vec::with_capacity(images.len() * 3 * w * h);
        for image in images {
            for c in 0..3 {
                chw.extend(image.pixels.iter().map(|p| p[c]));
            }
        }
        Ok(Tensor::from_vec(chw, (images.len(), 3, h, w), device)?)
    }

    fn from_tensor(t: &Tensor, index: usize) -> Result<Self> {
        let (b, c, h, w) = t.dims4()?;
        if c != 3 || index >= b {
            return Err(DenoiseError::invalid("t", format!("need image {index} of [B,3,H,W], got {:?}", t.dims())));
        }
        let chw: Vec<f32> = t.get(index)?.to_dtype(candle_core::DType::F32)?.flatten_all()?.to_vec1()?;
        let n = w * h;
        Ok(Image::new(w, h, (0..n).map(|i| [chw[i], chw[n + i], chw[2 * n + i]]).collect())?)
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
    paths.iter().map(|p| Ok(Image::open(p)?)).collect()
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
        let err = load_folder(&dir).unwrap_err();
        assert!(matches!(&err, DenoiseError::Image { path, .. } if *path == fake), "{err:?}");
        assert!(std::error::Error::source(&err).is_some(), "the decoder's error is kept");
    }
}
