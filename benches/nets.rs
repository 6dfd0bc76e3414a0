//! The networks on CPU: DepthNet inference at 640x192 (B = 1) and 320x96 (B = 4), and a
//! DepthNet + MotionNet (pose head only, Monodepth2's work) forward + backward at 320x96,
//! B = 4, for both sources; plus the same with the paper's flow and lighting heads.
//! Mirrors `benches/pytorch/torch_bench.py` (`depthnet_infer_*`, `depth_motion_fwdbwd_*`).

use allday::nets::{DepthNet, MotionNet, MotionNetConfig, ResnetDepth};
use allday::ops::SeededRng;
use allday_ops::RandomTensors;
use candle_core::{DType, Device, Tensor};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn input(b: usize, h: usize, w: usize, seed: u64) -> Tensor {
    SeededRng::new(seed).uniform((b, 3, h, w), 0.0, 1.0, DType::F32, &Device::Cpu).unwrap()
}

fn inference(c: &mut Criterion) {
    // SAFETY: before this process's own threads (criterion's, if any, do not touch the
    // environment).
    #[allow(unsafe_code)]
    unsafe {
        allday::threads::configure_cpu_process()
    };
    let mut group = c.benchmark_group("depthnet_infer");
    group.sample_size(10);
    let net = DepthNet::new(ResnetDepth::R18, &Device::Cpu, 0).unwrap();
    for (b, h, w) in [(1, 192, 640), (4, 96, 320)] {
        let x = input(b, h, w, 1);
        group.bench_function(BenchmarkId::from_parameter(format!("b{b}_{w}x{h}")), |bench| {
            bench.iter(|| black_box(net.forward(&x, false).unwrap()))
        });
    }
    group.finish();
}

/// Depth on the target, motion for both sources, a loss touching every output, backward.
fn train_step(depth: &DepthNet, motion: &MotionNet, frames: &[Tensor; 3]) -> candle_core::backprop::GradStore {
    let disps = depth.forward(&frames[1], true).unwrap();
    let mut loss = disps.iter().map(|d| d.mean_all().unwrap()).reduce(|a, b| (a + b).unwrap()).unwrap();
    for s in [&frames[0], &frames[2]] {
        let m = motion.forward(&frames[1], s, true).unwrap();
        loss = (loss + m.axisangle.sum_all().unwrap() + m.translation.sum_all().unwrap()).unwrap();
        if let Some(f) = m.flow {
            loss = (loss + f[0].mean_all().unwrap()).unwrap();
        }
        if let Some(l) = m.lighting {
            loss = (loss + l.apply(s).unwrap().mean_all().unwrap()).unwrap();
        }
    }
    allday::ops::backward(&loss).unwrap()
}

fn training(c: &mut Criterion) {
    // SAFETY: before this process's own threads (criterion's, if any, do not touch the
    // environment).
    #[allow(unsafe_code)]
    unsafe {
        allday::threads::configure_cpu_process()
    };
    let mut group = c.benchmark_group("depth_motion_fwdbwd");
    group.sample_size(10);
    let dev = Device::Cpu;
    let depth = DepthNet::new(ResnetDepth::R18, &dev, 0).unwrap();
    let frames = [input(4, 96, 320, 2), input(4, 96, 320, 3), input(4, 96, 320, 4)];
    let pose_only =
        MotionNet::new(MotionNetConfig { residual_flow: false, lighting: None, ..Default::default() }, &dev, 1)
            .unwrap();
    group.bench_function(BenchmarkId::from_parameter("pose_b4_320x96"), |bench| {
        bench.iter(|| black_box(train_step(&depth, &pose_only, &frames)))
    });
    let full = MotionNet::new(MotionNetConfig::default(), &dev, 1).unwrap();
    group.bench_function(BenchmarkId::from_parameter("full_b4_320x96"), |bench| {
        bench.iter(|| black_box(train_step(&depth, &full, &frames)))
    });
    group.finish();
}

criterion_group!(benches, inference, training);
criterion_main!(benches);
