//! The sampler and SSIM, forward + backward, on the training step's shapes, fused
//! kernels beside the composed candle references. Mirrors `benches/pytorch/bench_ops.py`:
//! the sampler's loss is `sum(out)` with the gradient w.r.t. the coordinates only (the
//! image is data, as in training); SSIM's is `mean(ssim_loss(a, b))` with the gradient
//! w.r.t. `a`.
//!
//! `cargo bench --bench sampler_ssim`; `benches/compare.sh` alternates it with PyTorch.

use allday::geometry::{Padding, bilinear_sample, bilinear_sample_composed};
use allday::ops::SeededRng;
use allday::photometric::{ssim_loss, ssim_loss_composed};
use allday_ops::RandomTensors;
use candle_core::{DType, Device, Tensor, Var};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;

const SHAPES: [(usize, usize, usize, usize); 2] = [(4, 3, 96, 320), (1, 3, 192, 640)];

fn label((b, c, h, w): (usize, usize, usize, usize)) -> String {
    format!("{b}x{c}x{h}x{w}")
}

/// Coordinates as the PyTorch bench draws them: normalised grid uniform in [-1.1, 1.1].
fn coords(rng: &mut SeededRng, b: usize, h: usize, w: usize) -> Tensor {
    let g = rng.uniform((b, h, w, 2), -1.1, 1.1, DType::F32, &Device::Cpu).unwrap();
    let scale = Tensor::new(&[(w - 1) as f32 / 2.0, (h - 1) as f32 / 2.0], &Device::Cpu).unwrap();
    (g + 1.0).unwrap().broadcast_mul(&scale).unwrap()
}

fn sampler(c: &mut Criterion) {
    // SAFETY: before this process's own threads (criterion's, if any, do not touch the
    // environment).
    #[allow(unsafe_code)]
    unsafe {
        allday::threads::configure_cpu_process()
    };
    let mut group = c.benchmark_group("grid_sample");
    group.sample_size(30);
    for shape in SHAPES {
        let (b, ch, h, w) = shape;
        let mut rng = SeededRng::new(0);
        let img = rng.uniform((b, ch, h, w), 0.0, 1.0, DType::F32, &Device::Cpu).unwrap();
        let grid = Var::from_tensor(&coords(&mut rng, b, h, w)).unwrap();
        group.bench_function(BenchmarkId::new("fused_fwd", label(shape)), |bench| {
            let g = grid.as_detached_tensor();
            bench.iter(|| black_box(bilinear_sample(&img, &g, Padding::Border).unwrap()))
        });
        group.bench_function(BenchmarkId::new("fused_fwdbwd", label(shape)), |bench| {
            bench.iter(|| {
                let out = bilinear_sample(&img, grid.as_tensor(), Padding::Border).unwrap();
                black_box(out.sum_all().unwrap().backward().unwrap())
            })
        });
        // What candle's autograd alone costs for `sum(out).backward()` on a tensor of the
        // output's shape (zeros + broadcast add of the gradient), to read the fused
        // timings against.
        let out_var = Var::from_tensor(&img).unwrap();
        group.bench_function(BenchmarkId::new("harness_sum_backward", label(shape)), |bench| {
            bench.iter(|| black_box(out_var.as_tensor().sum_all().unwrap().backward().unwrap()))
        });
        group.bench_function(BenchmarkId::new("composed_fwdbwd", label(shape)), |bench| {
            bench.iter(|| {
                let out = bilinear_sample_composed(&img, grid.as_tensor(), Padding::Border).unwrap();
                black_box(out.sum_all().unwrap().backward().unwrap())
            })
        });
    }
    group.finish();
}

fn ssim(c: &mut Criterion) {
    let mut group = c.benchmark_group("ssim");
    group.sample_size(20);
    for shape in SHAPES {
        let mut rng = SeededRng::new(1);
        let a = Var::from_tensor(&rng.uniform(shape, 0.0, 1.0, DType::F32, &Device::Cpu).unwrap()).unwrap();
        let b = rng.uniform(shape, 0.0, 1.0, DType::F32, &Device::Cpu).unwrap();
        group.bench_function(BenchmarkId::new("fused_fwdbwd", label(shape)), |bench| {
            bench.iter(|| black_box(ssim_loss(a.as_tensor(), &b).unwrap().mean_all().unwrap().backward().unwrap()))
        });
        group.bench_function(BenchmarkId::new("composed_fwdbwd", label(shape)), |bench| {
            bench.iter(|| {
                black_box(ssim_loss_composed(a.as_tensor(), &b).unwrap().mean_all().unwrap().backward().unwrap())
            })
        });
    }
    group.finish();
}

criterion_group!(benches, sampler, ssim);
criterion_main!(benches);
