//! Quick timing of the fused sampler, SSIM, photometric error and minimum reprojection
//! (median of N runs), for profiling.
use allday::geometry::{Padding, bilinear_sample};
use allday::ops::SeededRng;
use allday::photometric::{mean_of_finite, min_reprojection, photometric_error, photometric_error_composed, ssim_loss};
use allday_ops::RandomTensors;
use candle_core::{DType, Device, Tensor, Var};
use std::time::Instant;

fn median_ms(mut f: impl FnMut(), runs: usize) -> f64 {
    for _ in 0..3 {
        f();
    }
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[runs / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let what = std::env::args().nth(1).unwrap_or_default();
    let (b, c, h, w) = (4, 3, 96, 320);
    let mut rng = SeededRng::new(0);
    let img = rng.uniform((b, c, h, w), 0.0, 1.0, DType::F32, &Device::Cpu)?;
    let grid = Var::from_tensor(&rng.uniform((b, h, w, 2), 0.0, 300.0, DType::F32, &Device::Cpu)?)?;
    if what.is_empty() || what == "sample" {
        let g = grid.as_detached_tensor();
        println!(
            "sample fwd {:.3} ms",
            median_ms(
                || {
                    bilinear_sample(&img, &g, Padding::Border).unwrap();
                },
                50
            )
        );
        println!(
            "sample fwdbwd {:.3} ms",
            median_ms(
                || {
                    bilinear_sample(&img, grid.as_tensor(), Padding::Border)
                        .unwrap()
                        .sum_all()
                        .unwrap()
                        .backward()
                        .unwrap();
                },
                50
            )
        );
    }
    if what == "overheads" {
        candle_overheads();
    }
    if what.is_empty() || what == "ssim" {
        let a = Var::from_tensor(&img)?;
        println!(
            "ssim fwd {:.3} ms",
            median_ms(
                || {
                    ssim_loss(
                        &img,
                        &grid
                            .as_tensor()
                            .narrow(3, 0, 1)
                            .unwrap()
                            .reshape((4, 1, 96, 320))
                            .unwrap()
                            .broadcast_as((4, 3, 96, 320))
                            .unwrap()
                            .contiguous()
                            .unwrap(),
                    )
                    .unwrap();
                },
                20
            )
        );
        let bb = img.sqrt()?;
        println!(
            "ssim fwdbwd {:.3} ms",
            median_ms(
                || {
                    ssim_loss(a.as_tensor(), &bb).unwrap().mean_all().unwrap().backward().unwrap();
                },
                20
            )
        );
    }
    if what.is_empty() || what == "photometric" {
        // The training step's shape: B=4 at 320x192.
        let mut rng = SeededRng::new(1);
        let pred = Var::from_tensor(&rng.uniform((4, 3, 192, 320), 0.0, 1.0, DType::F32, &Device::Cpu)?)?;
        let target = rng.uniform((4, 3, 192, 320), 0.0, 1.0, DType::F32, &Device::Cpu)?;
        for composed in [false, true] {
            let f = if composed { photometric_error_composed } else { photometric_error };
            let fwd = median_ms(|| drop(f(pred.as_tensor(), &target, 0.85).unwrap()), 20);
            let fwdbwd = median_ms(
                || drop(f(pred.as_tensor(), &target, 0.85).unwrap().mean_all().unwrap().backward().unwrap()),
                20,
            );
            println!("photometric composed={composed} fwd {fwd:.3} ms fwdbwd {fwdbwd:.3} ms");
        }
    }
    if what.is_empty() || what == "mask" {
        // The in-bounds mask of a reconstruction at the training step's shape.
        let coords = SeededRng::new(4).uniform((4, 192, 320, 2), -20.0, 340.0, DType::F32, &Device::Cpu)?;
        let ms = median_ms(|| drop(allday::geometry::in_bounds_mask(&coords, 320, 192).unwrap()), 20);
        println!("in_bounds_mask {ms:.3} ms");
    }
    if what.is_empty() || what == "minrep" {
        // Monodepth2's minimum reprojection at the training step's shape: two identity and
        // two reprojection candidates of B=4 320x192.
        let mut rng = SeededRng::new(2);
        let cand = |rng: &mut SeededRng| rng.uniform((4, 1, 192, 320), 0.0, 1.0, DType::F32, &Device::Cpu);
        let ids = [cand(&mut rng)?, cand(&mut rng)?];
        let reps = [Var::from_tensor(&cand(&mut rng)?)?, Var::from_tensor(&cand(&mut rng)?)?];
        let reps = [reps[0].as_tensor().clone(), reps[1].as_tensor().clone()];
        let noise = median_ms(|| drop(rng.normal((4, 1, 192, 320), 0.0, 1e-5, DType::F32, &Device::Cpu).unwrap()), 20);
        let mut rng = SeededRng::new(3);
        let fwd = median_ms(|| drop(min_reprojection(&reps, &ids, &mut rng).unwrap()), 20);
        let fwdbwd = median_ms(
            || {
                drop(
                    mean_of_finite(&min_reprojection(&reps, &ids, &mut rng).unwrap().loss).unwrap().backward().unwrap(),
                )
            },
            20,
        );
        let all = Tensor::cat(&[&ids[0], &ids[1], &reps[0], &reps[1]], 1)?;
        let fused = median_ms(|| drop(allday::ops::min_over_channels(&all).unwrap()), 20);
        let composed = median_ms(|| drop(allday::ops::min_over_channels_composed(&all).unwrap()), 20);
        let cat = median_ms(|| drop(Tensor::cat(&[&ids[0], &ids[1], &reps[0], &reps[1]], 1).unwrap()), 20);
        println!("min_over_channels fused {fused:.3} ms composed {composed:.3} ms; cat {cat:.3} ms");
        println!("min_reprojection noise {noise:.3} ms fwd {fwd:.3} ms fwdbwd (with the finite mean) {fwdbwd:.3} ms");
    }
    Ok(())
}

#[allow(dead_code)]
fn candle_overheads() {
    let dev = Device::Cpu;
    let x = candle_core::Tensor::ones((4, 3, 96, 320), DType::F32, &dev).unwrap();
    let c = candle_core::Tensor::ones((4, 96, 320, 2), DType::F32, &dev).unwrap();
    println!(
        "sum_all {:.3} ms",
        median_ms(
            || {
                x.sum_all().unwrap();
            },
            50
        )
    );
    let one = candle_core::Tensor::ones((), DType::F32, &dev).unwrap();
    println!(
        "broadcast+contiguous {:.3} ms",
        median_ms(
            || {
                one.broadcast_as((4, 3, 96, 320)).unwrap().contiguous().unwrap();
            },
            50
        )
    );
    println!(
        "zeros+add coords {:.3} ms",
        median_ms(
            || {
                c.zeros_like().unwrap().add(&c).unwrap();
            },
            50
        )
    );
}
