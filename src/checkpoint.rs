//! Checkpoints of a run: `<run>/checkpoints/step-<n>/` holding `depth.safetensors`,
//! `motion.safetensors`, `optimiser.safetensors` (Adam's moments by parameter name) and
//! `state.json` (step, epoch, counters, learning rate, RNG record, best metric, the
//! configuration). A checkpoint is written into `step-<n>.tmp/` and renamed into place,
//! so a crash or a full disk never leaves a half-written checkpoint where a complete one
//! is expected, and older checkpoints are deleted only after the new one is complete.
//! `checkpoints/best/` holds the weights and `state.json` only ([`save_weights`]).

use crate::average::WeightAverage;
use crate::error::{AlldayError, Result};
use crate::train::Trainer;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Version of the checkpoint layout.
pub const FORMAT_VERSION: u32 = 1;

/// The best validation result so far.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Best {
    /// Step of the best checkpoint.
    pub step: usize,
    /// Validation photometric loss there (lower is better).
    pub val_photometric: f64,
}

/// What `state.json` holds besides the tensors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    /// Layout version ([`FORMAT_VERSION`]).
    pub format_version: u32,
    /// Steps taken; the resumed run's next step.
    pub step: usize,
    /// Adam's update count (differs from `step` by the skipped steps).
    pub adam_steps: usize,
    /// The learning rate at the time.
    pub learning_rate: f64,
    /// Non-finite steps in a row when saved.
    pub nan_streak: usize,
    /// Non-finite steps in total.
    pub skipped_steps: usize,
    /// Seconds of training so far (over every resumed part).
    pub elapsed_s: f64,
    /// The run's seed. Every random stream (epoch order, augmentation, loss noise) is a
    /// child of it keyed by epoch or step, so (seed, step) is the whole RNG state.
    pub seed: u64,
    /// The root stream's ChaCha8 key, hex (a check that the build derives the same streams).
    pub rng_key: String,
    /// Best validation result so far.
    pub best: Option<Best>,
    /// The configuration, as TOML.
    pub config: String,
    /// Sets of weights in the run's running average (`average.safetensors` beside), 0
    /// when it has none.
    #[serde(default)]
    pub average_count: usize,
    /// The step the running average started at (`run.average_from` when it began).
    #[serde(default)]
    pub average_from: usize,
}

/// The checkpoint folder of step `step` under `run_dir`.
pub fn step_dir(run_dir: &Path, step: usize) -> PathBuf {
    run_dir.join("checkpoints").join(format!("step-{step:08}"))
}

/// The best checkpoint's folder.
pub fn best_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints").join("best")
}

/// Complete step checkpoints under `run_dir`, oldest first.
pub fn list(run_dir: &Path) -> Vec<(usize, PathBuf)> {
    let Ok(entries) = std::fs::read_dir(run_dir.join("checkpoints")) else { return Vec::new() };
    let mut found: Vec<(usize, PathBuf)> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter_map(|p| {
            let name = p.file_name()?.to_str()?;
            let step = name.strip_prefix("step-")?.parse().ok()?;
            Some((step, p))
        })
        .collect();
    found.sort();
    found
}

/// The newest complete checkpoint under `run_dir`.
pub fn latest(run_dir: &Path) -> Option<PathBuf> {
    list(run_dir).pop().map(|(_, p)| p)
}

/// Writes the trainer, `state` and the sums of the run's weight average (where it has one)
/// to `dir` atomically (a temporary folder renamed into place; an existing `dir` is
/// replaced only once the new one is complete).
pub fn save(dir: &Path, trainer: &Trainer, state: &RunState, average: Option<&WeightAverage>) -> Result<()> {
    let tmp = begin_folder(dir)?;
    write_networks(&tmp, trainer)?;
    let moments = trainer.optimiser().moments()?;
    let optimiser = tmp.join("optimiser.safetensors");
    candle_core::safetensors::save(&moments, &optimiser).map_err(|e| AlldayError::tensors(&optimiser, e))?;
    if let Some(average) = average.filter(|a| a.count() > 0) {
        average.save_sums(&tmp)?;
    }
    finish_folder(&tmp, dir, state)
}

/// Writes only the networks' weights and `state` to `dir`, atomically: a checkpoint to
/// evaluate, predict with or start from (`model.init`), a third of a full one's size
/// because it has no optimiser state, so it cannot be resumed. The best checkpoint is one.
pub fn save_weights(dir: &Path, trainer: &Trainer, state: &RunState) -> Result<()> {
    let tmp = begin_folder(dir)?;
    write_networks(&tmp, trainer)?;
    finish_folder(&tmp, dir, state)
}

/// The two weight files every checkpoint folder has.
fn write_networks(tmp: &Path, trainer: &Trainer) -> Result<()> {
    trainer.depth.params().save(tmp.join("depth.safetensors"))?;
    trainer.motion.params().save(tmp.join("motion.safetensors"))?;
    Ok(())
}

/// A fresh `<dir>.tmp/` to write a checkpoint into (any leftover of a crash removed).
pub(crate) fn begin_folder(dir: &Path) -> Result<PathBuf> {
    let tmp = dir.with_extension("tmp");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| AlldayError::write(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| AlldayError::write(&tmp, e))?;
    Ok(tmp)
}

/// Writes `state.json` into `tmp` and renames `tmp` into place as `dir`; an existing
/// `dir` is set aside first and deleted only once the new one is in place.
pub(crate) fn finish_folder(tmp: &Path, dir: &Path, state: &RunState) -> Result<()> {
    let json = serde_json::to_string_pretty(state)
        .map_err(|source| AlldayError::RunState { path: dir.join("state.json"), source })?;
    std::fs::write(tmp.join("state.json"), json).map_err(|e| AlldayError::write(&tmp.join("state.json"), e))?;
    let old = dir.with_extension("old");
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(|e| AlldayError::write(dir, e))?;
    }
    std::fs::rename(tmp, dir).map_err(|e| AlldayError::write(dir, e))?;
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(|e| AlldayError::write(&old, e))?;
    }
    Ok(())
}

/// Reads a checkpoint's `state.json`.
pub fn read_state(dir: &Path) -> Result<RunState> {
    let path = dir.join("state.json");
    let text = std::fs::read_to_string(&path).map_err(|source| AlldayError::Read { path: path.clone(), source })?;
    let state: RunState =
        serde_json::from_str(&text).map_err(|source| AlldayError::RunState { path: path.clone(), source })?;
    if state.format_version != FORMAT_VERSION {
        return Err(AlldayError::Checkpoint {
            path,
            reason: format!("format_version {} (this build reads {FORMAT_VERSION})", state.format_version),
        });
    }
    Ok(state)
}

/// Loads the networks' weights of checkpoint `dir` into `trainer`, and its optimiser state
/// and step; returns the state. Every tensor must be present with its shape.
pub fn restore(dir: &Path, trainer: &mut Trainer) -> Result<RunState> {
    let state = read_state(dir)?;
    load_networks(dir, &trainer.depth, &trainer.motion)?;
    let path = dir.join("optimiser.safetensors");
    let moments =
        candle_core::safetensors::load(&path, &candle_core::Device::Cpu).map_err(|e| AlldayError::tensors(&path, e))?;
    trainer
        .restore(state.step, &moments, state.adam_steps)
        .map_err(|e| AlldayError::InCheckpoint { path: path.clone(), source: Box::new(e) })?;
    Ok(state)
}

/// Loads only the weights of checkpoint `dir` (for evaluation and prediction).
pub fn load_networks(dir: &Path, depth: &allday_nets::DepthNet, motion: &allday_nets::MotionNet) -> Result<()> {
    let same = |k: &str| Some(k.to_string());
    let keep = |_: &str, t: candle_core::Tensor, _: &[usize]| Ok(t);
    depth.params().load_from(dir.join("depth.safetensors"), same, keep)?;
    motion.params().load_from(dir.join("motion.safetensors"), same, keep)?;
    Ok(())
}

/// What `model.init` held.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InitSource {
    /// An allday checkpoint folder: both networks.
    Checkpoint,
    /// Monodepth2's depth network (its `encoder.pth` + `depth.pth` converted into one
    /// safetensors file): the depth network; the motion network stays random.
    Monodepth2Depth,
    /// torchvision ResNet weights: both encoders; the decoders stay random.
    TorchvisionEncoder,
}

/// Starts a fresh run's networks from `init` (`model.init`): an allday checkpoint folder,
/// a Monodepth2 depth network file (keys `encoder.*` and `decoder.*`) or a torchvision
/// ResNet file (keys `conv1.weight`, `layer1.0...`), safetensors or PyTorch `.pth`, told
/// apart by their contents. Every
/// tensor the chosen networks need must be there with its shape; errors name the path.
pub fn initialise_from(
    init: &Path,
    depth: &allday_nets::DepthNet,
    motion: &allday_nets::MotionNet,
) -> Result<InitSource> {
    let bad =
        |reason: &str| AlldayError::Checkpoint { path: init.to_path_buf(), reason: format!("model.init: {reason}") };
    if init.is_dir() {
        load_networks(init, depth, motion)?;
        return Ok(InitSource::Checkpoint);
    }
    if !init.is_file() {
        return Err(bad("no such file or folder"));
    }
    let tensors = allday_nets::params::read_tensors(init)?;
    if tensors.keys().any(|k| k.starts_with("decoder.")) {
        depth.params().load(init)?;
        Ok(InitSource::Monodepth2Depth)
    } else if tensors.contains_key("conv1.weight") {
        depth.load_torchvision_encoder(init)?;
        motion.load_torchvision_encoder(init)?;
        Ok(InitSource::TorchvisionEncoder)
    } else {
        Err(bad("neither an allday checkpoint folder, a Monodepth2 depth network (decoder.* keys) nor torchvision \
             ResNet weights (conv1.weight)"))
    }
}

/// Deletes all but the newest `keep` step checkpoints (the best is a separate copy).
pub fn prune(run_dir: &Path, keep: usize) -> Result<()> {
    let found = list(run_dir);
    let excess = found.len().saturating_sub(keep.max(1));
    for (_, path) in found.into_iter().take(excess) {
        std::fs::remove_dir_all(&path).map_err(|e| AlldayError::write(&path, e))?;
    }
    Ok(())
}

/// The checkpoint folder of the weight average of a run ([`crate::average`]).
pub fn average_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints").join("average")
}

/// Lower-case hex of `bytes`.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unreadable_run_state_is_a_typed_error_with_its_cause() {
        let dir = tempfile::tempdir().unwrap();
        match read_state(dir.path()).unwrap_err() {
            AlldayError::Read { path, source } => {
                assert_eq!((path, source.kind()), (dir.path().join("state.json"), std::io::ErrorKind::NotFound));
            }
            other => panic!("expected a read error, got {other:?}"),
        }
        std::fs::write(dir.path().join("state.json"), "{\"step\": 3,").unwrap();
        match read_state(dir.path()).unwrap_err() {
            AlldayError::RunState { path, source } => {
                assert_eq!(path, dir.path().join("state.json"));
                assert!(source.is_eof(), "a truncated file: {source}");
            }
            other => panic!("expected a state.json error, got {other:?}"),
        }
    }
}
