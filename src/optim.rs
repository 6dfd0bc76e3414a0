//! Adam (Kingma & Ba, as `torch.optim.Adam` without weight decay) with its moments held by
//! parameter name, so a checkpoint can save and restore them and a resumed run continues
//! exactly. candle-nn's `AdamW` keeps its moments private, which rules out resuming.

use crate::error::{AlldayError, Result};
use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use rayon::prelude::*;
use std::collections::HashMap;

/// Adam's hyper-parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamParams {
    /// Learning rate.
    pub learning_rate: f64,
    /// Decay of the first moment.
    pub beta1: f64,
    /// Decay of the second moment.
    pub beta2: f64,
    /// Added to the root of the second moment.
    pub eps: f64,
}

/// One parameter and its moments (kept on the host: the update is one fused pass).
struct Slot {
    name: String,
    var: Var,
    first: Vec<f32>,
    second: Vec<f32>,
}

/// Adam over named variables. The update of each parameter is one multi-threaded pass over
/// its values, gradient and moments on the host (candle's composed update makes about ten
/// full-size temporaries per parameter; measured, the difference is within noise of a
/// whole training step, but the host moments also make checkpoints a plain copy).
pub struct Adam {
    slots: Vec<Slot>,
    params: AdamParams,
    steps: usize,
}

/// Values of a tensor as a host vector of f32.
fn host(t: &Tensor) -> Result<Vec<f32>> {
    Ok(t.flatten_all()?.to_dtype(candle_core::DType::F32)?.to_vec1::<f32>()?)
}

/// Elements per parallel task of the update and the norm.
const CHUNK: usize = 1 << 14;

/// Runs `f` on the values of `t` as f32: in place for a contiguous f32 CPU tensor (no
/// copy of the 28 M parameters and gradients of a training step), else on a host copy.
fn with_values<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    if t.dtype() == candle_core::DType::F32 {
        let (storage, layout) = t.storage_and_layout();
        if let (candle_core::Storage::Cpu(candle_core::CpuStorage::F32(data)), Some((a, b))) =
            (&*storage, layout.contiguous_offsets())
        {
            return f(&data[a..b]);
        }
    }
    f(&host(t)?)
}

impl Adam {
    /// An optimiser over `vars` (name, variable), moments at zero.
    pub fn new(vars: Vec<(String, Var)>, params: AdamParams) -> Result<Self> {
        let slots = vars
            .into_iter()
            .map(|(name, var)| {
                let n = var.elem_count();
                Slot { name, var, first: vec![0.0; n], second: vec![0.0; n] }
            })
            .collect();
        Ok(Adam { slots, params, steps: 0 })
    }

    /// Updates taken so far (the `t` of the bias correction).
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The current hyper-parameters.
    pub fn params(&self) -> AdamParams {
        self.params
    }

    /// Sets the learning rate (for the step decay).
    pub fn set_learning_rate(&mut self, learning_rate: f64) {
        self.params.learning_rate = learning_rate;
    }

    /// The global L2 norm of the optimiser's variables' gradients (those that have one),
    /// read in place.
    pub fn gradient_norm(&self, grads: &GradStore) -> Result<f64> {
        let mut sq = 0.0f64;
        for slot in &self.slots {
            if let Some(g) = grads.get(slot.var.as_tensor()) {
                sq += with_values(g, |g| {
                    Ok(g.par_chunks(CHUNK).map(|c| c.iter().map(|&x| x as f64 * x as f64).sum::<f64>()).sum::<f64>())
                })?;
            }
        }
        Ok(sq.sqrt())
    }

    /// One update from `grads`, read in place; variables without a gradient are left as
    /// they are (their moments too), as PyTorch does for parameters whose `.grad` is `None`.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.steps += 1;
        let AdamParams { learning_rate, beta1, beta2, eps } = self.params;
        let t = self.steps as i32;
        let (c1, c2) = (1.0 - beta1.powi(t), 1.0 - beta2.powi(t));
        // PyTorch: p -= lr / c1 * m / (sqrt(v) / sqrt(c2) + eps), in f32.
        let (b1, b2, step_size, root_c2, eps) =
            (beta1 as f32, beta2 as f32, (learning_rate / c1) as f32, c2.sqrt() as f32, eps as f32);
        for slot in &mut self.slots {
            let Some(g) = grads.get(slot.var.as_tensor()) else { continue };
            let n = slot.first.len();
            let (first, second) = (&mut slot.first, &mut slot.second);
            // The updated values go to a fresh buffer that `Var::set` copies in: a variable's
            // storage cannot be borrowed mutably from outside candle.
            let updated = with_values(slot.var.as_tensor(), |p| {
                with_values(g, |g| {
                    if g.len() != n || p.len() != n {
                        return Err(AlldayError::Invalid {
                            arg: "grads",
                            reason: format!("`{}`: {} gradient values for {n} parameters", slot.name, g.len()),
                        });
                    }
                    // Written once, in parallel: zero-filling it first was a serial
                    // `memset` of every parameter per step.
                    let mut out: Vec<f32> = Vec::with_capacity(n);
                    out.spare_capacity_mut()[..n]
                        .par_chunks_mut(CHUNK)
                        .zip(p.par_chunks(CHUNK))
                        .zip(first.par_chunks_mut(CHUNK))
                        .zip(second.par_chunks_mut(CHUNK))
                        .zip(g.par_chunks(CHUNK))
                        .for_each(|((((o, p), m), v), g)| {
                            for i in 0..o.len() {
                                m[i] = b1 * m[i] + (1.0 - b1) * g[i];
                                v[i] = b2 * v[i] + (1.0 - b2) * g[i] * g[i];
                                o[i].write(p[i] - step_size * m[i] / (v[i].sqrt() / root_c2 + eps));
                            }
                        });
                    // SAFETY: the chunks above cover all `n` elements, each written once.
                    #[allow(unsafe_code)]
                    unsafe {
                        out.set_len(n)
                    };
                    Ok(out)
                })
            })?;
            let device = slot.var.device().clone();
            let updated = Tensor::from_vec(updated, slot.var.shape().clone(), &device)?.to_dtype(slot.var.dtype())?;
            slot.var.set(&updated)?;
        }
        Ok(())
    }

    /// The moments by name (`<name>.m`, `<name>.v`), for a checkpoint.
    pub fn moments(&self) -> Result<HashMap<String, Tensor>> {
        let mut out = HashMap::new();
        for slot in &self.slots {
            let shape = slot.var.shape().clone();
            let cpu = candle_core::Device::Cpu;
            out.insert(format!("{}.m", slot.name), Tensor::from_vec(slot.first.clone(), shape.clone(), &cpu)?);
            out.insert(format!("{}.v", slot.name), Tensor::from_vec(slot.second.clone(), shape, &cpu)?);
        }
        Ok(out)
    }

    /// Restores moments saved by [`moments`](Self::moments) and the step count; every
    /// parameter must be present with its shape.
    pub fn restore(&mut self, moments: &HashMap<String, Tensor>, steps: usize) -> Result<()> {
        for slot in &mut self.slots {
            let get = |suffix: &str| -> Result<Vec<f32>> {
                let key = format!("{}.{suffix}", slot.name);
                let t = moments.get(&key).ok_or_else(|| AlldayError::Invalid {
                    arg: "optimiser state",
                    reason: format!("no moment `{key}`"),
                })?;
                if t.dims() != slot.var.dims() {
                    return Err(AlldayError::Invalid {
                        arg: "optimiser state",
                        reason: format!("`{key}` is {:?}, the parameter {:?}", t.dims(), slot.var.dims()),
                    });
                }
                host(t)
            };
            (slot.first, slot.second) = (get("m")?, get("v")?);
        }
        self.steps = steps;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::Optimizer;

    #[test]
    fn matches_candle_adamw_without_weight_decay() {
        let dev = Device::Cpu;
        let init = Tensor::new(&[[0.5f32, -1.0], [2.0, 0.1]], &dev).unwrap();
        let (a, b) = (Var::from_tensor(&init).unwrap(), Var::from_tensor(&init).unwrap());
        let p = AdamParams { learning_rate: 0.05, beta1: 0.9, beta2: 0.99, eps: 1e-8 };
        let mut ours = Adam::new(vec![("w".into(), a.clone())], p).unwrap();
        let theirs_params = candle_nn::ParamsAdamW { lr: 0.05, beta1: 0.9, beta2: 0.99, eps: 1e-8, weight_decay: 0.0 };
        let mut theirs = candle_nn::AdamW::new(vec![b.clone()], theirs_params).unwrap();
        for _ in 0..5 {
            let loss = |v: &Var| v.as_tensor().sqr().unwrap().sum_all().unwrap() + v.as_tensor().sum_all().unwrap();
            ours.step(&loss(&a).unwrap().backward().unwrap()).unwrap();
            theirs.step(&loss(&b).unwrap().backward().unwrap()).unwrap();
        }
        let diff = (a.as_tensor() - b.as_tensor()).unwrap().abs().unwrap().max_all().unwrap();
        assert!(diff.to_scalar::<f32>().unwrap() < 1e-6);
        assert_ne!(a.as_tensor().to_vec2::<f32>().unwrap(), init.to_vec2::<f32>().unwrap());
        // Restoring the moments elsewhere continues identically.
        let c = Var::from_tensor(a.as_tensor()).unwrap();
        let mut resumed = Adam::new(vec![("w".into(), c.clone())], p).unwrap();
        resumed.restore(&ours.moments().unwrap(), ours.steps()).unwrap();
        let g = |v: &Var| v.as_tensor().sqr().unwrap().sum_all().unwrap().backward().unwrap();
        ours.step(&g(&a)).unwrap();
        resumed.step(&g(&c)).unwrap();
        assert_eq!(a.as_tensor().to_vec2::<f32>().unwrap(), c.as_tensor().to_vec2::<f32>().unwrap());
        let mut bad = HashMap::new();
        bad.insert("w.m".to_string(), Tensor::zeros(3, DType::F32, &dev).unwrap());
        let err = resumed.restore(&bad, 1).unwrap_err().to_string();
        assert!(err.contains("`w.m` is [3]"), "{err}");
    }
}
