//! The run loop on a tiny synthetic street: resuming continues bit-for-bit, a corrupted
//! checkpoint is a clear error that leaves it in place, non-finite steps stop the run
//! without a checkpoint, and the denoising repair's cache feeds the loss.

use allday::config::Config;
use allday::data::{DataError, Dataset, Frame, Sample, Split, SynthDataset};
use allday::run::{RunData, StopReason, train};
use allday::synth::{Condition, Sequence, SynthConfig};
use candle_core::Device;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// A scratch folder, removed when the guard drops (at the end of the test, passed or
/// failed): the runs' checkpoints are 0.4 GB each.
fn temp(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("allday-run-{name}-")).tempdir().unwrap()
}

fn street(root: &Path) -> SynthDataset {
    let config =
        SynthConfig { condition: Condition::Night, width: 96, height: 64, frames: 40, seed: 2, ..Default::default() };
    let seq = Sequence::new(&config).unwrap();
    allday::synth::write::write_sequence(&seq, &root.join("street"), |_, _| {}).unwrap();
    SynthDataset::open(root, Split::Train, 1, &[0, -1, 1], 64, 64).unwrap()
}

fn tiny(dir: &Path, max_steps: usize) -> Config {
    let mut c = Config::preset("full-cpu").unwrap();
    (c.data.width, c.data.height, c.data.batch_size) = (64, 64, 2);
    c.repairs.denoising = false;
    c.run.dir = dir.to_path_buf();
    (c.run.max_steps, c.run.log_every, c.run.checkpoint_every, c.run.keep_last) = (max_steps, 1, 2, 1);
    c
}

fn losses(dir: &Path) -> Vec<(u64, f64)> {
    std::fs::read_to_string(dir.join("log.jsonl"))
        .unwrap()
        .lines()
        .filter_map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            Some((v.get("step")?.as_u64()?, v.get("loss")?.as_f64()?))
        })
        .collect()
}

#[test]
fn resuming_continues_bit_for_bit_and_bad_checkpoints_are_named() {
    let data_root_tmp = temp("data");
    let data_root = data_root_tmp.path();
    let data = street(data_root);
    assert!(data.len() >= 6, "{} training samples", data.len());
    let (dev, stop) = (Device::Cpu, AtomicBool::new(false));
    let run = |dir: &Path, steps: usize, resume: bool| {
        train(&tiny(dir, steps), RunData { train: &data, val: None }, resume, &stop, &dev, |_| {})
    };
    let whole_tmp = temp("whole");
    let whole = whole_tmp.path();
    let summary = run(whole, 4, false).unwrap();
    assert_eq!((summary.steps, summary.stop), (4, StopReason::Finished));
    let parted_tmp = temp("parted");
    let parted = parted_tmp.path();
    run(parted, 2, false).unwrap();
    // A fresh start into a folder with checkpoints is refused.
    assert!(run(parted, 4, false).unwrap_err().to_string().contains("already holds checkpoints"));
    run(parted, 4, true).unwrap();
    let (a, b) = (losses(whole), losses(parted));
    assert_eq!(a.len(), 4);
    assert_eq!(a, b, "resumed run differs from the uninterrupted one");
    assert!(a.iter().all(|(_, l)| l.is_finite()));
    assert!(whole.join("loss.svg").is_file());

    // Corrupt the newest checkpoint: resuming names the file and leaves it as it was.
    let newest = allday::checkpoint::latest(parted).unwrap();
    let weights = newest.join("depth.safetensors");
    std::fs::write(&weights, b"not a safetensors file").unwrap();
    let err = run(parted, 6, true).unwrap_err().to_string();
    assert!(err.contains("depth.safetensors"), "{err}");
    assert_eq!(std::fs::read(&weights).unwrap(), b"not a safetensors file");
    assert_eq!(allday::checkpoint::latest(parted).unwrap(), newest);
}

/// Frames full of NaN: every step's loss is non-finite.
struct Poisoned;

impl Dataset for Poisoned {
    fn len(&self) -> usize {
        8
    }
    fn sample(&self, _: usize) -> Result<Sample, DataError> {
        let frame = Frame { width: 64, height: 64, pixels: vec![[f32::NAN; 3]; 64 * 64] };
        Ok(Sample {
            frames: vec![frame.clone(), frame.clone(), frame],
            offsets: vec![0, -1, 1],
            intrinsics: allday::geometry::Intrinsics::new(50.0, 50.0, 31.5, 31.5, 64, 64).unwrap(),
            timestamp_us: 0,
            loss_frames: None,
            paths: Vec::new(),
        })
    }
}

/// The mean of `files` (safetensors of the same names), computed here tensor by tensor.
fn mean_of(files: &[PathBuf]) -> std::collections::HashMap<String, Vec<f32>> {
    let mut sums: std::collections::HashMap<String, Vec<f32>> = Default::default();
    for f in files {
        for (name, t) in candle_core::safetensors::load(f, &Device::Cpu).unwrap() {
            let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let acc = sums.entry(name).or_insert_with(|| vec![0.0; v.len()]);
            acc.iter_mut().zip(v).for_each(|(a, x)| *a += x);
        }
    }
    sums.values_mut().for_each(|v| v.iter_mut().for_each(|a| *a /= files.len() as f32));
    sums
}

#[test]
fn the_weight_average_is_the_mean_of_the_steps_it_covers_and_survives_a_resume() {
    let data_root_tmp = temp("avg-data");
    let data_root = data_root_tmp.path();
    let data = street(data_root);
    let (dev, stop) = (Device::Cpu, AtomicBool::new(false));
    let config = |dir: &Path, steps: usize| {
        let mut c = tiny(dir, steps);
        (c.run.checkpoint_every, c.run.keep_last, c.run.average_from, c.run.average_every) = (2, 3, 2, 2);
        c
    };
    let run = |dir: &Path, steps: usize, resume: bool| {
        train(&config(dir, steps), RunData { train: &data, val: None }, resume, &stop, &dev, |_| {})
    };
    // Steps 2 and 4 go into the mean (average_from 2, every 2); step 3 does not.
    // Checkpoints at steps 2, 4 and the last, 5: the three kept.
    let whole_tmp = temp("avg-whole");
    let whole = whole_tmp.path();
    let summary = run(whole, 5, false).unwrap();
    let average = summary.average.expect("the run reached average_from");
    assert_eq!(average, allday::checkpoint::average_dir(whole));
    let step =
        |dir: &Path, n: usize, net: &str| allday::checkpoint::step_dir(dir, n).join(format!("{net}.safetensors"));
    let whole_means = ["depth", "motion"].map(|net| mean_of(&[average.join(format!("{net}.safetensors"))]));
    for (net, got) in ["depth", "motion"].iter().zip(&whole_means) {
        let expected = mean_of(&[step(whole, 2, net), step(whole, 4, net)]);
        assert_eq!(got.len(), expected.len());
        for (name, e) in &expected {
            let g = &got[name];
            let worst = g.iter().zip(e).map(|(g, e)| (g - e).abs() / e.abs().max(1e-3)).fold(0f32, f32::max);
            assert!(worst < 1e-5, "{net} {name}: relative error {worst}");
        }
    }
    // The average evaluates like any checkpoint but cannot be resumed.
    assert!(!average.join("optimiser.safetensors").exists());
    assert_eq!(allday::checkpoint::latest(whole).unwrap(), allday::checkpoint::step_dir(whole, 5));
    drop(whole_tmp);

    // Interrupted after step 3 and resumed: the same mean.
    let parted_tmp = temp("avg-parted");
    let parted = parted_tmp.path();
    run(parted, 3, false).unwrap();
    let state = allday::checkpoint::read_state(&allday::checkpoint::latest(parted).unwrap()).unwrap();
    assert_eq!((state.average_count, state.average_from), (1, 2));
    let resumed = run(parted, 5, true).unwrap().average.unwrap();
    for (net, whole_mean) in ["depth", "motion"].iter().zip(&whole_means) {
        let resumed_mean = mean_of(&[resumed.join(format!("{net}.safetensors"))]);
        assert_eq!(whole_mean, &resumed_mean, "{net}: the resumed run's average differs");
    }
}

#[test]
fn non_finite_steps_stop_the_run_without_a_checkpoint() {
    let dir_tmp = temp("nan");
    let dir = dir_tmp.path();
    let mut config = tiny(dir, 10);
    config.run.nan_patience = 3;
    let summary =
        train(&config, RunData { train: &Poisoned, val: None }, false, &AtomicBool::new(false), &Device::Cpu, |_| {})
            .unwrap();
    assert_eq!((summary.stop, summary.steps, summary.skipped_steps), (StopReason::NonFinite, 3, 3));
    assert!(allday::checkpoint::latest(dir).is_none(), "a checkpoint was written after non-finite steps");
}

#[test]
fn denoised_loss_images_feed_the_loss_and_the_cache_follows_the_model() {
    use allday::denoised::{DenoisedLossImages, cache_denoised};
    let data_root_tmp = temp("denoise-data");
    let data_root = data_root_tmp.path();
    let data = street(data_root);
    let dev = Device::Cpu;
    let files: Vec<PathBuf> = data.image_files().into_iter().take(6).collect();
    let net = allday::denoise::Unet::initialised_scaled(3, 1.0, &dev).unwrap();
    let cache = data_root.join("cache");
    let made = cache_denoised(&net, "model-a", None, &files, &cache, &dev, |_, _| {}).unwrap();
    assert_eq!(made.map.len(), 6);
    let first = cache.join("000000.png");
    let written = std::fs::metadata(&first).unwrap().modified().unwrap();
    // Same files and model: nothing is recomputed.
    cache_denoised(&net, "model-a", None, &files, &cache, &dev, |_, _| {}).unwrap();
    assert_eq!(std::fs::metadata(&first).unwrap().modified().unwrap(), written);
    // Another model: the cache is rebuilt.
    std::thread::sleep(std::time::Duration::from_millis(20));
    let made = cache_denoised(&net, "model-b", None, &files, &cache, &dev, |_, _| {}).unwrap();
    assert_ne!(std::fs::metadata(&first).unwrap().modified().unwrap(), written);
    let all = cache_denoised(&net, "model-b", None, &data.image_files(), &cache, &dev, |_, _| {}).unwrap();
    assert!(all.map.len() > made.map.len());
    assert_eq!(all.denoised_count(), all.frames.len(), "without a guard every frame is denoised");
    let wrapped = DenoisedLossImages::new(&data, all.map);
    let (raw, denoised) = (data.sample(0).unwrap(), wrapped.sample(0).unwrap());
    assert_eq!(raw.frames, denoised.frames, "the networks must see the raw frames");
    let loss = denoised.loss_frames.expect("denoised loss images");
    assert_eq!((loss.len(), loss[0].width, loss[0].height), (3, 64, 64));
    assert_ne!(loss[0].pixels, raw.frames[0].pixels, "loss images are not denoised");
    // A guard that finds every frame clean keeps the raw pixels, and the cache follows it.
    let clean_guard = allday::denoise::Guard { raw_below: 1.0, denoised_above: 2.0 };
    let kept = cache_denoised(&net, "model-b", Some(clean_guard), &files, &cache, &dev, |_, _| {}).unwrap();
    assert_eq!(kept.denoised_count(), 0);
    let wrapped = DenoisedLossImages::new(&data, kept.map);
    let guarded = wrapped.sample(0).unwrap();
    assert_eq!(guarded.loss_frames.unwrap()[0].pixels, raw.frames[0].pixels, "a raw-kept loss image differs");
    let csv = std::fs::read_to_string(cache.join("guard.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7, "guard.csv: a header and one line per frame");
}

#[test]
fn a_checkpoint_evaluates_and_predicts() {
    use allday::evaluate::{Predictor, evaluate_synth, protocols};
    let data_root_tmp = temp("eval-data");
    let data_root = data_root_tmp.path();
    let data = street(data_root);
    let dir_tmp = temp("eval-run");
    let dir = dir_tmp.path();
    let config = tiny(dir, 2);
    let dev = Device::Cpu;
    let summary =
        train(&config, RunData { train: &data, val: None }, false, &AtomicBool::new(false), &dev, |_| {}).unwrap();
    let trainer = allday::train::Trainer::new(&config, &dev).unwrap();
    allday::checkpoint::load_networks(summary.last_checkpoint.as_deref().unwrap(), &trainer.depth, &trainer.motion)
        .unwrap();
    let test = SynthDataset::open(data_root, Split::Test, 1, &[0, -1, 1], 64, 64).unwrap();
    let networks = Predictor::Networks { depth: &trainer.depth, motion: &trainer.motion };
    let e = evaluate_synth(networks, &config, &test, &dev).unwrap();
    let night = &e["night"];
    assert_eq!((night.samples, night.depth.len()), (test.len(), protocols().len()));
    let heads = night.heads.expect("heads of the full model");
    assert!(heads.rigid_epe.is_some_and(|v| v.is_finite()) && heads.total_epe.is_some());
    assert!(heads.moving_auroc.is_none_or(|a| (0.0..=1.0).contains(&a)));
    assert!(heads.ate.is_none_or(|a| a.snippets > 0 && a.t_mean.is_finite() && a.r_mean.is_finite()));
    let constant = evaluate_synth(Predictor::ConstantDepth, &config, &test, &dev).unwrap();
    assert!(constant["night"].heads.is_none());
    let md = allday::evaluate::markdown(&[("model", &e), ("constant", &constant)]);
    assert!(md.contains("| model |") && md.contains("| constant |") && md.contains("AUROC") && md.contains("t_ate"));
    // Prediction at another size than training, both fits.
    let frame = allday::data::Frame { width: 100, height: 70, pixels: vec![[0.3, 0.4, 0.5]; 7000] };
    for fit in [allday::predict::Fit::Resize, allday::predict::Fit::Pad] {
        let depth = allday::predict::predict_frame(&trainer.depth, &config, &frame, fit, &dev).unwrap();
        assert_eq!(depth.len(), 7000);
        assert!(depth.iter().all(|d| *d >= 0.1 && *d <= 100.0 + 1e-3), "{fit:?}");
    }
    let (c, b, f) =
        allday::predict::pair_maps(&trainer.motion, &config, &frame, &frame, allday::predict::Fit::Pad, &dev).unwrap();
    assert_eq!(c.map(|i| i.dimensions()), Some((100, 70)));
    assert!(b.is_some() && f.is_some());
}

#[test]
fn model_init_starts_from_a_checkpoint_or_torchvision_weights() {
    use allday::checkpoint::{InitSource, initialise_from};
    let dev = Device::Cpu;
    let dir_tmp = temp("init");
    let dir = dir_tmp.path();
    let config = tiny(dir, 1);
    let first = allday::train::Trainer::new(&config, &dev).unwrap();
    // An allday checkpoint folder: both networks, every tensor.
    let ckpt = dir.join("ckpt");
    std::fs::create_dir_all(&ckpt).unwrap();
    first.depth.params().save(ckpt.join("depth.safetensors")).unwrap();
    first.motion.params().save(ckpt.join("motion.safetensors")).unwrap();
    let mut other = config.clone();
    other.seed = 99;
    let second = allday::train::Trainer::new(&other, &dev).unwrap();
    let tensor = |p: &allday::nets::Params, name: &str| {
        let named = p.named();
        named.iter().find(|(n, _)| n == name).unwrap().1.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap()
    };
    let key = "encoder.conv1.weight";
    assert_ne!(tensor(first.motion.params(), key), tensor(second.motion.params(), key));
    assert_eq!(initialise_from(&ckpt, &second.depth, &second.motion).unwrap(), InitSource::Checkpoint);
    assert_eq!(tensor(first.motion.params(), key), tensor(second.motion.params(), key));
    assert_eq!(tensor(first.depth.params(), key), tensor(second.depth.params(), key));
    // torchvision names (no prefix): the motion encoder's conv1 is the file's, repeated over
    // its two frames and halved.
    let tv: std::collections::HashMap<String, candle_core::Tensor> = first
        .depth
        .params()
        .named()
        .into_iter()
        .filter_map(|(n, v)| n.strip_prefix("encoder.").map(|k| (k.to_string(), v.as_tensor().clone())))
        .collect();
    let tv_file = dir.join("resnet18.safetensors");
    candle_core::safetensors::save(&tv, &tv_file).unwrap();
    let third = allday::train::Trainer::new(&other, &dev).unwrap();
    assert_eq!(initialise_from(&tv_file, &third.depth, &third.motion).unwrap(), InitSource::TorchvisionEncoder);
    let w = tensor(first.depth.params(), key);
    let m = tensor(third.motion.params(), key);
    let per_out = w.len() / 64; // 64 output channels of 3x7x7
    for o in [0usize, 17, 63] {
        for i in 0..per_out {
            assert_eq!(m[o * 2 * per_out + i], w[o * per_out + i] / 2.0);
            assert_eq!(m[o * 2 * per_out + per_out + i], w[o * per_out + i] / 2.0);
        }
    }
    // Anything else is an error naming the path.
    let err = initialise_from(&dir.join("missing"), &third.depth, &third.motion).unwrap_err().to_string();
    assert!(err.contains("missing") && err.contains("model.init"), "{err}");
}
