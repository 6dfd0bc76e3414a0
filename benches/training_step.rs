//! One real training step (`allday::train::Trainer::step`: depth + motion networks, the
//! paper's loss over 4 scales, backward, Adam) at 320x192 batch 4 and at the quick-start
//! size, for the Monodepth2 baseline preset and the full model (all repairs; the loss
//! images given, as after the denoising cache). PyTorch's Monodepth2 step at the same
//! sizes: `benches/pytorch/torch_bench.py --only train_step_b4_320x192,...`.

#[path = "common/random_batch.rs"]
mod random_batch;

use allday::config::Config;
use allday::train::Trainer;
use candle_core::Device;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use random_batch::RandomBatch;
use std::hint::black_box;

/// (label, preset, width, height, batch).
const CASES: [(&str, &str, usize, usize, usize); 4] = [
    ("baseline_b4_320x192", "baseline", 320, 192, 4),
    ("full_b4_320x192", "full", 320, 192, 4),
    ("baseline_quickstart", "baseline-cpu", 128, 64, 4),
    ("full_quickstart", "full-cpu", 128, 64, 4),
];

fn steps(c: &mut Criterion) {
    // SAFETY: before this process's own threads (criterion's, if any, do not touch the
    // environment).
    #[allow(unsafe_code)]
    unsafe {
        allday::threads::configure_cpu_process()
    };
    let mut group = c.benchmark_group("train_step");
    group.sample_size(10);
    let dev = Device::Cpu;
    for (label, preset, w, h, b) in CASES {
        let mut config = Config::preset(preset).unwrap();
        if w > 0 {
            (config.data.width, config.data.height, config.data.batch_size) = (w, h, b);
        }
        let (w, h, b) = (config.data.width, config.data.height, config.data.batch_size);
        let inputs = RandomBatch::new(b, h, w, &dev).unwrap();
        let batch = inputs.batch();
        let mut trainer = Trainer::new(&config, &dev).unwrap();
        group.bench_function(BenchmarkId::from_parameter(format!("{label}_b{b}_{w}x{h}")), |bench| {
            bench.iter(|| black_box(trainer.step(&batch).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, steps);
criterion_main!(benches);
