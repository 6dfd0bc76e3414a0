//! The GPU check of issue 23 (scripts/gpu-check.sh runs it on a GPU machine, from a
//! `--features cuda` build made on a CPU machine):
//!
//! 1. the full training loss and every parameter's gradient on fixed batches (batch 1 and
//!    2, 128x64, all repairs, three random batches each), CPU against CUDA: the relative
//!    difference `max |g_cpu - g_cuda| / max |g_cpu|` per parameter, which must stay below
//!    1e-3 on at least one of the three batches (kinks: see `gradient_check`);
//! 2. the training step (`Trainer::step`: forward, backward, Adam) of the baseline and the
//!    full model at 640x384 and 320x192, batch 8: median of 10 after 3 warm-ups;
//! 3. DepthNet inference at 640x192, batch 1: median of 20 after 3 warm-ups.
//!
//! usage: cargo run --release --features cuda --example gpu_check -- [OUT.md] [--quick]
//! (`--quick`: the gradient check only). Prints the Markdown and writes it to OUT.md.

#[path = "../common/random_batch.rs"]
mod random_batch;

use allday::config::Config;
use allday::device::DeviceSpec;
use allday::method::training_loss;
use allday::ops::SeededRng;
use allday::train::Trainer;
use candle_core::{DType, Device, Tensor};
use random_batch::RandomBatch;
use std::fmt::Write as _;
use std::time::Instant;

type Error = Box<dyn std::error::Error>;

/// The loss and gradients by parameter name of one fixed batch (frames from `seed`) on `dev`.
fn loss_and_grads(config: &Config, seed: u64, dev: &Device) -> Result<(f64, Vec<(String, Tensor)>), Error> {
    let (b, h, w) = (config.data.batch_size, config.data.height, config.data.width);
    let inputs = RandomBatch::with_seed(b, h, w, seed, &Device::Cpu)?.to_device(dev)?;
    let trainer = Trainer::new(config, dev)?;
    let mut rng = SeededRng::new(5);
    let losses = training_loss(&trainer.depth, &trainer.motion, &inputs.batch(), config, &mut rng, true)?;
    let loss = losses.total.to_dtype(DType::F64)?.to_scalar::<f64>()?;
    let grads = allday::ops::backward(&losses.total)?;
    let mut out = Vec::new();
    for (prefix, params) in [("depth", trainer.depth.params()), ("motion", trainer.motion.params())] {
        for (name, var) in params.named() {
            if let Some(g) = grads.get(var.as_tensor()) {
                out.push((format!("{prefix}.{name}"), g.to_device(&Device::Cpu)?));
            }
        }
    }
    Ok((loss, out))
}

/// The loss has kinks (ReLU, the minimum over sources, max-pooling) where two correct
/// devices that round differently pick different sides, on rare inputs (seen on the CPU
/// between the fused and the composed path: src/train.rs's test). So each batch size runs
/// three batches, and a parameter fails only if its gradient differs on all three.
fn gradient_check(gpu: &Device, md: &mut String) -> Result<bool, Error> {
    let mut config = Config::preset("full")?;
    (config.data.width, config.data.height) = (128, 64);
    let seeds = [3u64, 4, 5];
    let mut ok = true;
    writeln!(
        md,
        "| batch | largest loss difference | worst gradient difference per batch (seeds 3, 4, 5) | \
         worst best-of-three (parameter) | parameters over 1e-3 on all three |"
    )?;
    writeln!(md, "|---:|---:|---|---|---:|")?;
    for batch in [1, 2] {
        config.data.batch_size = batch;
        let mut best: Vec<(String, f64)> = Vec::new();
        let mut per_seed = Vec::new();
        let mut loss_diff = 0.0f64;
        for seed in seeds {
            let (cpu_loss, cpu) = loss_and_grads(&config, seed, &Device::Cpu)?;
            let (gpu_loss, cuda) = loss_and_grads(&config, seed, gpu)?;
            if cpu.len() != cuda.len() {
                return Err(format!("{} CPU gradients, {} CUDA gradients", cpu.len(), cuda.len()).into());
            }
            loss_diff = loss_diff.max((cpu_loss - gpu_loss).abs() / cpu_loss.abs().max(1e-12));
            let mut worst = 0.0f64;
            for (i, ((name, a), (other, b))) in cpu.iter().zip(&cuda).enumerate() {
                if name != other {
                    return Err(format!("gradients out of order: {name} vs {other}").into());
                }
                let d = allday_testkit::max_relative_difference(b, a)?;
                worst = worst.max(d);
                match best.get_mut(i) {
                    Some(entry) => entry.1 = entry.1.min(d),
                    None => best.push((name.clone(), d)),
                }
            }
            per_seed.push(format!("{worst:.1e}"));
        }
        let over = best.iter().filter(|(_, d)| *d > 1e-3).count();
        let (name, worst) = best.iter().max_by(|a, b| a.1.total_cmp(&b.1)).cloned().unwrap_or_default();
        ok &= over == 0 && loss_diff < 1e-4;
        writeln!(md, "| {batch} | {loss_diff:.1e} | {} | {worst:.1e} ({name}) | {over} |", per_seed.join(", "))?;
    }
    Ok(ok)
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

fn step_times(gpu: &Device, md: &mut String) -> Result<(), Error> {
    writeln!(md, "| training step | size | batch | median (s) | min (s) |")?;
    writeln!(md, "|---|---|---:|---:|---:|")?;
    for preset in ["baseline", "full"] {
        for (w, h) in [(640, 384), (320, 192)] {
            let mut config = Config::preset(preset)?;
            (config.data.width, config.data.height, config.data.batch_size) = (w, h, 8);
            let inputs = RandomBatch::new(8, h, w, gpu)?;
            let batch = inputs.batch();
            let mut trainer = Trainer::new(&config, gpu)?;
            let mut times = Vec::new();
            for i in 0..13 {
                let t0 = Instant::now();
                trainer.step(&batch)?; // reads the loss back: the step has finished
                gpu.synchronize()?;
                if i >= 3 {
                    times.push(t0.elapsed().as_secs_f64());
                }
            }
            let min = times.iter().copied().fold(f64::INFINITY, f64::min);
            writeln!(md, "| {preset} | {w}x{h} | 8 | {:.3} | {min:.3} |", median(times))?;
        }
    }
    let config = Config::preset("full")?;
    let net = allday::nets::DepthNet::new(allday::train::depth_kind(&config), gpu, 0)?;
    let x = Tensor::rand(0f32, 1., (1, 3, 192, 640), gpu)?;
    let mut times = Vec::new();
    for i in 0..23 {
        let t0 = Instant::now();
        let disps = net.forward(&x, false)?;
        disps[0].sum_all()?.to_scalar::<f32>()?;
        if i >= 3 {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    writeln!(md, "| DepthNet inference | 640x192 | 1 | {:.4} | |", median(times))?;
    Ok(())
}

fn main() -> Result<(), Error> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let quick = args.iter().any(|a| a == "--quick");
    let out = args.iter().find(|a| !a.starts_with("--")).cloned();
    let gpu = DeviceSpec::Cuda(0).open()?;
    let mut md = String::from("### Gradients, CPU against CUDA (full model, 128x64, fixed random batches)\n\n");
    let ok = gradient_check(&gpu, &mut md)?;
    if !quick {
        md.push_str("\n### Time per training step and per inference on the GPU (f32)\n\n");
        step_times(&gpu, &mut md)?;
    }
    print!("{md}");
    if let Some(out) = out {
        std::fs::write(&out, &md).map_err(|e| format!("{out}: {e}"))?;
    }
    if !ok {
        return Err("gradient check failed: a relative difference over 1e-3".into());
    }
    Ok(())
}
