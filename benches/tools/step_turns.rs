//! By-turns A/B of kernel choices inside one process: one run of a workload per variant in
//! turn, for N rounds, then each variant's median and the ratio to the first. Alternating
//! run by run, not process by process, keeps this VM's drift (±15 % over minutes) out of
//! the comparison. A benchmarking aid.
//!
//! Workloads: `step` (one training step, baseline preset, B=4 320x192, random frames) and
//! `encoder` (the ResNet-18 encoder's forward + backward, train batch norm, [4,3,96,320],
//! as `benches/conv.rs` times it).
//!
//! ```sh
//! cargo run --release --example step_turns -- step 8 igrad=channel igrad=auto
//! ```
//! Variants are kernel policies (`allday::ops::KernelPolicy`'s text form, each run inside
//! its own scope): comma-separated `igrad=pixel|channel|auto` (the input gradient's patch
//! layout), `direct=on|off|auto` (the direct convolution), `isa=avx512|avx2|auto`,
//! `grads=direct|candle` (whether `allday::ops::backward` hands the weight gradients
//! over), `fused=on|off`, `tiling=ELEMS/PIXELS`; `none` is the default policy.

#[path = "../common/random_batch.rs"]
mod random_batch;

use allday::config::Config;
use allday::nets::{Params, ResnetDepth, ResnetEncoder};
use allday::ops::{KernelPolicy, SeededRng};
use allday::train::Trainer;
use allday_ops::RandomTensors;
use candle_core::{DType, Device};
use random_batch::RandomBatch;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // SAFETY: first thing in the process, before any thread exists.
    #[allow(unsafe_code)]
    unsafe {
        allday::threads::configure_cpu_process()
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: step_turns step|encoder ROUNDS VARIANT...";
    let workload = args.first().ok_or(usage)?;
    let rounds: usize = args.get(1).ok_or(usage)?.parse()?;
    let variants = &args[2..];
    if variants.is_empty() {
        return Err("name at least one variant".into());
    }
    let policies = variants
        .iter()
        .map(|v| if v == "none" { Ok(KernelPolicy::default()) } else { v.parse::<KernelPolicy>() })
        .collect::<Result<Vec<_>, _>>()?;
    let dev = Device::Cpu;
    let mut run: Box<dyn FnMut() -> Result<(), Box<dyn std::error::Error>>> = match workload.as_str() {
        "step" => {
            let mut config = Config::preset("baseline")?;
            (config.data.width, config.data.height, config.data.batch_size) = (320, 192, 4);
            let inputs = RandomBatch::new(4, 192, 320, &dev)?;
            let mut trainer = Trainer::new(&config, &dev)?;
            Box::new(move || {
                trainer.step(&inputs.batch())?;
                Ok(())
            })
        }
        "encoder" => {
            let (params, b) = Params::new(&dev, DType::F32);
            let enc = ResnetEncoder::new(&b, ResnetDepth::R18, 1)?;
            params.initialise(0)?;
            let x = SeededRng::new(2).uniform((4, 3, 96, 320), 0.0, 1.0, DType::F32, &dev)?;
            Box::new(move || {
                let f = enc.forward(&x, true)?;
                allday::ops::backward(&f[4].sum_all()?)?;
                Ok(())
            })
        }
        other => return Err(format!("unknown workload {other:?}; {usage}").into()),
    };
    let mut times = vec![Vec::new(); variants.len()];
    // One warm-up round, not counted.
    for round in 0..=rounds {
        for (i, policy) in policies.iter().enumerate() {
            let t0 = std::time::Instant::now();
            policy.scope(&mut run)?;
            if round > 0 {
                times[i].push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
    }
    let median = |t: &mut Vec<f64>| {
        t.sort_by(f64::total_cmp);
        t[t.len() / 2]
    };
    let first = median(&mut times[0].clone());
    for (v, t) in variants.iter().zip(&mut times) {
        let m = median(t);
        println!("{v:24} median {m:7.0} ms  ({} steps)  ratio to first {:.3}", t.len(), m / first);
    }
    Ok(())
}
