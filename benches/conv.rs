//! Convolution and the ResNet-18 encoder on CPU, as the CPU-speed goals name them: a 3x3
//! conv 64->64 forward and forward + backward at [4,64,48,160], the encoder forward (eval
//! batch norm) at [1,3,192,640] and forward + backward (train batch norm) at [4,3,96,320].
//! Mirrors `benches/pytorch/torch_bench.py` (`conv3x3_*`, `enc_*`). The 3x3 conv is also
//! timed under `KernelPolicy::composed()` (candle's own convolution), the reference the
//! fused kernel replaces.

use allday::nets::{Params, ResnetDepth, ResnetEncoder};
use allday::ops::{ConvSpec, KernelPolicy, SeededRng, backward, conv2d};
use allday_ops::RandomTensors;
use candle_core::{DType, Device, Tensor, Var};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn conv(c: &mut Criterion) {
    // SAFETY: before this process's own threads (criterion's, if any, do not touch the
    // environment).
    #[allow(unsafe_code)]
    unsafe {
        allday::threads::configure_cpu_process()
    };
    let dev = Device::Cpu;
    let mut rng = SeededRng::new(1);
    let x = rng.uniform((4, 64, 48, 160), -1.0, 1.0, DType::F32, &dev).unwrap();
    let w = rng.uniform((64, 64, 3, 3), -0.05, 0.05, DType::F32, &dev).unwrap();
    let (xv, wv) = (Var::from_tensor(&x).unwrap(), Var::from_tensor(&w).unwrap());
    let mut group = c.benchmark_group("conv3x3");
    group.sample_size(20);
    for (suffix, policy) in [("", KernelPolicy::default()), ("_composed", KernelPolicy::composed())] {
        group.bench_function(BenchmarkId::from_parameter(format!("fwd{suffix}")), |b| {
            policy.scope(|| b.iter(|| black_box(conv2d(&x, &w, None, ConvSpec::zeros(1, 1)).unwrap())))
        });
        group.bench_function(BenchmarkId::from_parameter(format!("fwdbwd{suffix}")), |b| {
            policy.scope(|| {
                b.iter(|| {
                    let y = conv2d(xv.as_tensor(), wv.as_tensor(), None, ConvSpec::zeros(1, 1)).unwrap();
                    black_box(backward(&y.sum_all().unwrap()).unwrap())
                })
            })
        });
    }
    group.finish();
}

fn encoder(c: &mut Criterion) {
    // SAFETY: before this process's own threads (criterion's, if any, do not touch the
    // environment).
    #[allow(unsafe_code)]
    unsafe {
        allday::threads::configure_cpu_process()
    };
    let dev = Device::Cpu;
    let (params, b) = Params::new(&dev, DType::F32);
    let enc = ResnetEncoder::new(&b, ResnetDepth::R18, 1).unwrap();
    params.initialise(0).unwrap();
    let input = |n: usize, h: usize, w: usize| -> Tensor {
        SeededRng::new(2).uniform((n, 3, h, w), 0.0, 1.0, DType::F32, &dev).unwrap()
    };
    let mut group = c.benchmark_group("encoder");
    group.sample_size(10);
    let x = input(1, 192, 640);
    group.bench_function(BenchmarkId::from_parameter("fwd_b1_640x192"), |bench| {
        bench.iter(|| black_box(enc.forward(&x, false).unwrap()))
    });
    let x = input(4, 96, 320);
    group.bench_function(BenchmarkId::from_parameter("fwdbwd_b4_320x96"), |bench| {
        bench.iter(|| {
            let f = enc.forward(&x, true).unwrap();
            black_box(backward(&f[4].sum_all().unwrap()).unwrap())
        })
    });
    group.finish();
}

criterion_group!(benches, conv, encoder);
criterion_main!(benches);
