//! DepthNet inference in a loop, for profilers (`perf record`): 640x192, batch 1.
use allday::nets::{DepthNet, ResnetDepth};
use candle_core::{DType, Device, Tensor};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let runs: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(5);
    let net = DepthNet::new(ResnetDepth::R18, &Device::Cpu, 0)?;
    let x = Tensor::rand(0f32, 1., (1, 3, 192, 640), &Device::Cpu)?.to_dtype(DType::F32)?;
    for _ in 0..runs {
        let t0 = std::time::Instant::now();
        net.forward(&x, false)?;
        println!("{:.1} ms", t0.elapsed().as_secs_f64() * 1e3);
    }
    Ok(())
}
