//! Peak resident memory of training steps: builds one `Trainer` for a preset at a given
//! size, runs a few steps on random frames and prints the process's RSS before the first
//! step and its high-water mark after the last (Linux `/proc/self/status`), in MB.
//! PyTorch's counterpart: `benches/pytorch/step_memory.py`.
//!
//! ```sh
//! cargo run --release --example step_memory -- baseline 320 192 4 5 [KERNEL_POLICY]
//! ```
//!
//! The optional kernel policy is `allday::ops::KernelPolicy`'s text form, e.g.
//! `direct=off` (what `benches/ab_step.sh` passes).

#[path = "../common/random_batch.rs"]
mod random_batch;

use allday::config::Config;
use allday::train::Trainer;
use candle_core::Device;
use random_batch::RandomBatch;

fn status_mb(key: &str) -> Result<f64, Box<dyn std::error::Error>> {
    let status = std::fs::read_to_string("/proc/self/status")?;
    let line = status.lines().find(|l| l.starts_with(key)).ok_or(format!("no {key} in /proc/self/status"))?;
    let kb: f64 = line.split_whitespace().nth(1).ok_or("malformed status line")?.parse()?;
    Ok(kb / 1024.0)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // SAFETY: first thing in the process, before any thread exists.
    #[allow(unsafe_code)]
    unsafe {
        allday::threads::configure_cpu_process()
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let policy: allday::ops::KernelPolicy = args.get(5).cloned().unwrap_or_default().parse()?;
    policy.scope(|| measure(&args))
}

fn measure(args: &[String]) -> Result<(), Box<dyn std::error::Error>> {
    let arg = |i: usize, default: &str| args.get(i).cloned().unwrap_or_else(|| default.to_string());
    let preset = arg(0, "baseline");
    let (w, h, b, steps): (usize, usize, usize, usize) =
        (arg(1, "320").parse()?, arg(2, "192").parse()?, arg(3, "4").parse()?, arg(4, "5").parse()?);
    let mut config = Config::preset(&preset)?;
    (config.data.width, config.data.height, config.data.batch_size) = (w, h, b);
    let dev = Device::Cpu;
    let inputs = RandomBatch::new(b, h, w, &dev)?;
    let batch = inputs.batch();
    let mut trainer = Trainer::new(&config, &dev)?;
    let before = status_mb("VmRSS:")?;
    let start = std::time::Instant::now();
    for _ in 0..steps {
        trainer.step(&batch)?;
    }
    let ms = start.elapsed().as_secs_f64() * 1e3 / steps as f64;
    let peak = status_mb("VmHWM:")?;
    println!(
        "{{\"preset\": \"{preset}\", \"shape\": \"B={b} {w}x{h}\", \"steps\": {steps}, \"rss_before_mb\": {before:.0}, \"peak_rss_mb\": {peak:.0}, \"step_ms\": {ms:.0}}}"
    );
    Ok(())
}
