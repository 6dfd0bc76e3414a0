//! The trainer's configuration: one TOML file with every hyper-parameter, defaults from the
//! paper's supplementary ("Training"), presets for the paper's variants, and errors that
//! name the file, key and line.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A configuration error, naming where the problem is.
#[derive(Debug, thiserror::Error)]
#[error(
    "{}{}{}{reason}",
    origin.as_ref().map(|p| format!("{}: ", p.display())).unwrap_or_default(),
    line.map(|l| format!("line {l}: ")).unwrap_or_default(),
    if key.is_empty() { String::new() } else { format!("`{key}`: ") }
)]
pub struct ConfigError {
    /// The file, when the configuration came from one.
    pub origin: Option<PathBuf>,
    /// 1-based line of the key in the file, when known.
    pub line: Option<usize>,
    /// Dotted key, e.g. `data.width`.
    pub key: String,
    /// What is wrong.
    pub reason: String,
}

/// The lighting-change repair.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LightingMode {
    /// No lighting transform (Monodepth2's loss).
    Off,
    /// Per-pixel contrast only.
    ScaleOnly,
    /// Per-pixel contrast and brightness (the paper's model).
    Affine,
}

/// How the residual-flow sparsity term reduces each scale's pixels (`loss.sparsity_reduction`;
/// [`allday_flow::SparsityReduction`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SparsityReduction {
    /// The pixel mean (the default; a deviation: `lambda_r` independent of the resolution).
    Mean,
    /// The paper's sum over the pixels of each scale.
    Sum,
}

impl From<SparsityReduction> for allday_flow::SparsityReduction {
    fn from(r: SparsityReduction) -> Self {
        match r {
            SparsityReduction::Mean => allday_flow::SparsityReduction::Mean,
            SparsityReduction::Sum => allday_flow::SparsityReduction::Sum,
        }
    }
}

/// Where training data comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DataSource {
    /// Sequences written by `allday-synth` under `data.path`.
    Synth,
    /// Prepared Oxford RobotCar data under `data.path`.
    Robotcar,
    /// A user's folder of image sequences with intrinsics (docs/data-formats.md).
    Folder,
    /// KITTI raw under `data.path`, split by the lists in `data.split_dir` (docs/kitti.md).
    Kitti,
}

/// The networks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// `resnet18` or `resnet50`.
    pub encoder: String,
    /// Output scales of the depth decoder used by the loss.
    pub scales: usize,
    /// Nearest depth, metres.
    pub min_depth: f64,
    /// Furthest depth, metres.
    pub max_depth: f64,
    /// Weights a fresh run starts from (empty: random): an allday checkpoint folder
    /// (`depth.safetensors` and `motion.safetensors`: fine-tuning), or a torchvision ResNet
    /// `.safetensors` of `model.encoder`'s depth (both encoders; conv1 of the motion
    /// encoder repeated over its frames, as Monodepth2 does). A resumed run ignores it.
    pub init: PathBuf,
    /// Where the dense heads (residual flow, C, B) of the previous frame come from
    /// (docs/training.md, "The step").
    pub dense_heads: DenseHeads,
    /// The lighting decoder reads every MotionNet encoder level through skips, not only
    /// the deepest map (a deviation from the paper; off).
    pub lighting_skips: bool,
}

/// Where the MotionNet's dense heads for the previous source frame come from. The pose
/// always reads each pair in temporal order (Monodepth2's convention).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DenseHeads {
    /// A second pass reads (target, previous) and its maps are used: the heads must tell
    /// from the images whether their second input is earlier or later.
    TargetFirst,
    /// Both heads predict maps on both frames' grids from the temporal-order pass, and the
    /// previous frame's loss uses the later (the target's) grid: one pass per source, and
    /// the heads always know the order of their inputs. A deviation from the paper, which
    /// has one set of maps.
    BothDirections,
    /// Only the lighting head predicts both directions; the flow stays target-first.
    LightingBothDirections,
}

/// The three repairs of the photometric loss, and auto-masking.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RepairConfig {
    /// Lighting-change transform.
    pub lighting: LightingMode,
    /// Residual flow added to the rigid reprojection.
    pub residual_flow: bool,
    /// Denoise the loss images with a frozen Neighbor2Neighbor model.
    pub denoising: bool,
    /// Denoiser checkpoint; empty: the model shipped with allday (docs/denoising.md).
    pub denoiser: PathBuf,
    /// Neighbor2Neighbor steps fine-tuning that denoiser on the training frames before
    /// use (saved as `<run>/denoiser.safetensors`); 0: use it as it is.
    pub denoiser_finetune_steps: usize,
    /// The guard: a frame whose estimated noise is low keeps its raw pixels in the loss
    /// image, so denoising can only help (docs/denoising.md); off: every loss image is the
    /// denoised frame.
    pub denoise_guard: bool,
    /// The guard's estimated noise sigma at or below which the loss image is the raw frame.
    pub guard_raw_below: f64,
    /// The guard's estimated noise sigma at or above which it is the denoised frame
    /// (linear blend between).
    pub guard_denoised_above: f64,
    /// Monodepth2's auto-masking of pixels that do not move.
    pub auto_masking: bool,
}

/// Loss weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossConfig {
    /// Weight of SSIM against L1 in the photometric error.
    pub ssim_weight: f64,
    /// lambda_g: edge-aware smoothness weight.
    pub smoothness: f64,
    /// Order of the smoothness term: 1, Monodepth2's (the paper's) first differences; 2,
    /// second differences (a deviation), which leave a plane's disparity ramp unpenalised.
    pub smoothness_order: usize,
    /// lambda_r: residual-flow sparsity weight.
    pub sparsity: f64,
    /// Pixel mean (default) or the paper's sum of the sparsity term at each scale.
    pub sparsity_reduction: SparsityReduction,
    /// The in-bounds mask M_t (the paper's Eq. 1, its baseline included), with zero
    /// padding; off: Monodepth2's border padding and no mask.
    pub in_bounds_mask: bool,
    /// Weight of the lighting head's own fit (a deviation; 0, the paper: off): the
    /// lighting-corrected warp against the target on every in-bounds pixel, the geometry
    /// detached, so C and B learn where auto-masking keeps the main term from them.
    pub lighting_fit: f64,
}

/// Optimiser and schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimConfig {
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Adam betas.
    pub betas: [f64; 2],
    /// Training epochs.
    pub epochs: usize,
    /// The learning rate is multiplied by `decay_factor` from this epoch on (0-based).
    pub decay_epoch: usize,
    /// Step-decay factor.
    pub decay_factor: f64,
}

/// Training data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataConfig {
    /// Dataset kind.
    pub source: DataSource,
    /// Dataset folder.
    pub path: PathBuf,
    /// Frame offsets of a sample; the target is 0.
    pub frames: Vec<i32>,
    /// Distance in raw frames between the target and a source (1 or 2).
    pub stride: usize,
    /// Network input width (a multiple of 32).
    pub width: usize,
    /// Network input height (a multiple of 32).
    pub height: usize,
    /// Samples per step.
    pub batch_size: usize,
    /// Monodepth2's colour jitter (p = 0.5) on the network inputs.
    pub color_jitter: bool,
    /// Horizontal flips (p = 0.5).
    pub flip: bool,
    /// KITTI only: a folder of Monodepth2 split lists (`train_files.txt`, `val_files.txt`,
    /// `test_files.txt`), e.g. a copy of Monodepth2's `splits/eigen_zhou`.
    pub split_dir: PathBuf,
}

/// Running, logging and checkpointing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Output folder of the run.
    pub dir: PathBuf,
    /// Steps between log lines.
    pub log_every: usize,
    /// Steps between checkpoints.
    pub checkpoint_every: usize,
    /// Checkpoints kept (besides the best).
    pub keep_last: usize,
    /// Stop after this many steps (0: run all epochs).
    pub max_steps: usize,
    /// Stop after this many minutes (0: no limit).
    pub max_minutes: f64,
    /// Non-finite steps in a row that stop the run.
    pub nan_patience: usize,
    /// From this step on, the run keeps the running mean of the networks' weights and
    /// writes it as `checkpoints/average` at its end (0: off).
    pub average_from: usize,
    /// Steps between the weights added to that mean.
    pub average_every: usize,
    /// Where the networks train: `cpu`, `cuda` or `cuda:N` (a CUDA build only; the
    /// `--device` flag overrides it).
    pub device: crate::device::DeviceSpec,
}

/// The whole configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The preset the file starts from (`baseline`, `nit`, `nit-dn`, `full`, and their
    /// `-cpu` variants); keys in the file override it.
    pub preset: String,
    /// Seed of initialisation, sampling, augmentation and noise.
    pub seed: u64,
    /// Networks.
    pub model: ModelConfig,
    /// Repairs.
    pub repairs: RepairConfig,
    /// Loss weights.
    pub loss: LossConfig,
    /// Optimiser.
    pub optim: OptimConfig,
    /// Data.
    pub data: DataConfig,
    /// Run control.
    pub run: RunConfig,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            encoder: "resnet18".into(),
            scales: 4,
            min_depth: 0.1,
            max_depth: 100.0,
            init: PathBuf::new(),
            dense_heads: DenseHeads::TargetFirst,
            lighting_skips: false,
        }
    }
}

impl Default for RepairConfig {
    fn default() -> Self {
        RepairConfig {
            lighting: LightingMode::Affine,
            residual_flow: true,
            denoising: true,
            denoiser: PathBuf::new(),
            denoiser_finetune_steps: 0,
            denoise_guard: true,
            guard_raw_below: allday_denoise::Guard::SHIPPED.raw_below,
            guard_denoised_above: allday_denoise::Guard::SHIPPED.denoised_above,
            auto_masking: true,
        }
    }
}

impl Default for LossConfig {
    fn default() -> Self {
        LossConfig {
            ssim_weight: 0.85,
            smoothness: 1e-3,
            smoothness_order: 1,
            sparsity: 1e-3,
            sparsity_reduction: SparsityReduction::Mean,
            in_bounds_mask: true,
            lighting_fit: 0.0,
        }
    }
}

impl Default for OptimConfig {
    fn default() -> Self {
        // 15 epochs as the paper; Monodepth2 decays x0.1 at 3/4 of training (15 of 20), so here at 10 of 15.
        OptimConfig { learning_rate: 1e-4, betas: [0.9, 0.99], epochs: 15, decay_epoch: 10, decay_factor: 0.1 }
    }
}

impl Default for DataConfig {
    fn default() -> Self {
        DataConfig {
            source: DataSource::Synth,
            path: PathBuf::from("runs/data/synth"),
            frames: vec![-1, 0, 1],
            stride: 1,
            width: 640,
            height: 384,
            batch_size: 8,
            color_jitter: true,
            flip: true,
            split_dir: PathBuf::new(),
        }
    }
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            dir: PathBuf::from("runs/train"),
            log_every: 10,
            checkpoint_every: 500,
            keep_last: 3,
            max_steps: 0,
            max_minutes: 0.0,
            nan_patience: 5,
            average_from: 0,
            average_every: 10,
            device: crate::device::DeviceSpec::Cpu,
        }
    }
}

impl Default for Config {
    fn default() -> Self {
        Config {
            preset: "full".into(),
            seed: 0,
            model: ModelConfig::default(),
            repairs: RepairConfig::default(),
            loss: LossConfig::default(),
            optim: OptimConfig::default(),
            data: DataConfig::default(),
            run: RunConfig::default(),
        }
    }
}

/// The names of the presets.
pub const PRESETS: [&str; 9] =
    ["baseline", "nit", "nit-dn", "full", "baseline-cpu", "nit-cpu", "nit-dn-cpu", "full-cpu", "quickstart"];

impl Config {
    /// A preset: `baseline` (plain Monodepth2), `nit` (+ lighting), `nit-dn` (+ denoising),
    /// `full` (+ residual flow); `-cpu` variants train at 192x96, batch 4.
    pub fn preset(name: &str) -> Result<Config, ConfigError> {
        if name == "quickstart" {
            return Ok(Self::quickstart());
        }
        let (base, cpu) = match name.strip_suffix("-cpu") {
            Some(b) => (b, true),
            None => (name, false),
        };
        let mut c = Config { preset: name.to_string(), ..Config::default() };
        let r = &mut c.repairs;
        match base {
            "baseline" => (r.lighting, r.residual_flow, r.denoising) = (LightingMode::Off, false, false),
            "nit" => (r.lighting, r.residual_flow, r.denoising) = (LightingMode::Affine, false, false),
            "nit-dn" => (r.lighting, r.residual_flow, r.denoising) = (LightingMode::Affine, false, true),
            "full" => (r.lighting, r.residual_flow, r.denoising) = (LightingMode::Affine, true, true),
            _ => {
                return Err(ConfigError {
                    origin: None,
                    line: None,
                    key: "preset".into(),
                    reason: format!("unknown preset {name:?} (expected one of {})", PRESETS.join(", ")),
                });
            }
        }
        if cpu {
            (c.data.width, c.data.height, c.data.batch_size) = (192, 96, 4);
        }
        Ok(c)
    }

    /// The `quickstart` preset: the full model at 128x64 (the decoders' minimum height),
    /// batch 4, the paper's learning rate, the shipped denoiser, epochs bounded by the time
    /// budget rather than their number.
    fn quickstart() -> Config {
        let mut c = Config { preset: "quickstart".into(), ..Config::default() };
        (c.data.width, c.data.height, c.data.batch_size) = (128, 64, 4);
        (c.optim.epochs, c.optim.decay_epoch) = (1000, 1000);
        (c.run.log_every, c.run.checkpoint_every, c.run.keep_last) = (5, 50, 2);
        // A tenth of Monodepth2's smoothness weight: with the weight average it lowers the
        // near road's error without the far rows' noise (docs/training.md, the quick-start).
        c.loss.smoothness = 1e-4;
        c
    }

    /// Parses a TOML document: the preset it names (default `full`), overridden by every
    /// key the document sets, then validated. `origin` names the file in errors.
    pub fn from_toml(text: &str, origin: Option<&Path>) -> Result<Config, ConfigError> {
        let located = |key: String, reason: String| ConfigError {
            origin: origin.map(Path::to_path_buf),
            line: line_of(text, &key),
            key,
            reason,
        };
        // Unknown keys and wrong types, with the parser's line numbers.
        let table: toml::Table = toml::from_str(text).map_err(|e| located(String::new(), e.to_string()))?;
        toml::from_str::<Config>(text).map_err(|e| ConfigError {
            origin: origin.map(Path::to_path_buf),
            line: e.span().map(|s| text[..s.start].matches('\n').count() + 1),
            key: String::new(),
            reason: e.message().to_string(),
        })?;
        let preset = table.get("preset").and_then(|v| v.as_str()).unwrap_or("full");
        let base = Config::preset(preset).map_err(|e| located("preset".into(), e.reason))?;
        let mut merged = toml::Value::try_from(&base).map_err(|e| located(String::new(), e.to_string()))?;
        overlay(&mut merged, &toml::Value::Table(table));
        let config: Config = merged.try_into().map_err(|e: toml::de::Error| located(String::new(), e.to_string()))?;
        config.validate().map_err(|(key, reason)| located(key, reason))?;
        Ok(config)
    }

    /// Reads a TOML file.
    pub fn from_file(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            origin: Some(path.to_path_buf()),
            line: None,
            key: String::new(),
            reason: e.to_string(),
        })?;
        Self::from_toml(&text, Some(path))
    }

    /// This configuration with `key=value` overrides (`--set`): dotted keys as in the file
    /// (`optim.learning_rate=3e-4`), values in TOML (a bare word that is not TOML is a
    /// string: `data.source=folder`), then validated. An unknown key, a wrong type or a
    /// missing `=` is an error naming the override.
    pub fn with_overrides(&self, sets: &[String]) -> Result<Config, ConfigError> {
        let fail = |key: &str, reason: String| ConfigError { origin: None, line: None, key: key.to_string(), reason };
        let mut merged = toml::Value::try_from(self).map_err(|e| fail("", e.to_string()))?;
        for set in sets {
            let (key, text) = set
                .split_once('=')
                .ok_or_else(|| fail(set, "an override is key=value (--set data.width=320)".into()))?;
            let key = key.trim();
            if key.is_empty() || key == "preset" {
                return Err(fail(set, "a preset is chosen with --preset or the file's `preset`, not --set".into()));
            }
            let value = toml::from_str::<toml::Table>(&format!("v = {text}"))
                .ok()
                .and_then(|mut t| t.remove("v"))
                .unwrap_or_else(|| toml::Value::String(text.trim().to_string()));
            let mut over = value;
            for part in key.rsplit('.') {
                over = toml::Value::Table(toml::Table::from_iter([(part.to_string(), over)]));
            }
            overlay(&mut merged, &over);
            let check: Result<Config, _> = merged.clone().try_into();
            check.map_err(|e: toml::de::Error| fail(key, format!("--set {set}: {}", e.message())))?;
        }
        let config: Config = merged.try_into().map_err(|e: toml::de::Error| fail("", e.message().to_string()))?;
        config.validate().map_err(|(key, reason)| fail(&key, reason))?;
        Ok(config)
    }

    /// The configuration as TOML (every key).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks values; the error is (dotted key, reason).
    pub fn validate(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, reason: String| Err((key.to_string(), reason));
        if !["resnet18", "resnet50"].contains(&self.model.encoder.as_str()) {
            return bad("model.encoder", format!("expected resnet18 or resnet50, got {:?}", self.model.encoder));
        }
        if !(1..=4).contains(&self.model.scales) {
            return bad("model.scales", format!("must be 1..=4, got {}", self.model.scales));
        }
        let (lo, hi) = (self.model.min_depth, self.model.max_depth);
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
            return bad("model.min_depth", format!("need 0 < min_depth < max_depth, got {lo} and {hi}"));
        }
        if !(self.loss.lighting_fit.is_finite() && self.loss.lighting_fit >= 0.0) {
            return bad("loss.lighting_fit", format!("must be a finite weight >= 0, got {}", self.loss.lighting_fit));
        }
        if !(1..=2).contains(&self.loss.smoothness_order) {
            return bad("loss.smoothness_order", format!("must be 1 or 2, got {}", self.loss.smoothness_order));
        }
        if !(0.0..=1.0).contains(&self.loss.ssim_weight) {
            return bad("loss.ssim_weight", format!("must be in [0, 1], got {}", self.loss.ssim_weight));
        }
        for (key, v) in [("loss.smoothness", self.loss.smoothness), ("loss.sparsity", self.loss.sparsity)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, format!("must be finite and >= 0, got {v}"));
            }
        }
        let o = &self.optim;
        if !(o.learning_rate.is_finite() && o.learning_rate > 0.0) {
            return bad("optim.learning_rate", format!("must be positive, got {}", o.learning_rate));
        }
        if o.betas.iter().any(|b| !(0.0..1.0).contains(b)) {
            return bad("optim.betas", format!("each must be in [0, 1), got {:?}", o.betas));
        }
        if o.epochs == 0 {
            return bad("optim.epochs", "must be at least 1".into());
        }
        if !(o.decay_factor.is_finite() && o.decay_factor > 0.0 && o.decay_factor <= 1.0) {
            return bad("optim.decay_factor", format!("must be in (0, 1], got {}", o.decay_factor));
        }
        let rp = &self.repairs;
        if rp.denoise_guard {
            if !(rp.guard_raw_below.is_finite() && rp.guard_raw_below >= 0.0) {
                return bad("repairs.guard_raw_below", format!("must be finite and >= 0, got {}", rp.guard_raw_below));
            }
            if !(rp.guard_denoised_above.is_finite() && rp.guard_denoised_above > rp.guard_raw_below) {
                return bad(
                    "repairs.guard_denoised_above",
                    format!(
                        "must be above repairs.guard_raw_below ({}), got {}",
                        rp.guard_raw_below, rp.guard_denoised_above
                    ),
                );
            }
        }
        let d = &self.data;
        if d.width == 0 || d.height == 0 || !d.width.is_multiple_of(32) || !d.height.is_multiple_of(32) {
            return bad(
                "data.width",
                format!("width and height must be positive multiples of 32, got {}x{}", d.width, d.height),
            );
        }
        if !d.frames.contains(&0) || d.frames.len() < 2 {
            return bad("data.frames", format!("must hold the target 0 and at least one source, got {:?}", d.frames));
        }
        if !(1..=2).contains(&d.stride) {
            return bad("data.stride", format!("must be 1 or 2, got {}", d.stride));
        }
        if d.batch_size == 0 {
            return bad("data.batch_size", "must be at least 1".into());
        }
        let r = &self.run;
        if r.log_every == 0 || r.checkpoint_every == 0 {
            return bad("run.log_every", "log_every and checkpoint_every must be at least 1".into());
        }
        if !(r.max_minutes.is_finite() && r.max_minutes >= 0.0) {
            return bad("run.max_minutes", format!("must be >= 0, got {}", r.max_minutes));
        }
        if r.nan_patience == 0 {
            return bad("run.nan_patience", "must be at least 1".into());
        }
        if r.average_every == 0 {
            return bad("run.average_every", "must be at least 1".into());
        }
        Ok(())
    }
}

/// Copies every key of `over` into `base`, recursing into tables.
fn overlay(base: &mut toml::Value, over: &toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(k) {
                    Some(existing) if existing.is_table() && v.is_table() => overlay(existing, v),
                    _ => {
                        b.insert(k.clone(), v.clone());
                    }
                }
            }
        }
        (b, o) => *b = o.clone(),
    }
}

/// The 1-based line where dotted `key` (`section.name`) is set in `text`, if it is.
fn line_of(text: &str, key: &str) -> Option<usize> {
    let (section, name) = key.rsplit_once('.').map_or(("", key), |(s, n)| (s, n));
    let name = name.split('/').next().unwrap_or(name);
    let mut current = String::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if let Some(s) = t.strip_prefix('[').and_then(|s| s.strip_suffix(']')) {
            current = s.trim().to_string();
        } else if current == section && t.split('=').next().is_some_and(|k| k.trim() == name) {
            return Some(i + 1);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_and_overrides() {
        let c = Config::from_toml("preset = \"baseline-cpu\"\n[data]\nwidth = 256\n", None).unwrap();
        assert_eq!(
            (c.repairs.lighting, c.repairs.residual_flow, c.repairs.denoising),
            (LightingMode::Off, false, false)
        );
        assert_eq!((c.data.width, c.data.height, c.data.batch_size), (256, 96, 4));
        let full = Config::from_toml("", None).unwrap();
        assert_eq!(full, Config::preset("full").unwrap());
        assert_eq!(Config::from_toml(&full.to_toml(), None).unwrap(), full);
        for p in PRESETS {
            assert!(Config::preset(p).unwrap().validate().is_ok(), "{p}");
        }
    }

    #[test]
    fn errors_name_file_key_and_line() {
        let file = Some(Path::new("train.toml"));
        let unknown = Config::from_toml("seed = 1\n[optim]\nlearning_rat = 0.1\n", file).unwrap_err().to_string();
        assert!(
            unknown.contains("train.toml") && unknown.contains("learning_rat") && unknown.contains("line 3"),
            "{unknown}"
        );
        let value = Config::from_toml("[data]\nbatch_size = 2\nwidth = 100\n", file).unwrap_err().to_string();
        assert!(
            value.contains("data.width") && value.contains("line 3") && value.contains("multiples of 32"),
            "{value}"
        );
        let preset = Config::from_toml("preset = \"fast\"\n", file).unwrap_err().to_string();
        assert!(preset.contains("preset") && preset.contains("fast") && preset.contains("line 1"), "{preset}");
        let kind = Config::from_toml("[repairs]\nlighting = \"strong\"\n", file).unwrap_err().to_string();
        assert!(kind.contains("strong") && kind.contains("line 2"), "{kind}");
        let guard = Config::from_toml("[repairs]\nguard_raw_below = 0.03\n", file).unwrap_err().to_string();
        assert!(guard.contains("repairs.guard_denoised_above") && guard.contains("0.03"), "{guard}");
        let base = Config::preset("baseline-cpu").unwrap();
        let sets = ["optim.learning_rate=3e-4", "data.source=folder", "data.path = my data", "model.scales=2"];
        let c = base.with_overrides(&sets.map(String::from)).unwrap();
        assert_eq!((c.optim.learning_rate, c.data.source, c.model.scales), (3e-4, DataSource::Folder, 2));
        assert_eq!((c.data.path.to_str(), c.data.width), (Some("my data"), base.data.width));
        for (set, names) in [
            ("optim.learning_rat=1", "learning_rat"),
            ("model.scales=many", "model.scales"),
            ("data.width", "data.width"),
            ("data.width=100", "data.width"),
            ("preset=nit", "preset"),
        ] {
            let err = base.with_overrides(&[set.to_string()]).unwrap_err().to_string();
            assert!(err.contains(names), "{set}: {err}");
        }
        let renamed = Config::from_toml("[repairs]\ndenoiser_steps = 100\n", file).unwrap_err().to_string();
        assert!(renamed.contains("denoiser_steps") && renamed.contains("line 2"), "{renamed}");
    }
}
