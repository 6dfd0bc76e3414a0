//! Building parameters by name, with their initialisation declared where each layer is
//! built, and loading / saving them as safetensors with PyTorch's key names.
//!
//! Every network here owns a [`Params`]: a candle `VarMap` whose keys are exactly the
//! PyTorch `state_dict` keys (Monodepth2's and torchvision's), plus the initialiser of
//! each tensor. Parameters are created as zeros and then initialised from an explicit
//! seed ([`Params::initialise`]), because candle's CPU random source cannot be seeded.

use crate::error::{LayersError, Result};
use allday_ops::RandomTensors;
use allday_ops::SeededRng;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{Init, VarBuilder, VarMap};
use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

/// How a tensor starts before training.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InitKind {
    /// torchvision's ResNet convs: normal with std `sqrt(2 / fan_out)`.
    KaimingNormalFanOut,
    /// PyTorch's default for `nn.Conv2d` weights and biases: uniform in
    /// `±1 / sqrt(fan_in)` (`fan_in` of the layer, passed for biases).
    PytorchDefault {
        /// The layer's fan-in (`in_channels * k * k`).
        fan_in: usize,
    },
    /// Kaiming normal over the fan-in (`dims[1] * k * k`, PyTorch's rule for both
    /// `Conv2d` and `ConvTranspose2d` weights), times `scale`: std `scale * sqrt(2 / fan_in)`
    /// (Neighbor2Neighbor's UNet uses scale 0.1).
    KaimingNormalFanIn {
        /// Multiplies the standard deviation.
        scale: f64,
    },
    /// A constant (batch-norm weights 1, biases 0, running statistics 0 and 1, and the
    /// zero-initialised last layers of the flow and lighting heads).
    Const(f64),
}

/// The parameters and buffers of one network.
#[derive(Clone)]
pub struct Params {
    varmap: VarMap,
    inits: Arc<Mutex<Vec<(String, InitKind)>>>,
    device: Device,
}

impl std::fmt::Debug for Params {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Params").field("tensors", &self.varmap.all_vars().len()).finish()
    }
}

/// Hands out named tensors while a network is built.
#[derive(Clone)]
pub struct Builder {
    vb: VarBuilder<'static>,
    inits: Arc<Mutex<Vec<(String, InitKind)>>>,
}

impl Builder {
    /// A sub-builder whose names are prefixed by `name.`.
    pub fn pp(&self, name: impl ToString) -> Builder {
        Builder { vb: self.vb.pp(name.to_string()), inits: self.inits.clone() }
    }

    /// The tensor `name` of `shape` (created as zeros), with its initialiser recorded.
    pub fn get(&self, shape: &[usize], name: &str, init: InitKind) -> Result<Tensor> {
        let t = self.vb.get_with_hints(shape, name, Init::Const(0.0))?;
        let full = if self.vb.prefix().is_empty() { name.to_string() } else { format!("{}.{name}", self.vb.prefix()) };
        self.inits.lock().map_err(|_| LayersError::invalid("params", "poisoned lock"))?.push((full, init));
        Ok(t)
    }

    /// The device tensors are created on.
    pub fn device(&self) -> &Device {
        self.vb.device()
    }
}

/// Keys a Monodepth2 / torchvision checkpoint may hold that the networks do not use.
fn ignored_key(key: &str) -> bool {
    key.ends_with("num_batches_tracked")
        || key.starts_with("encoder.fc.")
        || key.starts_with("fc.")
        || matches!(key, "height" | "width" | "use_stereo")
}

impl Params {
    /// Empty parameters of `dtype` (f32 to train; f64 to verify) on `device`, and the
    /// builder that fills them.
    pub fn new(device: &Device, dtype: DType) -> (Params, Builder) {
        let varmap = VarMap::new();
        let inits = Arc::new(Mutex::new(Vec::new()));
        let vb = VarBuilder::from_varmap(&varmap, dtype, device);
        (Params { varmap: varmap.clone(), inits: inits.clone(), device: device.clone() }, Builder { vb, inits })
    }

    /// The underlying `VarMap` (for optimisers).
    pub fn varmap(&self) -> &VarMap {
        &self.varmap
    }

    /// All trainable variables (everything but batch-norm running statistics).
    pub fn trainable(&self) -> Vec<Var> {
        self.named().into_iter().filter(|(k, _)| !is_buffer(k)).map(|(_, v)| v).collect()
    }

    /// Every tensor by name, sorted by name.
    pub fn named(&self) -> Vec<(String, Var)> {
        let data = self.varmap.data().lock().map(|d| d.clone()).unwrap_or_default();
        let mut v: Vec<(String, Var)> = data.into_iter().collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    /// Number of trainable parameters (as PyTorch's `parameters()` counts them).
    pub fn num_parameters(&self) -> usize {
        self.named().iter().filter(|(k, _)| !is_buffer(k)).map(|(_, v)| v.elem_count()).sum()
    }

    /// Initialises every tensor from `seed` by its declared rule. Each tensor draws from its
    /// own stream (derived from its name), so adding a layer changes no other layer's
    /// initial values.
    pub fn initialise(&self, seed: u64) -> Result<()> {
        let base = SeededRng::new(seed);
        let inits = self.inits.lock().map_err(|_| LayersError::invalid("params", "poisoned lock"))?.clone();
        let vars: HashMap<String, Var> = self.named().into_iter().collect();
        for (name, kind) in inits {
            let Some(var) = vars.get(&name) else { continue };
            let dims = var.dims().to_vec();
            let mut rng = base.fork(name_stream(&name));
            let t = match kind {
                InitKind::Const(c) => Tensor::full(c as f32, dims.as_slice(), &self.device)?,
                InitKind::KaimingNormalFanOut => {
                    let fan_out = dims[0] * dims[2..].iter().product::<usize>();
                    rng.normal(dims.as_slice(), 0.0, (2.0 / fan_out as f64).sqrt(), DType::F32, &self.device)?
                }
                InitKind::KaimingNormalFanIn { scale } => {
                    let fan_in = dims.get(1).copied().unwrap_or(1) * dims[2..].iter().product::<usize>();
                    rng.normal(
                        dims.as_slice(),
                        0.0,
                        scale * (2.0 / fan_in.max(1) as f64).sqrt(),
                        DType::F32,
                        &self.device,
                    )?
                }
                InitKind::PytorchDefault { fan_in } => {
                    let b = 1.0 / (fan_in.max(1) as f64).sqrt();
                    rng.uniform(dims.as_slice(), -b, b, DType::F32, &self.device)?
                }
            };
            var.set(&t.to_dtype(var.dtype())?)?;
        }
        Ok(())
    }

    /// Sets tensor `name` (shape must match).
    pub fn set(&self, name: &str, value: &Tensor) -> Result<()> {
        let vars = self.named();
        let var = vars
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v)
            .ok_or_else(|| LayersError::invalid("name", format!("no tensor `{name}`")))?;
        if var.dims() != value.dims() {
            return Err(LayersError::invalid("value", format!("`{name}` is {:?}, got {:?}", var.dims(), value.dims())));
        }
        var.set(&value.to_dtype(var.dtype())?.to_device(&self.device)?)?;
        Ok(())
    }

    /// Saves every tensor (running statistics included) to a safetensors file, written to a
    /// temporary file first and renamed, so a crash never leaves a truncated checkpoint.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let tmp = path.with_extension("safetensors.tmp");
        let err = |source: Box<dyn std::error::Error + Send + Sync>| LayersError::CheckpointWrite {
            path: path.to_path_buf(),
            source,
        };
        self.varmap.save(&tmp).map_err(|e| err(Box::new(e)))?;
        std::fs::rename(&tmp, path).map_err(|e| err(Box::new(e)))
    }

    /// Loads the tensors of a checkpoint file ([`read_tensors`]: safetensors or `.pth`) by
    /// name, mapping each network key through `file_key` (e.g. adding or removing a prefix); `adapt` may reshape a file tensor
    /// for a key (used to repeat conv1 over stacked frames). Every network tensor must be
    /// present with its shape; extra file keys are ignored (Monodepth2's `height`,
    /// `width`, `use_stereo`, `num_batches_tracked`, the encoder's `fc`). Missing and
    /// mis-shaped tensors are listed by name in the error.
    pub fn load_from(
        &self,
        path: impl AsRef<Path>,
        file_key: impl Fn(&str) -> Option<String>,
        adapt: impl Fn(&str, Tensor, &[usize]) -> Result<Tensor>,
    ) -> Result<()> {
        let path = path.as_ref();
        let file = read_tensors(path)?;
        self.load_tensors(path, &file, file_key, adapt)
    }

    /// [`load_from`](Self::load_from) on tensors already read (e.g. from a checkpoint
    /// embedded in a binary); `origin` names them in errors.
    pub fn load_tensors(
        &self,
        origin: &Path,
        file: &HashMap<String, Tensor>,
        file_key: impl Fn(&str) -> Option<String>,
        adapt: impl Fn(&str, Tensor, &[usize]) -> Result<Tensor>,
    ) -> Result<()> {
        let (mut missing, mut misshaped) = (Vec::new(), Vec::new());
        let mut updates = Vec::new();
        for (name, var) in self.named() {
            let Some(key) = file_key(&name) else { continue };
            match file.get(&key) {
                None => missing.push(key),
                Some(t) => {
                    let t = adapt(&name, t.clone(), var.dims())?;
                    if t.dims() != var.dims() {
                        misshaped.push(format!("{key} (file {:?}, network {:?})", t.dims(), var.dims()));
                    } else {
                        updates.push((var, t));
                    }
                }
            }
        }
        if !missing.is_empty() || !misshaped.is_empty() {
            return Err(LayersError::CheckpointMismatch { path: origin.to_path_buf(), missing, misshaped });
        }
        for (var, t) in updates {
            var.set(&t.to_dtype(var.dtype())?.to_device(&self.device)?)?;
        }
        Ok(())
    }

    /// [`load_from`](Self::load_from) with identical names and no adaptation; keys the
    /// networks never use are ignored.
    pub fn load(&self, path: impl AsRef<Path>) -> Result<()> {
        self.load_from(path, |k| (!ignored_key(k)).then(|| k.to_string()), |_, t, _| Ok(t))
    }
}

/// The tensors of a checkpoint file by name: safetensors, or a PyTorch `.pth` / `.pt`
/// state dict read directly (candle's pickle reader), so torchvision and Monodepth2 files
/// need no conversion step.
pub fn read_tensors(path: &Path) -> Result<HashMap<String, Tensor>> {
    let err =
        |source: candle_core::Error| LayersError::CheckpointRead { path: path.to_path_buf(), source: Box::new(source) };
    let pytorch = path.extension().and_then(|e| e.to_str()).is_some_and(|e| matches!(e, "pth" | "pt"));
    if pytorch {
        Ok(candle_core::pickle::read_all(path).map_err(err)?.into_iter().collect())
    } else {
        candle_core::safetensors::load(path, &Device::Cpu).map_err(err)
    }
}

fn is_buffer(name: &str) -> bool {
    name.ends_with("running_mean") || name.ends_with("running_var")
}

/// A stable 64-bit stream id from a tensor name (FNV-1a).
fn name_stream(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}
