//! The ops on CUDA against the CPU (a `cuda` build only; run by scripts/gpu-check.sh on a
//! GPU machine — without a GPU every test here fails opening the device).
//!
//! On the CPU the ops run their fused kernels; on CUDA the composed candle path (the
//! fused CUDA kernels of issue 23 do not exist yet). Each test feeds both devices the same
//! inputs, backpropagates the same random weighting of the output, and holds the outputs
//! and every input's gradient equal to 1e-4 of their largest magnitude (f32; the fused and
//! composed CPU paths are held to the same bound in the ops' own tests).
#![cfg(feature = "cuda")]

use allday::geometry::{self, Padding};
use allday::ops::{self, ConvPadding, ConvSpec, MaxPool2d, SeededRng};
use allday::photometric;
use allday_ops::RandomTensors;
use allday_testkit::max_relative_difference;
use candle_core::{DType, Device, Tensor, Var};

type Op<'a> = dyn Fn(&[Tensor]) -> candle_core::Result<Tensor> + 'a;

fn cuda() -> Device {
    allday::device::DeviceSpec::Cuda(0).open().expect("a CUDA device (these tests need a GPU)")
}

/// Runs `op` on `inputs` (CPU tensors) on both devices; compares outputs and gradients.
fn holds_on_cuda(name: &str, inputs: &[Tensor], differentiable: &[bool], op: &Op<'_>) {
    let gpu = cuda();
    let run = |dev: &Device| {
        let vars: Vec<Var> = inputs.iter().map(|t| Var::from_tensor(&t.to_device(dev).unwrap()).unwrap()).collect();
        let tensors: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
        let out = op(&tensors).unwrap();
        let weights = SeededRng::new(9).uniform(out.shape(), -1.0, 1.0, DType::F32, dev).unwrap();
        let grads = ops::backward(&(&out * &weights).unwrap().sum_all().unwrap()).unwrap();
        let g: Vec<Option<Tensor>> = vars.iter().map(|v| grads.get(v.as_tensor()).cloned()).collect();
        (out, g)
    };
    let (cpu_out, cpu_grads) = run(&Device::Cpu);
    let (gpu_out, gpu_grads) = run(&gpu);
    let d = max_relative_difference(&gpu_out, &cpu_out).unwrap();
    assert!(d < 1e-4, "{name}: output differs by {d:e}");
    for (i, (c, g)) in cpu_grads.iter().zip(&gpu_grads).enumerate() {
        if !differentiable[i] {
            continue;
        }
        let (c, g) = (c.as_ref().expect("a CPU gradient"), g.as_ref().expect("a CUDA gradient"));
        let d = max_relative_difference(g, c).unwrap();
        assert!(d < 1e-4, "{name}: gradient of input {i} differs by {d:e}");
    }
}

fn uniform(seed: u64, shape: &[usize], lo: f64, hi: f64) -> Tensor {
    SeededRng::new(seed).uniform(shape.to_vec(), lo, hi, DType::F32, &Device::Cpu).unwrap()
}

#[test]
fn the_sampler_holds_on_cuda() {
    let image = uniform(1, &[2, 3, 12, 16], 0.0, 1.0);
    let coords = uniform(2, &[2, 10, 14, 2], -1.5, 16.5);
    for padding in [Padding::Zeros, Padding::Border] {
        holds_on_cuda(&format!("bilinear_sample {padding:?}"), &[image.clone(), coords.clone()], &[true, true], &|t| {
            geometry::bilinear_sample(&t[0], &t[1], padding).map_err(candle_core::Error::wrap)
        });
    }
}

#[test]
fn ssim_and_the_photometric_error_hold_on_cuda() {
    let (x, y) = (uniform(3, &[2, 3, 20, 24], 0.0, 1.0), uniform(4, &[2, 3, 20, 24], 0.0, 1.0));
    holds_on_cuda("ssim_loss", &[x.clone(), y.clone()], &[true, true], &|t| {
        photometric::ssim_loss(&t[0], &t[1]).map_err(candle_core::Error::wrap)
    });
    holds_on_cuda("photometric_error", &[x, y], &[true, true], &|t| {
        photometric::photometric_error(&t[0], &t[1], photometric::SSIM_WEIGHT).map_err(candle_core::Error::wrap)
    });
}

#[test]
fn the_warp_holds_on_cuda() {
    let depth = uniform(5, &[2, 1, 12, 16], 1.0, 20.0);
    let camera = geometry::Intrinsics::new(12.0, 12.0, 7.5, 5.5, 16, 12).unwrap();
    let (k, inv_k) = (camera.to_tensor(2, &Device::Cpu).unwrap(), camera.inverse_to_tensor(2, &Device::Cpu).unwrap());
    let pose = geometry::transformation_from_parameters(
        &Tensor::new(&[[[0.01f32, -0.02, 0.005]], [[0.0, 0.01, 0.0]]], &Device::Cpu).unwrap(),
        &Tensor::new(&[[[0.05f32, 0.0, -0.3]], [[0.0, 0.02, 0.4]]], &Device::Cpu).unwrap(),
        false,
    )
    .unwrap();
    holds_on_cuda("warp_coords", &[depth, inv_k, k, pose], &[true, false, false, true], &|t| {
        geometry::warp_coords(&t[0], &t[1], &t[2], &t[3]).map_err(candle_core::Error::wrap)
    });
}

#[test]
fn the_layer_ops_hold_on_cuda() {
    let x = uniform(6, &[2, 4, 10, 12], -1.0, 1.0);
    holds_on_cuda("reflection_pad2d", std::slice::from_ref(&x), &[true], &|t| {
        ops::reflection_pad2d(&t[0], 1).map_err(candle_core::Error::wrap)
    });
    holds_on_cuda("resize_bilinear", std::slice::from_ref(&x), &[true], &|t| {
        ops::resize_bilinear(&t[0], 7, 19).map_err(candle_core::Error::wrap)
    });
    holds_on_cuda("upsample_nearest", std::slice::from_ref(&x), &[true], &|t| {
        ops::upsample_nearest(&t[0], 2).map_err(candle_core::Error::wrap)
    });
    holds_on_cuda("elu", std::slice::from_ref(&x), &[true], &|t| {
        ops::elu(&t[0], 1.0).map_err(candle_core::Error::wrap)
    });
    holds_on_cuda("max_pool2d", std::slice::from_ref(&x), &[true], &|t| {
        ops::max_pool2d(&t[0], MaxPool2d::RESNET_STEM).map_err(candle_core::Error::wrap)
    });
    holds_on_cuda("min_over_channels", std::slice::from_ref(&x), &[true], &|t| {
        Ok(ops::min_over_channels(&t[0]).map_err(candle_core::Error::wrap)?.0)
    });
}

#[test]
fn convolution_and_batch_norm_hold_on_cuda_at_batch_two() {
    // candle's CUDA conv weight gradient without cuDNN was suspected wrong for batch > 1.
    for batch in [1, 2] {
        let x = uniform(7, &[batch, 5, 11, 13], -1.0, 1.0);
        let w = uniform(8, &[6, 5, 3, 3], -0.3, 0.3);
        let b = uniform(9, &[6], -0.1, 0.1);
        for padding in [ConvPadding::Zeros, ConvPadding::Reflect] {
            let spec = ConvSpec { stride: 1, padding: 1, mode: padding };
            holds_on_cuda(
                &format!("conv2d b{batch} {padding:?}"),
                &[x.clone(), w.clone(), b.clone()],
                &[true; 3],
                &|t| ops::conv2d(&t[0], &t[1], Some(&t[2]), spec).map_err(candle_core::Error::wrap),
            );
        }
        let strided = ConvSpec::zeros(2, 3);
        let w7 = uniform(10, &[6, 5, 7, 7], -0.1, 0.1);
        holds_on_cuda(&format!("conv2d 7x7/2 b{batch}"), &[x.clone(), w7], &[true, true], &|t| {
            ops::conv2d(&t[0], &t[1], None, strided).map_err(candle_core::Error::wrap)
        });
        let (gamma, beta) = (uniform(11, &[5], 0.5, 1.5), uniform(12, &[5], -0.2, 0.2));
        holds_on_cuda(&format!("batch_norm2d b{batch}"), &[x, gamma, beta], &[true; 3], &|t| {
            Ok(ops::batch_norm2d(&t[0], &t[1], &t[2], ops::NormStats::Batch, 1e-5, true)
                .map_err(candle_core::Error::wrap)?
                .y)
        });
    }
}
