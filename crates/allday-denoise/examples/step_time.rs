//! Seconds per training step and per inference batch (quick sizing of experiments).
//! `cargo run --release -p allday-denoise --example step_time -- <crop> <batch>`
use allday_denoise::{Denoiser, DenoiserTrainer, Image, Noise, TrainConfig, Unet};
use candle_core::{DType, Device, Tensor};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<usize> = std::env::args().skip(1).map(|a| a.parse()).collect::<Result<_, _>>()?;
    let (crop, batch) = (args.first().copied().unwrap_or(128), args.get(1).copied().unwrap_or(4));
    let dev = Device::Cpu;
    let img = Image::new(320, 192, (0..320 * 192).map(|i| [(i % 7) as f32 / 7.0, 0.3, 0.5]).collect())?;
    let net = Unet::initialised_scaled(0, 1.0, &dev)?;
    let config = TrainConfig { steps: 6, batch, crop, ..Default::default() };
    let mut trainer = DenoiserTrainer::new(&net, config, Noise::AsIs)?;
    trainer.step(std::slice::from_ref(&img))?;
    let t = Instant::now();
    for _ in 0..5 {
        trainer.step(std::slice::from_ref(&img))?;
    }
    println!("train step crop {crop} batch {batch}: {:.3} s", t.elapsed().as_secs_f64() / 5.0);
    let x = Tensor::rand(0f32, 1., (4, 3, 192, 320), &dev)?.to_dtype(DType::F32)?;
    let d = Denoiser::new(&net);
    d.denoise(&x)?;
    let t = Instant::now();
    for _ in 0..3 {
        d.denoise(&x)?;
    }
    println!("inference [4,3,192,320]: {:.3} s", t.elapsed().as_secs_f64() / 3.0);
    Ok(())
}
