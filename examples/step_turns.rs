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
//! Variants: `igrad=pixel|channel|auto` (the input gradient's patch layout),
//! `direct=on|off|auto` (the direct convolution), `grads=direct|candle|auto` (whether
//! `allday::ops::backward` hands the weight gradients over), `none` (the defaults).

#[path = "../benches/common/random_batch.rs"]
mod random_batch;

use allday::config::Config;
use allday::nets::{Params, ResnetDepth, ResnetEncoder};
use allday::ops::{SeededRng, set_direct_conv, set_direct_weight_grads, set_pixel_major_patch_grad};
use allday::train::Trainer;
use candle_core::{DType, Device};
use random_batch::RandomBatch;

/// Applies one variant's kernel choices (the defaults first, so variants do not leak).
fn apply(variant: &str) -> Result<(), String> {
    set_direct_conv(None);
    set_pixel_major_patch_grad(None);
    set_direct_weight_grads(None);
    for part in variant.split(',').filter(|p| *p != "none") {
        let choice = |v: &str, on: &str, off: &str| match v {
            v if v == on => Ok(Some(true)),
            v if v == off => Ok(Some(false)),
            "auto" => Ok(None),
            _ => Err(format!("variant {part}: expected {on}, {off} or auto")),
        };
        match part.split_once('=') {
            Some(("igrad", v)) => set_pixel_major_patch_grad(choice(v, "pixel", "channel")?),
            Some(("direct", v)) => set_direct_conv(choice(v, "on", "off")?),
            Some(("grads", v)) => set_direct_weight_grads(choice(v, "direct", "candle")?),
            _ => return Err(format!("unknown variant {part:?} (igrad=.., direct=.., grads=.., none)")),
        }
    }
    Ok(())
}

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
        for (i, v) in variants.iter().enumerate() {
            apply(v)?;
            let t0 = std::time::Instant::now();
            run()?;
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
