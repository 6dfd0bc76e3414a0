//! The running mean of the networks' weights over the last part of a run: stochastic
//! weight averaging (Izmailov et al., 2018) on the run's own schedule. A small run wanders
//! by 0.1 Abs Rel between checkpoints 50 steps apart (docs/results.md §7); the mean of its
//! weights over the last half holds what single end points only touch. Batch-norm
//! statistics are averaged with the weights, not recomputed. The sums travel with each
//! checkpoint ([`SUMS_FILE`]) so a resumed run continues them; the mean is a checkpoint of
//! its own (`checkpoints/average`), for `eval` and `predict`.

use crate::checkpoint::{RunState, begin_folder, finish_folder, read_state};
use crate::error::{AlldayError, Result};
use crate::train::Trainer;
use candle_core::{DType, Device, Tensor};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The sums of a checkpoint's running average (keys `depth/<name>`, `motion/<name>`).
pub const SUMS_FILE: &str = "average.safetensors";

/// The networks, by the stem of their weight file in a checkpoint.
const NETWORKS: [&str; 2] = ["depth", "motion"];

fn err(path: &Path, reason: impl std::fmt::Display) -> AlldayError {
    AlldayError::Checkpoint { path: path.to_path_buf(), reason: reason.to_string() }
}

/// A running sum of network weights and how many were added.
#[derive(Debug, Default)]
pub struct WeightAverage {
    sums: HashMap<String, Sum>,
    count: usize,
}

/// One tensor's running sum: f32 tensors are summed on the host in place (no copy of the
/// networks per addition), any other keeps its newest value.
#[derive(Debug)]
enum Sum {
    F32 { values: Vec<f32>, shape: Vec<usize> },
    Newest(Tensor),
}

impl Sum {
    fn first(t: &Tensor) -> Result<Self> {
        Ok(match t.dtype() {
            DType::F32 => Sum::F32 { values: t.flatten_all()?.to_vec1::<f32>()?, shape: t.dims().to_vec() },
            _ => Sum::Newest(t.copy()?),
        })
    }

    fn shape(&self) -> &[usize] {
        match self {
            Sum::F32 { shape, .. } => shape,
            Sum::Newest(t) => t.dims(),
        }
    }

    fn add(&mut self, t: &Tensor) -> Result<()> {
        match self {
            Sum::F32 { values, .. } if t.dtype() == DType::F32 => add_into(values, t),
            _ => {
                *self = Sum::Newest(t.copy()?);
                Ok(())
            }
        }
    }

    /// The sum (`scale` 1) or the mean (`scale` 1/n) as a tensor.
    fn tensor(&self, scale: f32) -> Result<Tensor> {
        Ok(match self {
            Sum::F32 { values, shape } => Tensor::from_vec(
                values.iter().map(|v| v * scale).collect::<Vec<f32>>(),
                shape.as_slice(),
                &Device::Cpu,
            )?,
            Sum::Newest(t) => t.clone(),
        })
    }
}

/// `acc += t` element by element, reading a contiguous CPU tensor in place.
fn add_into(acc: &mut [f32], t: &Tensor) -> Result<()> {
    let (storage, layout) = t.storage_and_layout();
    if let (candle_core::Storage::Cpu(cpu), Some((start, end))) = (&*storage, layout.contiguous_offsets()) {
        let values = &cpu.as_slice::<f32>()?[start..end];
        acc.iter_mut().zip(values).for_each(|(a, v)| *a += v);
        return Ok(());
    }
    drop(storage);
    let values = t.flatten_all()?.to_vec1::<f32>()?;
    acc.iter_mut().zip(&values).for_each(|(a, v)| *a += v);
    Ok(())
}

impl WeightAverage {
    /// An empty average.
    pub fn new() -> Self {
        Self::default()
    }

    /// How many sets of weights were added.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Adds the trainer's current weights (both networks, running statistics included).
    pub fn add(&mut self, trainer: &Trainer) -> Result<()> {
        let mut tensors = Vec::new();
        for (net, params) in [("depth", trainer.depth.params()), ("motion", trainer.motion.params())] {
            for (name, var) in params.named() {
                tensors.push((format!("{net}/{name}"), var.as_tensor().clone()));
            }
        }
        self.add_tensors(tensors, Path::new("the trainer"))
    }

    /// Adds the weights of checkpoint folder `dir`.
    pub fn add_checkpoint(&mut self, dir: &Path) -> Result<()> {
        let mut tensors = Vec::new();
        for net in NETWORKS {
            let path = dir.join(format!("{net}.safetensors"));
            let file =
                candle_core::safetensors::load(&path, &Device::Cpu).map_err(|e| AlldayError::tensors(&path, e))?;
            tensors.extend(file.into_iter().map(|(name, t)| (format!("{net}/{name}"), t)));
        }
        self.add_tensors(tensors, dir)
    }

    /// Adds one set of weights; after the first, it must hold the same names and shapes.
    fn add_tensors(&mut self, tensors: Vec<(String, Tensor)>, source: &Path) -> Result<()> {
        if self.count == 0 {
            self.sums = tensors.iter().map(|(k, t)| Ok((k.clone(), Sum::first(t)?))).collect::<Result<_>>()?;
            self.count = 1;
            return Ok(());
        }
        if tensors.len() != self.sums.len() || tensors.iter().any(|(k, _)| !self.sums.contains_key(k)) {
            return Err(err(source, "holds other tensors than the weights averaged so far"));
        }
        // Checked before anything is added, so an error leaves the sums as they were.
        for (name, t) in &tensors {
            let before = self.sums[name].shape();
            if before != t.dims() {
                return Err(err(source, format!("`{name}` has shape {:?}, {:?} before", t.dims(), before)));
            }
        }
        for (name, t) in &tensors {
            if let Some(sum) = self.sums.get_mut(name) {
                sum.add(&t.to_device(&Device::Cpu)?)?;
            }
        }
        self.count += 1;
        Ok(())
    }

    fn tensors(&self, scale: f32) -> Result<HashMap<String, Tensor>> {
        self.sums.iter().map(|(k, s)| Ok((k.clone(), s.tensor(scale)?))).collect()
    }

    /// Writes the sums into checkpoint folder `dir` (the count goes into its state).
    pub fn save_sums(&self, dir: &Path) -> Result<()> {
        let path = dir.join(SUMS_FILE);
        candle_core::safetensors::save(&self.tensors(1.0)?, &path).map_err(|e| AlldayError::tensors(&path, e))
    }

    /// Reads the sums of `count` sets of weights from checkpoint folder `dir`.
    pub fn load_sums(dir: &Path, count: usize) -> Result<Self> {
        let path = dir.join(SUMS_FILE);
        let file = candle_core::safetensors::load(&path, &Device::Cpu).map_err(|e| AlldayError::tensors(&path, e))?;
        let sums = file.iter().map(|(k, t)| Ok((k.clone(), Sum::first(t)?))).collect::<Result<_>>()?;
        Ok(WeightAverage { sums, count })
    }

    /// The mean, per network (names as in the networks' weight files).
    fn means(&self) -> Result<[HashMap<String, Tensor>; 2]> {
        let mut out = [HashMap::new(), HashMap::new()];
        for (key, t) in self.tensors(1.0 / self.count.max(1) as f32)? {
            let Some((net, name)) = key.split_once('/') else { continue };
            let Some(i) = NETWORKS.iter().position(|&n| n == net) else { continue };
            out[i].insert(name.to_string(), t);
        }
        Ok(out)
    }

    /// Writes the mean as checkpoint folder `out` (the two weight files and `state`),
    /// atomically; an existing `out` is replaced once the new one is complete. It has no
    /// optimiser state: it cannot be resumed.
    pub fn write_mean(&self, out: &Path, state: &RunState) -> Result<()> {
        if self.count == 0 {
            return Err(AlldayError::Invalid { arg: "average", reason: "no weights were added".into() });
        }
        let means = self.means()?;
        let tmp = begin_folder(out)?;
        for (net, mean) in NETWORKS.into_iter().zip(means) {
            let path = tmp.join(format!("{net}.safetensors"));
            candle_core::safetensors::save(&mean, &path).map_err(|e| AlldayError::tensors(&path, e))?;
        }
        finish_folder(&tmp, out, state)
    }
}

/// Writes the mean of the network weights of `checkpoints` (of one run: the same seed and
/// random streams) to the new folder `out`, with the last one's `state.json`. Every
/// checkpoint is read and checked before anything is written; `out` must not exist.
pub fn average_checkpoints(checkpoints: &[PathBuf], out: &Path) -> Result<()> {
    let (Some(last), true) = (checkpoints.last(), checkpoints.len() >= 2) else {
        return Err(AlldayError::Invalid { arg: "checkpoints", reason: "averaging needs at least two".into() });
    };
    if out.exists() {
        return Err(err(out, "already exists; the average is written into a new folder"));
    }
    let state = read_state(last)?;
    let mut average = WeightAverage::new();
    for dir in checkpoints {
        let other = read_state(dir)?;
        if (other.seed, &other.rng_key) != (state.seed, &state.rng_key) {
            return Err(err(&dir.join("state.json"), format!("belongs to another run (seed) than {}", last.display())));
        }
        average.add_checkpoint(dir)?;
    }
    average.write_mean(out, &RunState { average_count: 0, ..state })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::FORMAT_VERSION;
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
            average_count: 0,
            average_from: 0,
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
        let scratch = tempfile::Builder::new().prefix("allday-average-").tempdir().unwrap();
        let root = scratch.path().to_path_buf();
        let cpu = Device::Cpu;
        let (a, b, out) = (root.join("a"), root.join("b"), root.join("avg"));
        let counter = |n: u32| Tensor::new(&[n], &cpu).unwrap();
        write(&a, &[("x", Tensor::new(&[1f32, 2., -4.], &cpu).unwrap()), ("n", counter(3))], 7);
        write(&b, &[("x", Tensor::new(&[3f32, 6., 0.], &cpu).unwrap()), ("n", counter(5))], 7);
        average_checkpoints(&[a.clone(), b.clone()], &out).unwrap();
        let depth = candle_core::safetensors::load(out.join("depth.safetensors"), &cpu).unwrap();
        assert_eq!(depth["x"].to_vec1::<f32>().unwrap(), vec![2., 4., -2.]);
        assert_eq!(depth["n"].to_vec1::<u32>().unwrap(), vec![5]);
        assert_eq!(read_state(&out).unwrap(), state(7));
        assert!(!out.join("optimiser.safetensors").exists(), "an average cannot be resumed");

        // Nothing is overwritten; mismatches name the file.
        let e = average_checkpoints(&[a.clone(), b.clone()], &out).unwrap_err().to_string();
        assert!(e.contains("already exists"), "{e}");
        let c = root.join("c");
        write(&c, &[("x", Tensor::new(&[1f32, 2.], &cpu).unwrap()), ("n", counter(1))], 7);
        let e = average_checkpoints(&[a.clone(), c.clone()], &root.join("o1")).unwrap_err().to_string();
        assert!(e.contains("`depth/x` has shape [2]") && e.contains("/c:"), "{e}");
        let d = root.join("d");
        write(&d, &[("y", Tensor::new(&[1f32, 2., 3.], &cpu).unwrap()), ("n", counter(1))], 7);
        let e = average_checkpoints(&[a.clone(), d], &root.join("o2")).unwrap_err().to_string();
        assert!(e.contains("other tensors"), "{e}");
        let f = root.join("f");
        write(&f, &[("x", Tensor::new(&[1f32, 2., 3.], &cpu).unwrap()), ("n", counter(1))], 8);
        let e = average_checkpoints(&[a.clone(), f], &root.join("o3")).unwrap_err().to_string();
        assert!(e.contains("another run"), "{e}");
        assert!(average_checkpoints(&[a], &root.join("o4")).is_err(), "one checkpoint is no average");
        assert!(!root.join("o1").exists() && !root.join("o2").exists() && !root.join("o3").exists());
    }
}
