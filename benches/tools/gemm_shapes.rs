//! The GEMM yardstick for the per-shape goal: candle's `matmul` (the `gemm` crate, on the
//! widest SIMD kernels the CPU has) on the im2col GEMM shapes of the 3x3 conv 64->64 at
//! [4,64,48,160], in the four operand layouts, GFLOP/s of the median of 15 calls. Its
//! PyTorch counterpart is `benches/pytorch/gemm_shapes.py` (torch.mm); compare with
//! `examples/conv_shapes`.
//!
//! `cargo run --release --example gemm_shapes`
use candle_core::{DType, Device, Tensor};
use std::time::Instant;

fn main() -> candle_core::Result<()> {
    // (name, M, N, K): the forward as pixels x channels and channels x pixels, the weight
    // gradient, the input gradient, and a square reference.
    let shapes = [
        ("conv_P64", 30720, 64, 576),
        ("conv_64P", 64, 30720, 576),
        ("wgrad", 64, 576, 30720),
        ("igrad", 30720, 576, 64),
        ("sq1024", 1024, 1024, 1024),
    ];
    let dev = Device::Cpu;
    for (name, m, n, k) in shapes {
        let mut line = format!("{name:<9}");
        for (ta, tb) in [(false, false), (false, true), (true, false), (true, true)] {
            // A transposed operand is stored the other way round and viewed through `t()`.
            let a =
                if ta { Tensor::randn(0f32, 1., (k, m), &dev)?.t()? } else { Tensor::randn(0f32, 1., (m, k), &dev)? };
            let b =
                if tb { Tensor::randn(0f32, 1., (n, k), &dev)?.t()? } else { Tensor::randn(0f32, 1., (k, n), &dev)? };
            for _ in 0..3 {
                a.matmul(&b)?;
            }
            let mut times: Vec<f64> = (0..15)
                .map(|_| {
                    let t0 = Instant::now();
                    let c = a.matmul(&b);
                    let dt = t0.elapsed().as_secs_f64();
                    c.map(|_| dt)
                })
                .collect::<candle_core::Result<_>>()?;
            times.sort_by(f64::total_cmp);
            let gflops = 2.0 * (m * n * k) as f64 / times[7] / 1e9;
            line += &format!("  {}{} {gflops:>4.0}", if ta { 'T' } else { 'N' }, if tb { 'T' } else { 'N' });
        }
        println!("{line}  GFLOP/s ({:?})", DType::F32);
    }
    Ok(())
}
