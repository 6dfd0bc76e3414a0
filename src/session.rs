//! A training session from a configuration alone: the datasets `data.*` names, the
//! denoising repair's loss images prepared (and cached) when it is on, then the run.

use crate::config::{Config, DataSource};
use crate::data::{Dataset, FolderDataset, MixedDataset, SynthDataset};
use crate::denoised::{DenoisedLossImages, DenoiserSource, LossImages, cache_denoised, denoiser_for};
use crate::error::Result;
use crate::run::{Event, RunData, Summary, train};
use allday_denoise::Guard;
use candle_core::Device;
use std::sync::atomic::AtomicBool;

pub use crate::data::Split;

/// The sample offsets of `config` in the loader's order: the target 0 first.
pub fn offsets(config: &Config) -> Vec<i32> {
    let mut o = vec![0];
    o.extend(config.data.frames.iter().copied().filter(|&f| f != 0));
    o
}

/// Opens `split` of the dataset `config.data` describes, at the network resolution.
pub fn open_dataset(config: &Config, split: Split) -> Result<Box<dyn Dataset>> {
    let d = &config.data;
    let offsets = offsets(config);
    match d.source {
        DataSource::Synth => {
            let stride = if split == Split::Train { d.stride } else { 1 };
            Ok(Box::new(SynthDataset::open(&d.path, split, stride, &offsets, d.width, d.height)?))
        }
        DataSource::Folder => {
            let stride = if split == Split::Train { d.stride } else { 1 };
            Ok(Box::new(FolderDataset::open(&d.path, split, stride, &offsets, d.width, d.height)?))
        }
        DataSource::Robotcar => {
            let mut parts = robotcar_parts(config, split)?;
            if d.path.join("prepare.toml").is_file() {
                Ok(parts.remove(0).1)
            } else {
                // Several traversals: evenly weighted for training (docs/robotcar.md).
                Ok(Box::new(MixedDataset::new(parts, split == Split::Train)?))
            }
        }
        DataSource::Kitti => {
            let stride = if split == Split::Train { d.stride } else { 1 };
            Ok(Box::new(crate::data::KittiDataset::open(
                &d.path,
                &d.split_dir,
                split,
                stride,
                &offsets,
                d.width,
                d.height,
            )?))
        }
    }
}

/// The prepared RobotCar traversals under `data.path`: the folder itself when it holds a
/// `prepare.toml`, else each sub-folder that does (e.g. `day/` and `night/`), named by its
/// folder (the name evaluation reports it under).
pub fn robotcar_parts(config: &Config, split: Split) -> Result<Vec<(String, Box<dyn Dataset>)>> {
    let d = &config.data;
    let stride = if split == Split::Train { d.stride } else { 1 };
    let offsets = offsets(config);
    let dirs = crate::data::sequence_dirs(&d.path, "prepare.toml", "prepared RobotCar traversal")?;
    dirs.iter()
        .map(|dir| {
            let name = if dir == &d.path {
                "robotcar".to_string()
            } else {
                dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
            };
            let data = crate::data::RobotcarDataset::open(dir, split, stride, &offsets, d.width, d.height)?;
            Ok((name, Box::new(data) as Box<dyn Dataset>))
        })
        .collect()
}

/// What the session reports besides the run's events.
#[derive(Debug)]
pub enum Preparation {
    /// Fine-tuning the denoiser: (step, loss).
    DenoiserStep(usize, f64),
    /// Preparing the loss images: (done, total).
    Denoised(usize, usize),
}

/// The denoising repair's preparation for `train_set`: the denoiser (`repairs.denoiser`,
/// else the shipped one; fine-tuned into `<run>/denoiser.safetensors` when
/// `repairs.denoiser_finetune_steps` asks) and every training frame's loss image through
/// the guard into `<run>/denoised/` (both cached).
pub fn prepare_loss_images(
    config: &Config,
    train_set: &dyn Dataset,
    device: &Device,
    mut on_prepare: impl FnMut(Preparation),
) -> Result<LossImages> {
    let files = train_set.image_files();
    let r = &config.repairs;
    let source =
        if r.denoiser.as_os_str().is_empty() { DenoiserSource::Shipped } else { DenoiserSource::File(&r.denoiser) };
    let finetuned = config.run.dir.join("denoiser.safetensors");
    let (net, id) =
        denoiser_for(&source, r.denoiser_finetune_steps, &finetuned, &files, config.seed, device, |s, l| {
            on_prepare(Preparation::DenoiserStep(s, l))
        })?;
    let guard =
        r.denoise_guard.then_some(Guard { raw_below: r.guard_raw_below, denoised_above: r.guard_denoised_above });
    let cache = config.run.dir.join("denoised");
    cache_denoised(&net, &id, guard, &files, &cache, device, |d, t| on_prepare(Preparation::Denoised(d, t)))
}

/// Trains `config`: opens its data, prepares the denoised loss images when the denoising
/// repair is on ([`prepare_loss_images`]), and runs [`train`].
pub fn train_session(
    config: &Config,
    resume: bool,
    stop: &AtomicBool,
    device: &Device,
    mut on_prepare: impl FnMut(Preparation),
    on_event: impl FnMut(Event<'_>),
) -> Result<Summary> {
    let train_set = open_dataset(config, Split::Train)?;
    let val_set = open_dataset(config, Split::Val).ok().filter(|v| !v.is_empty());
    let denoised;
    let train_data: &dyn Dataset = if config.repairs.denoising {
        let loss_images = prepare_loss_images(config, train_set.as_ref(), device, &mut on_prepare)?;
        denoised = DenoisedLossImages::new(train_set.as_ref(), loss_images.map);
        &denoised
    } else {
        train_set.as_ref()
    };
    let data = RunData { train: train_data, val: val_set.as_deref() };
    train(config, data, resume, stop, device, on_event)
}
