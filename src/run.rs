//! Running a training for real: epochs of shuffled batches loaded ahead on a second thread,
//! the step decay, a JSONL log and a loss-curve plot, validation every epoch, atomic
//! checkpoints (the last K and the best), resuming bit-for-bit, a budget in steps or
//! minutes, a stop flag (Ctrl-C), and a run of non-finite steps stopping the run with the
//! last good checkpoint intact.

use crate::average::WeightAverage;
use crate::checkpoint::{self, Best, RunState};
use crate::config::Config;
use crate::data::{Dataset, TensorBatch, load_batch};
use crate::error::{AlldayError, Result};
use crate::method::Batch;
use crate::train::{StepReport, Streams, Trainer};
use allday_eval::{DepthErrors, DepthMap, EvalConfig, evaluate_image};
use candle_core::{Device, Tensor};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;
use std::time::Instant;

/// The data of a run.
#[derive(Clone, Copy)]
pub struct RunData<'a> {
    /// Training samples.
    pub train: &'a dyn Dataset,
    /// Validation samples (evaluated every epoch), if any.
    pub val: Option<&'a dyn Dataset>,
}

/// A validation pass.
#[derive(Clone, Debug, PartialEq)]
pub struct Validation {
    /// Steps taken when it ran.
    pub step: usize,
    /// Mean photometric loss on the validation samples (networks in eval mode, the raw
    /// frames as loss images for every preset, so presets compare).
    pub photometric: f64,
    /// Depth errors against ground truth (tau = 50 m, median scaling), where the dataset
    /// has it.
    pub depth: Option<DepthErrors>,
    /// Samples evaluated.
    pub samples: usize,
}

/// What the run reports as it goes (for progress bars).
#[derive(Debug)]
pub enum Event<'a> {
    /// The run starts at `first_step` of `total_steps`.
    Start {
        /// First step of this invocation (0, or where a resumed run continues).
        first_step: usize,
        /// Steps of the whole run.
        total_steps: usize,
        /// Steps per epoch.
        steps_per_epoch: usize,
    },
    /// A step finished.
    Step {
        /// Its report.
        report: &'a StepReport,
        /// Learning rate used.
        learning_rate: f64,
        /// Throughput since this invocation started.
        samples_per_s: f64,
    },
    /// A validation pass finished.
    Validated(&'a Validation),
    /// A checkpoint was written.
    Checkpointed(&'a Path),
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// Every epoch (or `run.max_steps`) is done.
    Finished,
    /// `run.max_minutes` ran out.
    TimeLimit,
    /// The stop flag was raised (Ctrl-C); a checkpoint was written.
    Interrupted,
    /// `run.nan_patience` non-finite steps in a row; no checkpoint was written after them.
    NonFinite,
}

/// The end of a run.
#[derive(Clone, Debug)]
pub struct Summary {
    /// Steps taken in total (over resumed parts).
    pub steps: usize,
    /// Why it ended.
    pub stop: StopReason,
    /// The newest checkpoint.
    pub last_checkpoint: Option<PathBuf>,
    /// The best validation so far.
    pub best: Option<Best>,
    /// Non-finite steps skipped.
    pub skipped_steps: usize,
    /// Training seconds in total (over resumed parts).
    pub elapsed_s: f64,
    /// The last validation.
    pub last_validation: Option<Validation>,
    /// The weight average's checkpoint (`run.average_from`), where the run reached it.
    pub average: Option<PathBuf>,
}

/// Steps per epoch (the last partial batch is dropped, as Monodepth2's loader does).
pub fn steps_per_epoch(config: &Config, samples: usize) -> usize {
    samples / config.data.batch_size.max(1)
}

/// The learning rate in `epoch`: the step decay after `optim.decay_epoch`.
pub fn learning_rate_at(config: &Config, epoch: usize) -> f64 {
    let o = &config.optim;
    if epoch >= o.decay_epoch { o.learning_rate * o.decay_factor } else { o.learning_rate }
}

fn as_batch<'a>(b: &'a TensorBatch, offsets: &'a [i32]) -> Batch<'a> {
    Batch {
        target_input: &b.inputs[0],
        source_inputs: &b.inputs[1..],
        source_offsets: offsets,
        target_loss: &b.loss_images[0],
        source_loss: &b.loss_images[1..],
        k: &b.k,
        inv_k: &b.inv_k,
    }
}

/// The depth network's full-resolution prediction `[B,1,H,W]` (metres up to scale) for
/// `images` `[B,3,H,W]`, in eval mode.
pub fn predict_depth(trainer_depth: &allday_nets::DepthNet, images: &Tensor, config: &Config) -> Result<Tensor> {
    let disps = trainer_depth.forward(images, false)?;
    Ok(allday_nets::disp_to_depth(&disps[0], config.model.min_depth, config.model.max_depth)?)
}

/// Mean validation loss and depth errors of `trainer` on `data` (not empty).
pub fn validate(trainer: &Trainer, data: &dyn Dataset, device: &Device) -> Result<Validation> {
    let config = trainer.config();
    if data.is_empty() {
        return Err(AlldayError::Invalid { arg: "data", reason: "no validation samples".into() });
    }
    let stream = allday_ops::SeededRng::new(0);
    let offsets = crate::session::offsets(config);
    let (mut photometric, mut samples, mut errors) = (0.0, 0, Vec::new());
    let indices: Vec<usize> = (0..data.len()).collect();
    for chunk in indices.chunks(config.data.batch_size.max(1)) {
        let batch = load_batch(data, chunk, &stream, false, false, device)?;
        let losses = crate::method::training_loss(
            &trainer.depth,
            &trainer.motion,
            &as_batch(&batch, &offsets[1..]),
            config,
            &mut trainer.streams().loss(0),
            false,
        )?;
        photometric += losses.photometric * chunk.len() as f64;
        samples += chunk.len();
        let depth = predict_depth(&trainer.depth, &batch.inputs[0], config)?;
        let (_, _, h, w) = depth.dims4()?;
        for (row, &index) in chunk.iter().enumerate() {
            let Some(truth) = data.depth_truth(index)? else { continue };
            let pred = depth.get(row)?.flatten_all()?.to_vec1::<f32>()?;
            let gt = DepthMap::new(&truth, w, h, "truth")?;
            match evaluate_image(gt, DepthMap::new(&pred, w, h, "pred")?, &EvalConfig::default()) {
                Ok(e) => errors.push(e.errors),
                Err(allday_eval::EvalError::NoValidPixels { .. }) => {}
                Err(e) => return Err(e.into()),
            }
        }
    }
    Ok(Validation {
        step: trainer.steps_done(),
        photometric: photometric / samples.max(1) as f64,
        depth: DepthErrors::mean(&errors),
        samples,
    })
}

/// The run's JSONL log: one object per logged step or validation.
struct Log {
    file: std::fs::File,
    path: PathBuf,
}

impl Log {
    /// Opens `path` for appending, first dropping records of steps at or after `from`
    /// (left by a run that went past its last checkpoint before it was stopped).
    fn open(path: &Path, from: usize) -> Result<Self> {
        let err = |source: std::io::Error| AlldayError::Write { path: path.to_path_buf(), source };
        let kept: Vec<String> = match std::fs::read_to_string(path) {
            Ok(text) => text
                .lines()
                .filter(|l| {
                    serde_json::from_str::<serde_json::Value>(l)
                        .ok()
                        .and_then(|v| v.get("step").and_then(|s| s.as_u64()))
                        .is_some_and(|s| (s as usize) < from)
                })
                .map(str::to_string)
                .collect(),
            Err(_) => Vec::new(),
        };
        let mut body = kept.join("\n");
        if !body.is_empty() {
            body.push('\n');
        }
        std::fs::write(path, body).map_err(err)?;
        let file = std::fs::OpenOptions::new().append(true).open(path).map_err(err)?;
        Ok(Log { file, path: path.to_path_buf() })
    }

    fn write(&mut self, row: &impl serde::Serialize) -> Result<()> {
        let line =
            serde_json::to_string(row).map_err(|e| AlldayError::Invalid { arg: "log", reason: e.to_string() })?;
        writeln!(self.file, "{line}").map_err(|source| AlldayError::Write { path: self.path.clone(), source })
    }
}

/// A line of `log.jsonl` for a training step. Non-finite values are written as `null`
/// (JSON has no NaN).
#[derive(serde::Serialize)]
struct StepRow {
    step: usize,
    epoch: usize,
    learning_rate: f64,
    loss: Option<f64>,
    photometric: Option<f64>,
    smoothness: Option<f64>,
    sparsity: Option<f64>,
    grad_norm: Option<f64>,
    skipped: bool,
    samples_per_s: Option<f64>,
    elapsed_s: Option<f64>,
}

/// A line of `log.jsonl` for a validation pass.
#[derive(serde::Serialize)]
struct ValidationRow {
    step: usize,
    epoch: usize,
    val_photometric: Option<f64>,
    val_abs_rel: Option<f64>,
    val_d1: Option<f64>,
}

/// `v` where it is finite.
fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// What a checkpoint's `state.json` records at this point of the run.
fn state_of(trainer: &Trainer, counters: &Counters, elapsed_s: f64, lr: f64) -> RunState {
    let config = trainer.config();
    RunState {
        format_version: checkpoint::FORMAT_VERSION,
        step: trainer.steps_done(),
        adam_steps: trainer.optimiser().steps(),
        learning_rate: lr,
        nan_streak: counters.nan_streak,
        skipped_steps: counters.skipped,
        elapsed_s,
        seed: config.seed,
        rng_key: checkpoint::hex(&trainer.streams().root_state().seed),
        best: counters.best.clone(),
        config: config.to_toml(),
        average_count: counters.average.count(),
        average_from: config.run.average_from,
    }
}

/// The counters a checkpoint carries besides the tensors; they continue on resume.
#[derive(Debug, Default)]
struct Counters {
    /// Non-finite steps in a row, up to now.
    nan_streak: usize,
    /// Non-finite steps skipped in total.
    skipped: usize,
    /// Training seconds of the earlier invocations.
    elapsed_before_s: f64,
    /// The best validation so far.
    best: Option<Best>,
    /// The running mean of the weights (`run.average_from`), empty before it starts.
    average: WeightAverage,
}

/// The trainer of `config` and its counters: with `resume`, restored from the newest
/// checkpoint in `run.dir`; on a fresh start, initialised from `model.init` where set. A
/// folder that already holds checkpoints is an error without `resume` (never overwritten).
fn start(config: &Config, resume: bool, device: &Device) -> Result<(Trainer, Counters)> {
    let dir = &config.run.dir;
    let mut trainer = Trainer::new(config, device)?;
    let counters = match (checkpoint::latest(dir), resume) {
        (Some(last), true) => {
            let state = checkpoint::restore(&last, &mut trainer)?;
            // The sums continue where the average started at the same step; a changed
            // `run.average_from` starts a new one.
            let same_average = state.average_count > 0 && state.average_from == config.run.average_from;
            let average =
                if same_average { WeightAverage::load_sums(&last, state.average_count)? } else { WeightAverage::new() };
            Counters {
                nan_streak: state.nan_streak,
                skipped: state.skipped_steps,
                elapsed_before_s: state.elapsed_s,
                best: state.best,
                average,
            }
        }
        (Some(last), false) => {
            return Err(AlldayError::Invalid {
                arg: "run.dir",
                reason: format!(
                    "{} already holds checkpoints (newest {}); resume it or choose another folder",
                    dir.display(),
                    last.display()
                ),
            });
        }
        (None, _) => {
            if !config.model.init.as_os_str().is_empty() {
                checkpoint::initialise_from(&config.model.init, &trainer.depth, &trainer.motion)?;
            }
            Counters::default()
        }
    };
    Ok((trainer, counters))
}

/// Loads the batches of `steps` on a scoped thread, at most two ahead of the trainer, in
/// the order the trainer's streams give (the same on resume).
fn spawn_prefetch<'scope, 'env: 'scope>(
    scope: &'scope std::thread::Scope<'scope, 'env>,
    train_set: &'env dyn Dataset,
    streams: Streams,
    config: &'env Config,
    steps: std::ops::Range<usize>,
    device: &'env Device,
) -> Receiver<Result<TensorBatch>> {
    let (tx, rx) = std::sync::mpsc::sync_channel::<Result<TensorBatch>>(2);
    let spe = steps_per_epoch(config, train_set.len());
    let batch_size = config.data.batch_size;
    scope.spawn(move || {
        let mut order = Vec::new();
        for step in steps {
            let (epoch, b) = (step / spe, step % spe);
            if b == 0 || order.is_empty() {
                order = streams.epoch_order(epoch, train_set.len());
            }
            let indices = &order[b * batch_size..(b + 1) * batch_size];
            let batch = load_batch(
                train_set,
                indices,
                &streams.augmentation(epoch),
                config.data.color_jitter,
                config.data.flip,
                device,
            )
            .map_err(AlldayError::from);
            if tx.send(batch).is_err() {
                break;
            }
        }
    });
    rx
}

/// Trains `config` on `data`, writing into `config.run.dir`. With `resume`, continues from
/// the newest checkpoint there (an error if it is unreadable; it is never overwritten by
/// a fresh start); without, a folder that already holds checkpoints is an error.
pub fn train(
    config: &Config,
    data: RunData<'_>,
    resume: bool,
    stop: &AtomicBool,
    device: &Device,
    mut on_event: impl FnMut(Event<'_>),
) -> Result<Summary> {
    let dir = &config.run.dir;
    let spe = steps_per_epoch(config, data.train.len());
    if spe == 0 {
        return Err(AlldayError::Invalid {
            arg: "data",
            reason: format!("{} training samples make no batch of {}", data.train.len(), config.data.batch_size),
        });
    }
    let mut total = config.optim.epochs * spe;
    if config.run.max_steps > 0 {
        total = total.min(config.run.max_steps);
    }
    let (mut trainer, mut counters) = start(config, resume, device)?;
    std::fs::create_dir_all(dir).map_err(|source| AlldayError::Write { path: dir.clone(), source })?;
    std::fs::write(dir.join("config.toml"), config.to_toml())
        .map_err(|source| AlldayError::Write { path: dir.join("config.toml"), source })?;
    let first = trainer.steps_done();
    let mut log = Log::open(&dir.join("log.jsonl"), first)?;
    on_event(Event::Start { first_step: first, total_steps: total, steps_per_epoch: spe });

    let started = Instant::now();
    let elapsed_before_s = counters.elapsed_before_s;
    let elapsed = |started: &Instant| elapsed_before_s + started.elapsed().as_secs_f64();
    let mut last_checkpoint = checkpoint::latest(dir);
    let mut last_validation = None;
    let mut stop_reason = StopReason::Finished;
    let batch_size = config.data.batch_size;
    let source_offsets = crate::session::offsets(config)[1..].to_vec();
    let streams = trainer.streams().clone();

    let outcome: Result<()> = std::thread::scope(|scope| {
        let batches = spawn_prefetch(scope, data.train, streams, config, first..total, device);
        let save = |path: PathBuf, trainer: &Trainer, counters: &Counters, lr: f64, t: f64| -> Result<PathBuf> {
            checkpoint::save(&path, trainer, &state_of(trainer, counters, t, lr), Some(&counters.average))?;
            Ok(path)
        };
        for step in first..total {
            let epoch = step / spe;
            let lr = learning_rate_at(config, epoch);
            trainer.set_learning_rate(lr);
            let batch = batches
                .recv()
                .map_err(|_| AlldayError::Invalid { arg: "loader", reason: "stopped early".into() })??;
            let report = trainer.step(&as_batch(&batch, &source_offsets))?;
            if report.skipped {
                counters.nan_streak += 1;
                counters.skipped += 1;
            } else {
                counters.nan_streak = 0;
            }
            let done = step + 1;
            let from = config.run.average_from;
            if from > 0 && done >= from && (done - from).is_multiple_of(config.run.average_every) && !report.skipped {
                counters.average.add(&trainer)?;
            }
            let samples_per_s = ((done - first) * batch_size) as f64 / started.elapsed().as_secs_f64().max(1e-9);
            if step % config.run.log_every.max(1) == 0 || report.skipped {
                log.write(&StepRow {
                    step,
                    epoch,
                    learning_rate: lr,
                    loss: finite(report.loss),
                    photometric: finite(report.photometric),
                    smoothness: finite(report.smoothness),
                    sparsity: finite(report.sparsity),
                    grad_norm: finite(report.grad_norm),
                    skipped: report.skipped,
                    samples_per_s: finite(samples_per_s),
                    elapsed_s: finite(elapsed(&started)),
                })?;
            }
            on_event(Event::Step { report: &report, learning_rate: lr, samples_per_s });
            if counters.nan_streak >= config.run.nan_patience.max(1) {
                stop_reason = StopReason::NonFinite;
                return Ok(());
            }
            let epoch_end = done % spe == 0;
            let out_of_time =
                config.run.max_minutes > 0.0 && started.elapsed().as_secs_f64() >= config.run.max_minutes * 60.0;
            let interrupted = stop.load(Ordering::SeqCst);
            let last = done == total || out_of_time || interrupted;
            if let (Some(val), true) = (data.val.filter(|v| !v.is_empty()), epoch_end || last) {
                let v = validate(&trainer, val, device)?;
                log.write(&ValidationRow {
                    step,
                    epoch,
                    val_photometric: finite(v.photometric),
                    val_abs_rel: v.depth.and_then(|d| finite(d.abs_rel)),
                    val_d1: v.depth.and_then(|d| finite(d.a1)),
                })?;
                on_event(Event::Validated(&v));
                if counters.best.as_ref().is_none_or(|b: &Best| v.photometric < b.val_photometric) {
                    counters.best = Some(Best { step: done, val_photometric: v.photometric });
                    let state = state_of(&trainer, &counters, elapsed(&started), lr);
                    checkpoint::save_weights(&checkpoint::best_dir(dir), &trainer, &state)?;
                }
                last_validation = Some(v);
            }
            // No checkpoint inside a run of non-finite steps: the last good one stays newest.
            if counters.nan_streak == 0 && (epoch_end || last || done % config.run.checkpoint_every.max(1) == 0) {
                let path =
                    save(checkpoint::step_dir(dir, trainer.steps_done()), &trainer, &counters, lr, elapsed(&started))?;
                checkpoint::prune(dir, config.run.keep_last)?;
                on_event(Event::Checkpointed(&path));
                last_checkpoint = Some(path);
            }
            if interrupted {
                stop_reason = StopReason::Interrupted;
                return Ok(());
            }
            if out_of_time {
                stop_reason = StopReason::TimeLimit;
                return Ok(());
            }
        }
        Ok(())
    });
    outcome?;
    crate::plot::loss_curve(&dir.join("log.jsonl"), &dir.join("loss.svg"))?;
    let average = if counters.average.count() > 0 {
        let path = checkpoint::average_dir(dir);
        let state = state_of(
            &trainer,
            &counters,
            elapsed(&started),
            learning_rate_at(config, trainer.steps_done().saturating_sub(1) / spe),
        );
        counters.average.write_mean(&path, &RunState { average_count: 0, ..state })?;
        Some(path)
    } else {
        None
    };
    Ok(Summary {
        average,
        steps: trainer.steps_done(),
        stop: stop_reason,
        last_checkpoint,
        best: counters.best,
        skipped_steps: counters.skipped,
        elapsed_s: elapsed(&started),
        last_validation,
    })
}
