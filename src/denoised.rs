//! The denoising repair's loss images: a frozen Neighbor2Neighbor model (the shipped one,
//! the user's, or either fine-tuned on the training frames and cached), every training
//! frame denoised once at its own resolution into a cache folder — through the guard,
//! which keeps the raw frame where the frame's estimated noise is low, so denoising can
//! only help — and a dataset wrapper that hands those frames to the loss while the
//! networks keep seeing the raw ones.

use crate::data::{DataError, Dataset, Sample, load_frame};
use crate::error::{AlldayError, Result};
use allday_denoise::image::{Image, ImageTensors};
use allday_denoise::{Denoiser, DenoiserTrainer, Guard, Guarded, Noise, TrainConfig, Unet};
use candle_core::Device;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Where the denoiser comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum DenoiserSource<'a> {
    /// The model shipped with allday ([`Unet::shipped`]).
    Shipped,
    /// A Neighbor2Neighbor safetensors checkpoint.
    File(&'a Path),
}

impl DenoiserSource<'_> {
    /// Loads the model.
    pub fn load(&self, device: &Device) -> Result<Unet> {
        Ok(match self {
            DenoiserSource::Shipped => Unet::shipped(device)?,
            DenoiserSource::File(path) => Unet::load(path, device)?,
        })
    }

    /// Names the model for a cache index (a file by path and size: a retrained model
    /// invalidates the cache).
    pub fn id(&self) -> String {
        match self {
            DenoiserSource::Shipped => Unet::shipped_id(),
            DenoiserSource::File(path) => file_id(path),
        }
    }
}

fn file_id(path: &Path) -> String {
    format!("{} ({} bytes)", path.display(), std::fs::metadata(path).map(|m| m.len()).unwrap_or(0))
}

/// The denoiser of `source`, or, with `finetune_steps > 0`, that model fine-tuned for so
/// many Neighbor2Neighbor steps on (at most 256 of) `files` (noisy frames are all it
/// needs) and saved at `finetuned` — loaded from there when it exists. Returns the model
/// and its cache id. `on_step(step, loss)` reports the fine-tuning.
pub fn denoiser_for(
    source: &DenoiserSource<'_>,
    finetune_steps: usize,
    finetuned: &Path,
    files: &[PathBuf],
    seed: u64,
    device: &Device,
    mut on_step: impl FnMut(usize, f64),
) -> Result<(Unet, String)> {
    if finetune_steps == 0 {
        return Ok((source.load(device)?, source.id()));
    }
    if finetuned.is_file() {
        return Ok((Unet::load(finetuned, device)?, file_id(finetuned)));
    }
    let stride = files.len().div_ceil(256).max(1);
    let images = files.iter().step_by(stride).map(|f| Image::open(f)).collect::<std::result::Result<Vec<_>, _>>()?;
    if images.is_empty() {
        return Err(AlldayError::Invalid {
            arg: "files",
            reason: "no training frames to fine-tune the denoiser on".into(),
        });
    }
    let net = source.load(device)?;
    let side = images.iter().map(|i| i.width.min(i.height)).min().unwrap_or(0);
    let crop = if side >= 128 { 128 } else { 64 };
    // Fine-tuning: half Neighbor2Neighbor's initial learning rate, the full regulariser
    // from the start (the model is trained already).
    let config =
        TrainConfig { steps: finetune_steps, batch: 8, crop, seed, learning_rate: 1.5e-4, ..Default::default() };
    DenoiserTrainer::new(&net, config, Noise::AsIs)?.run(&images, |log| on_step(log.step, log.loss))?;
    if let Some(parent) = finetuned.parent() {
        std::fs::create_dir_all(parent).map_err(|source| AlldayError::Write { path: parent.into(), source })?;
    }
    net.save(finetuned)?;
    Ok((net, file_id(finetuned)))
}

/// The loss images of a training set: the map from source frame to loss image, and what
/// the guard decided for each frame (in the order of the files).
#[derive(Clone, Debug, PartialEq)]
pub struct LossImages {
    /// Source frame -> cached loss image.
    pub map: HashMap<PathBuf, PathBuf>,
    /// Per source frame: its estimated noise and the denoised weight (1 without a guard).
    pub frames: Vec<(PathBuf, Guarded)>,
}

impl LossImages {
    /// How many frames took any of the denoised image (weight > 0).
    pub fn denoised_count(&self) -> usize {
        self.frames.iter().filter(|(_, g)| g.weight > 0.0).count()
    }
}

/// Denoises every file of `files` into `cache` (as `<index>.png`, with `index.txt`
/// naming the model and guard, then the source of each line, and `guard.csv` what the
/// guard decided per frame), skipping images already there; a cache made for other files,
/// another model or another guard is rebuilt. Without a `guard` the loss image is the
/// denoised frame. `on_image(done, total)` reports progress.
pub fn cache_denoised(
    net: &Unet,
    model_id: &str,
    guard: Option<Guard>,
    files: &[PathBuf],
    cache: &Path,
    device: &Device,
    mut on_image: impl FnMut(usize, usize),
) -> Result<LossImages> {
    let err = |p: &Path, source: std::io::Error| AlldayError::Write { path: p.to_path_buf(), source };
    if let Some(g) = guard {
        g.validate()?;
    }
    let index_path = cache.join("index.txt");
    let mut index = format!("# model {model_id}\n# guard {guard:?}\n");
    for f in files {
        index.push_str(&format!("{}\n", f.display()));
    }
    if std::fs::read_to_string(&index_path).ok().as_deref() != Some(index.as_str()) && cache.exists() {
        std::fs::remove_dir_all(cache).map_err(|e| err(cache, e))?;
    }
    std::fs::create_dir_all(cache).map_err(|e| err(cache, e))?;
    std::fs::write(&index_path, &index).map_err(|e| err(&index_path, e))?;
    let denoiser = Denoiser::new(net);
    let mut map = HashMap::new();
    let mut frames = Vec::with_capacity(files.len());
    for (i, file) in files.iter().enumerate() {
        let out = cache.join(format!("{i:06}.png"));
        let raw = Image::open(file)?;
        // The estimate is cheap (one 3x3 filter): recomputed for cached frames too.
        let decided = match guard {
            Some(g) => g.decide(&raw)?,
            None => Guarded { sigma: f64::NAN, weight: 1.0 },
        };
        if !out.is_file() {
            // A frame the guard keeps raw is not run through the network at all.
            let loss = if decided.weight > 0.0 {
                let denoised = Image::from_tensor(&denoiser.denoise(&raw.to_tensor(device)?)?, 0)?;
                allday_denoise::blend(&raw, &denoised, decided.weight)?
            } else {
                raw
            };
            // Written under a temporary name first: a killed run leaves no truncated PNG.
            let tmp = cache.join(format!("{i:06}.tmp.png"));
            loss.save_png(&tmp)?;
            std::fs::rename(&tmp, &out).map_err(|e| err(&out, e))?;
        }
        map.insert(file.clone(), out);
        frames.push((file.clone(), decided));
        on_image(i + 1, files.len());
    }
    let mut csv = String::from("file,estimated_sigma,denoised_weight\n");
    for (file, g) in &frames {
        csv.push_str(&format!("{},{:.5},{:.3}\n", file.display(), g.sigma, g.weight));
    }
    let csv_path = cache.join("guard.csv");
    std::fs::write(&csv_path, csv).map_err(|e| err(&csv_path, e))?;
    Ok(LossImages { map, frames })
}

/// A dataset whose loss images are the denoised frames of a cache (resized as the frames
/// are); the network inputs stay the raw frames.
pub struct DenoisedLossImages<'a> {
    inner: &'a dyn Dataset,
    cache: HashMap<PathBuf, PathBuf>,
}

impl<'a> DenoisedLossImages<'a> {
    /// Wraps `inner` with the map of [`cache_denoised`] ([`LossImages::map`]).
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
