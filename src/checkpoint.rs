//! Checkpoints of a run: `<run>/checkpoints/step-<n>/` holding `depth.safetensors`,
//! `motion.safetensors`, `optimiser.safetensors` (Adam's moments by parameter name) and
//! `state.json` (step, epoch, counters, learning rate, RNG record, best metric, the
//! configuration). A checkpoint is written into `step-<n>.tmp/` and renamed into place,
//! so a crash or a full disk never leaves a half-written checkpoint where a complete one
//! is expected, and older checkpoints are deleted only after the new one is complete.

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
}

fn io(path: &Path, e: impl std::fmt::Display) -> AlldayError {
    AlldayError::Checkpoint { path: path.to_path_buf(), reason: e.to_string() }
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

/// Writes the trainer and `state` to `dir` atomically (a temporary folder renamed into
/// place; an existing `dir` is replaced only once the new one is complete).
pub fn save(dir: &Path, trainer: &Trainer, state: &RunState) -> Result<()> {
    let tmp = dir.with_extension("tmp");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    trainer.depth.params().save(tmp.join("depth.safetensors"))?;
    trainer.motion.params().save(tmp.join("motion.safetensors"))?;
    let moments = trainer.optimiser().moments()?;
    let optimiser = tmp.join("optimiser.safetensors");
    candle_core::safetensors::save(&moments, &optimiser).map_err(|e| io(&optimiser, e))?;
    let json = serde_json::to_string_pretty(state).map_err(|e| io(dir, e))?;
    std::fs::write(tmp.join("state.json"), json).map_err(|e| io(&tmp.join("state.json"), e))?;
    let old = dir.with_extension("old");
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(|e| io(dir, e))?;
    }
    std::fs::rename(&tmp, dir).map_err(|e| io(dir, e))?;
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(|e| io(&old, e))?;
    }
    Ok(())
}

/// Reads a checkpoint's `state.json`.
pub fn read_state(dir: &Path) -> Result<RunState> {
    let path = dir.join("state.json");
    let text = std::fs::read_to_string(&path).map_err(|e| io(&path, e))?;
    let state: RunState = serde_json::from_str(&text).map_err(|e| io(&path, e))?;
    if state.format_version != FORMAT_VERSION {
        return Err(io(&path, format!("format_version {} (this build reads {FORMAT_VERSION})", state.format_version)));
    }
    Ok(state)
}

/// Loads the networks' weights of checkpoint `dir` into `trainer`, and its optimiser state
/// and step; returns the state. Every tensor must be present with its shape.
pub fn restore(dir: &Path, trainer: &mut Trainer) -> Result<RunState> {
    let state = read_state(dir)?;
    load_networks(dir, &trainer.depth, &trainer.motion)?;
    let path = dir.join("optimiser.safetensors");
    let moments = candle_core::safetensors::load(&path, &candle_core::Device::Cpu).map_err(|e| io(&path, e))?;
    trainer.restore(state.step, &moments, state.adam_steps).map_err(|e| io(&path, e))?;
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
        std::fs::remove_dir_all(&path).map_err(|e| io(&path, e))?;
    }
    Ok(())
}

/// The networks' weight files of a checkpoint.
const NETWORK_FILES: [&str; 2] = ["depth.safetensors", "motion.safetensors"];

/// The checkpoint folder of the weight average of a run's last checkpoints.
pub fn average_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints").join("average")
}

/// Writes the mean of the network weights of `checkpoints` (of one run) to `out`:
/// every floating-point tensor is the element-wise mean of theirs (batch-norm statistics
/// included), any other tensor the last one's, and `state.json` is the last one's. Averaging
/// the weights of a run's last checkpoints evens out the step-to-step wander of a small
/// run. The average is for evaluation and prediction: it has no optimiser state, so it
/// cannot be resumed. `out` must not exist; it is written atomically.
pub fn average(checkpoints: &[PathBuf], out: &Path) -> Result<()> {
    let (Some(last), true) = (checkpoints.last(), checkpoints.len() >= 2) else {
        return Err(AlldayError::Invalid { arg: "checkpoints", reason: "averaging needs at least two".into() });
    };
    if out.exists() {
        return Err(io(out, "already exists; the average is written into a new folder"));
    }
    let state = read_state(last)?;
    for dir in checkpoints {
        // One run: the same seed and random streams (its learning rate may change on the way).
        let other = read_state(dir)?;
        if (other.seed, &other.rng_key) != (state.seed, &state.rng_key) {
            return Err(io(&dir.join("state.json"), format!("belongs to another run (seed) than {}", last.display())));
        }
    }
    // Every file is read and checked before anything is written.
    let [depth, motion] = NETWORK_FILES.map(|file| mean_tensors(checkpoints, file));
    let means = [depth?, motion?];
    let tmp = out.with_extension("tmp");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    for (file, mean) in NETWORK_FILES.into_iter().zip(means) {
        let path = tmp.join(file);
        candle_core::safetensors::save(&mean, &path).map_err(|e| io(&path, e))?;
    }
    let json = serde_json::to_string_pretty(&state).map_err(|e| io(out, e))?;
    std::fs::write(tmp.join("state.json"), json).map_err(|e| io(&tmp.join("state.json"), e))?;
    std::fs::rename(&tmp, out).map_err(|e| io(out, e))?;
    Ok(())
}

/// The element-wise mean of the tensors of `file` in each of `checkpoints` (non-float
/// tensors: the last one's). Every checkpoint must hold the same names and shapes.
fn mean_tensors(checkpoints: &[PathBuf], file: &str) -> Result<std::collections::HashMap<String, candle_core::Tensor>> {
    let cpu = candle_core::Device::Cpu;
    let load = |dir: &PathBuf| {
        let path = dir.join(file);
        candle_core::safetensors::load(&path, &cpu).map_err(|e| io(&path, e))
    };
    let mut sum = load(&checkpoints[0])?;
    for dir in &checkpoints[1..] {
        let path = dir.join(file);
        let next = load(dir)?;
        if next.len() != sum.len() || next.keys().any(|k| !sum.contains_key(k)) {
            return Err(io(&path, format!("holds other tensors than {}", checkpoints[0].join(file).display())));
        }
        for (name, tensor) in next {
            let acc = &sum[&name];
            if acc.dims() != tensor.dims() {
                return Err(io(&path, format!("`{name}` has shape {:?}, {:?} elsewhere", tensor.dims(), acc.dims())));
            }
            let updated = if tensor.dtype().is_float() { (acc + &tensor)? } else { tensor };
            sum.insert(name, updated);
        }
    }
    let n = checkpoints.len() as f64;
    sum.into_iter()
        .map(|(name, t)| {
            let t = if t.dtype().is_float() { (t / n)? } else { t };
            Ok((name, t))
        })
        .collect()
}

/// Lower-case hex of `bytes`.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Tensor};
    use std::collections::HashMap;

    fn state(seed: u64) -> RunState {
        RunState {
            format_version: FORMAT_VERSION,
            step: 10,
            adam_steps: 10,
            learning_rate: 1e-4,
            nan_streak: 0,
            skipped_steps: 0,
            elapsed_s: 1.0,
            seed,
            rng_key: format!("{seed:02x}"),
            best: None,
            config: "[run]".into(),
        }
    }

    /// A checkpoint folder with `depth` as depth.safetensors and a one-tensor motion file.
    fn write(dir: &Path, depth: &[(&str, Tensor)], seed: u64) {
        std::fs::create_dir_all(dir).unwrap();
        let depth: HashMap<String, Tensor> = depth.iter().map(|(k, t)| (k.to_string(), t.clone())).collect();
        candle_core::safetensors::save(&depth, dir.join("depth.safetensors")).unwrap();
        let motion = HashMap::from([("w".to_string(), Tensor::new(&[1f32], &Device::Cpu).unwrap())]);
        candle_core::safetensors::save(&motion, dir.join("motion.safetensors")).unwrap();
        std::fs::write(dir.join("state.json"), serde_json::to_string(&state(seed)).unwrap()).unwrap();
    }

    #[test]
    fn average_is_the_mean_of_float_tensors_and_the_last_of_the_rest() {
        let root = std::env::temp_dir().join(format!("allday-average-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let cpu = Device::Cpu;
        let (a, b, out) = (root.join("a"), root.join("b"), root.join("avg"));
        let counter = |n: u32| Tensor::new(&[n], &cpu).unwrap();
        write(&a, &[("x", Tensor::new(&[1f32, 2., -4.], &cpu).unwrap()), ("n", counter(3))], 7);
        write(&b, &[("x", Tensor::new(&[3f32, 6., 0.], &cpu).unwrap()), ("n", counter(5))], 7);
        average(&[a.clone(), b.clone()], &out).unwrap();
        let depth = candle_core::safetensors::load(out.join("depth.safetensors"), &cpu).unwrap();
        assert_eq!(depth["x"].to_vec1::<f32>().unwrap(), vec![2., 4., -2.]);
        assert_eq!(depth["n"].to_vec1::<u32>().unwrap(), vec![5]);
        assert_eq!(read_state(&out).unwrap(), state(7));
        assert!(!out.join("optimiser.safetensors").exists(), "an average cannot be resumed");

        // Nothing is overwritten; mismatches name the file.
        let e = average(&[a.clone(), b.clone()], &out).unwrap_err().to_string();
        assert!(e.contains("already exists"), "{e}");
        let c = root.join("c");
        write(&c, &[("x", Tensor::new(&[1f32, 2.], &cpu).unwrap()), ("n", counter(1))], 7);
        let e = average(&[a.clone(), c.clone()], &root.join("o1")).unwrap_err().to_string();
        assert!(e.contains("`x` has shape [2]") && e.contains("c/depth.safetensors"), "{e}");
        let d = root.join("d");
        write(&d, &[("y", Tensor::new(&[1f32, 2., 3.], &cpu).unwrap()), ("n", counter(1))], 7);
        let e = average(&[a.clone(), d], &root.join("o2")).unwrap_err().to_string();
        assert!(e.contains("other tensors"), "{e}");
        let f = root.join("f");
        write(&f, &[("x", Tensor::new(&[1f32, 2., 3.], &cpu).unwrap()), ("n", counter(1))], 8);
        let e = average(&[a.clone(), f], &root.join("o3")).unwrap_err().to_string();
        assert!(e.contains("another run"), "{e}");
        assert!(average(&[a], &root.join("o4")).is_err(), "one checkpoint is no average");
        assert!(!root.join("o1").exists() && !root.join("o2").exists() && !root.join("o3").exists());
        std::fs::remove_dir_all(&root).unwrap();
    }
}
