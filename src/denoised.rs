//! The denoising repair's loss images: a frozen Neighbor2Neighbor model (the user's, or one
//! trained here on the training frames and cached), every training frame denoised once at
//! its own resolution into a cache folder, and a dataset wrapper that hands those frames
//! to the loss while the networks keep seeing the raw ones.

use crate::data::{DataError, Dataset, Sample, load_frame};
use crate::error::{AlldayError, Result};
use allday_denoise::image::Image;
use allday_denoise::{Denoiser, Noise, TrainConfig, Trainer, Unet};
use candle_core::Device;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Loads the denoiser at `model`, or, when the file does not exist, trains one for `steps`
/// Neighbor2Neighbor steps on (at most 256 of) `files` and saves it there first.
/// `on_step(step, loss)` reports the training.
pub fn denoiser_for(
    model: &Path,
    files: &[PathBuf],
    steps: usize,
    seed: u64,
    device: &Device,
    mut on_step: impl FnMut(usize, f64),
) -> Result<Unet> {
    if model.is_file() {
        return Ok(Unet::load(model, device)?);
    }
    let stride = files.len().div_ceil(256).max(1);
    let images = files.iter().step_by(stride).map(|f| Image::open(f)).collect::<allday_denoise::Result<Vec<_>>>()?;
    if images.is_empty() {
        return Err(AlldayError::Invalid {
            arg: "files",
            reason: "no training frames to train the denoiser on".into(),
        });
    }
    let net = Unet::initialised_scaled(seed, 1.0, device)?;
    let side = images.iter().map(|i| i.width.min(i.height)).min().unwrap_or(0);
    let crop = if side >= 128 { 128 } else { 64 };
    let config = TrainConfig { steps, batch: 8, crop, seed, ..Default::default() };
    Trainer::new(&net, config, Noise::AsIs)?.run(&images, |log| on_step(log.step, log.loss))?;
    if let Some(parent) = model.parent() {
        std::fs::create_dir_all(parent)
            .map_err(|e| AlldayError::Checkpoint { path: parent.into(), reason: e.to_string() })?;
    }
    net.save(model)?;
    Ok(net)
}

/// Denoises every file of `files` into `cache` (as `<index>.png`, with `index.txt`
/// naming the source of each line and the model), skipping images already there; a cache
/// made for other files or another model is rebuilt. `on_image(done, total)` reports
/// progress. Returns the map from source file to denoised file.
pub fn cache_denoised(
    net: &Unet,
    model_id: &str,
    files: &[PathBuf],
    cache: &Path,
    device: &Device,
    mut on_image: impl FnMut(usize, usize),
) -> Result<HashMap<PathBuf, PathBuf>> {
    let err =
        |p: &Path, e: &dyn std::fmt::Display| AlldayError::Checkpoint { path: p.to_path_buf(), reason: e.to_string() };
    let index_path = cache.join("index.txt");
    let mut index = format!("# model {model_id}\n");
    for f in files {
        index.push_str(&format!("{}\n", f.display()));
    }
    if std::fs::read_to_string(&index_path).ok().as_deref() != Some(index.as_str()) && cache.exists() {
        std::fs::remove_dir_all(cache).map_err(|e| err(cache, &e))?;
    }
    std::fs::create_dir_all(cache).map_err(|e| err(cache, &e))?;
    std::fs::write(&index_path, &index).map_err(|e| err(&index_path, &e))?;
    let denoiser = Denoiser::new(net);
    let mut map = HashMap::new();
    for (i, file) in files.iter().enumerate() {
        let out = cache.join(format!("{i:06}.png"));
        if !out.is_file() {
            let image = Image::open(file)?;
            let clean = denoiser.denoise(&image.to_tensor(device)?)?;
            // Written under a temporary name first: a killed run leaves no truncated PNG.
            let tmp = cache.join(format!("{i:06}.tmp.png"));
            Image::from_tensor(&clean, 0)?.save_png(&tmp)?;
            std::fs::rename(&tmp, &out).map_err(|e| err(&out, &e))?;
        }
        map.insert(file.clone(), out);
        on_image(i + 1, files.len());
    }
    Ok(map)
}

/// A dataset whose loss images are the denoised frames of a cache (resized as the frames
/// are); the network inputs stay the raw frames.
pub struct DenoisedLossImages<'a> {
    inner: &'a dyn Dataset,
    cache: HashMap<PathBuf, PathBuf>,
}

impl<'a> DenoisedLossImages<'a> {
    /// Wraps `inner` with the map of [`cache_denoised`].
    pub fn new(inner: &'a dyn Dataset, cache: HashMap<PathBuf, PathBuf>) -> Self {
        DenoisedLossImages { inner, cache }
    }
}

impl Dataset for DenoisedLossImages<'_> {
    fn len(&self) -> usize {
        self.inner.len()
    }

    fn sample(&self, index: usize) -> std::result::Result<Sample, DataError> {
        let mut sample = self.inner.sample(index)?;
        let loss = sample
            .paths
            .iter()
            .zip(&sample.frames)
            .map(|(path, frame)| {
                let denoised = self.cache.get(path).ok_or_else(|| {
                    DataError::file(path, None, "no denoised copy in the cache (the cache was made for other files)")
                })?;
                load_frame(denoised, (frame.width, frame.height))
            })
            .collect::<std::result::Result<Vec<_>, _>>()?;
        sample.loss_frames = Some(loss);
        Ok(sample)
    }

    fn image_files(&self) -> Vec<PathBuf> {
        self.inner.image_files()
    }

    fn depth_truth(&self, index: usize) -> std::result::Result<Option<Vec<f32>>, DataError> {
        self.inner.depth_truth(index)
    }
}
