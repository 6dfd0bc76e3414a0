//! The sparsity loss against PyTorch, its invariants, and the flow helpers.

use allday_flow::{
    SparsityReduction, add_flow_to_coords, color_wheel_legend, endpoint_error, flow_to_image, sparsity_loss,
    sparsity_loss_reduced, upsample_flow,
};
use allday_ops::RandomTensors;
use allday_ops::SeededRng;
use allday_testkit::{assert_close, check_gradient, fixture, fixture_dir, values};
use candle_core::{DType, Device, Tensor, Var};
use proptest::prelude::*;

const DEV: Device = Device::Cpu;

fn fx(name: &str) -> Tensor {
    fixture(fixture_dir(env!("CARGO_MANIFEST_DIR")), name).unwrap()
}

#[test]
fn sparsity_matches_pytorch() {
    let vars: Vec<Var> = (0..4).map(|s| Var::from_tensor(&fx(&format!("sparsity_flow_{s}"))).unwrap()).collect();
    let flows: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
    let loss = sparsity_loss(&flows).unwrap();
    assert_close(&loss.reshape(1).unwrap(), &fx("sparsity_out"), 1e-5, "loss").unwrap();
    let g = loss.backward().unwrap();
    for (s, v) in vars.iter().enumerate() {
        assert_close(g.get(v.as_tensor()).unwrap(), &fx(&format!("sparsity_grad_{s}")), 1e-5, &format!("grad {s}"))
            .unwrap();
    }
}

/// The paper's L_r written out on the host: per scale, item and channel the mean m of |R|,
/// then sum over pixels of m sqrt(1 + |R| / m); channels summed, items averaged, / 2^s.
fn paper_sum(flows: &[Tensor]) -> f64 {
    let mut total = 0.0;
    for (s, r) in flows.iter().enumerate() {
        let (b, c, h, w) = r.dims4().unwrap();
        let v = values(r).unwrap();
        let mut scale = 0.0;
        for plane in v.chunks_exact(h * w).take(b * c) {
            let m = plane.iter().map(|x| x.abs()).sum::<f64>() / (h * w) as f64;
            scale += plane.iter().map(|x| m * (1.0 + x.abs() / m).sqrt()).sum::<f64>();
        }
        total += scale / b as f64 / 2f64.powi(s as i32);
    }
    total
}

#[test]
fn the_sum_reduction_is_the_papers_sum_over_pixels() {
    let mut rng = SeededRng::new(9);
    let flows: Vec<Tensor> = [(8, 16), (4, 8), (2, 4)]
        .iter()
        .map(|&(h, w)| rng.normal((2, 2, h, w), 0.0, 1.5, DType::F64, &DEV).unwrap())
        .collect();
    let sum = sparsity_loss_reduced(&flows, SparsityReduction::Sum).unwrap().to_scalar::<f64>().unwrap();
    let expected = paper_sum(&flows);
    assert!((sum - expected).abs() < 1e-9 * expected, "{sum} vs {expected}");
    // The mean divides each scale by its 2 x H x W values per item: at one scale exactly.
    let one = &flows[..1];
    let mean = sparsity_loss_reduced(one, SparsityReduction::Mean).unwrap().to_scalar::<f64>().unwrap();
    assert!((mean * (2 * 8 * 16) as f64 - paper_sum(one)).abs() < 1e-9 * mean * 256.0, "{mean}");
    assert_eq!(mean, sparsity_loss(one).unwrap().to_scalar::<f64>().unwrap());
}

#[test]
fn zero_flow_has_zero_loss_and_finite_zero_gradient() {
    let zero = Var::from_tensor(&Tensor::zeros((2, 2, 6, 8), DType::F32, &DEV).unwrap()).unwrap();
    let loss = sparsity_loss(&[zero.as_tensor().clone()]).unwrap();
    assert_eq!(loss.to_scalar::<f32>().unwrap(), 0.0);
    let g = loss.backward().unwrap();
    let g = values(g.get(zero.as_tensor()).unwrap()).unwrap();
    assert!(g.iter().all(|v| *v == 0.0), "{g:?}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// sparsity(k R) = k sparsity(R) for k > 0.
    #[test]
    fn sparsity_is_positively_homogeneous(seed in 0u64..1000, k in 0.01..100.0f64) {
        let mut rng = SeededRng::new(seed);
        let flows: Vec<Tensor> = (0..3).map(|s| rng.normal((2, 2, 8 >> s, 12 >> s), 0.0, 3.0, DType::F64, &DEV).unwrap()).collect();
        let scaled: Vec<Tensor> = flows.iter().map(|f| (f * k).unwrap()).collect();
        let (a, b) = (sparsity_loss(&flows).unwrap().to_scalar::<f64>().unwrap(), sparsity_loss(&scaled).unwrap().to_scalar::<f64>().unwrap());
        prop_assert!((b - k * a).abs() <= 1e-9 * (1.0 + b.abs()), "{b} vs {}", k * a);
    }

    /// Upsampling a constant flow scales it by the size ratio per axis.
    #[test]
    fn upsampled_constant_flow_scales(u in -5.0..5.0f64, v in -5.0..5.0f64, s in 1usize..4) {
        let (h, w) = (3usize, 5usize);
        let flow = Tensor::cat(&[(Tensor::ones((1, 1, h, w), DType::F32, &DEV).unwrap() * u).unwrap(),
                                 (Tensor::ones((1, 1, h, w), DType::F32, &DEV).unwrap() * v).unwrap()], 1).unwrap();
        let f = 1 << s;
        let up = upsample_flow(&flow, h * f, w * f).unwrap();
        let vals = values(&up).unwrap();
        let n = h * w * f * f;
        prop_assert!(vals[..n].iter().all(|x| (x - u * f as f64).abs() < 1e-4));
        prop_assert!(vals[n..].iter().all(|x| (x - v * f as f64).abs() < 1e-4));
    }
}

#[test]
fn sparsity_gradient_matches_finite_differences() {
    let mut rng = SeededRng::new(9);
    let f0 = rng.normal((1, 2, 4, 6), 0.0, 2.0, DType::F64, &DEV).unwrap();
    let f1 = rng.normal((1, 2, 2, 3), 0.0, 2.0, DType::F64, &DEV).unwrap();
    // m is a stop-gradient, so the analytic gradient treats it as a constant: compare
    // against finite differences of the same function with m frozen at its value.
    let m0 = f0.abs().unwrap().mean_keepdim(3).unwrap().mean_keepdim(2).unwrap();
    let frozen = move |r: &Tensor| -> candle_core::Result<Tensor> {
        let ratio = r.abs()?.broadcast_div(&(&m0 + 1e-12)?)?;
        (ratio + 1.0)?.sqrt()?.broadcast_mul(&m0)?.mean_all()
    };
    let analytic = {
        let v = Var::from_tensor(&f0).unwrap();
        let g = sparsity_loss(&[v.as_tensor().clone(), f1.clone()]).unwrap().backward().unwrap();
        g.get(v.as_tensor()).unwrap().clone()
    };
    let reference = {
        let v = Var::from_tensor(&f0).unwrap();
        let g = frozen(v.as_tensor()).unwrap().backward().unwrap();
        g.get(v.as_tensor()).unwrap().clone()
    };
    assert_close(&analytic, &reference, 1e-12, "stop-gradient").unwrap();
    check_gradient(&f0, frozen, 1e-6, 1e-6, "frozen-m sparsity").unwrap();
}

#[test]
fn flow_moves_coordinates_and_epe_measures_it() {
    let coords = Tensor::zeros((1, 2, 3, 2), DType::F32, &DEV).unwrap();
    let flow = Tensor::new(&[[[[1f32, 2., 3.], [4., 5., 6.]], [[-1f32, -2., -3.], [-4., -5., -6.]]]], &DEV).unwrap();
    let moved = values(&add_flow_to_coords(&coords, &flow).unwrap()).unwrap();
    assert_eq!(moved, [1., -1., 2., -2., 3., -3., 4., -4., 5., -5., 6., -6.]);
    let zero = flow.zeros_like().unwrap();
    let epe = endpoint_error(&flow, &zero, None).unwrap().to_scalar::<f32>().unwrap();
    let expect = (1..=6).map(|k| (2.0 * (k * k) as f32).sqrt()).sum::<f32>() / 6.0;
    assert!((epe - expect).abs() < 1e-5);
}

#[test]
fn colours_follow_the_wheel() {
    let flow = Tensor::new(&[[[0f32, 1., -1., 0.]], [[0f32, 0., 0., 1.]]], &DEV).unwrap(); // [2,1,4]
    let img = flow_to_image(&flow, Some(1.0)).unwrap();
    assert_eq!(img.get_pixel(0, 0).0, [255, 255, 255]); // no motion: white
    let (right, left, down) = (img.get_pixel(1, 0).0, img.get_pixel(2, 0).0, img.get_pixel(3, 0).0);
    assert_ne!(right, left);
    assert_ne!(right, down);
    assert!(right[0] > 200 && right[1] < 60 && right[2] < 60, "rightward motion is red: {right:?}");
    assert!(left[0] < 60 && left[2] > 200, "leftward motion is cyan-blue: {left:?}");
    let legend = color_wheel_legend(33);
    assert_eq!(legend.get_pixel(16, 16).0, [255, 255, 255]);
    assert!(flow_to_image(&flow, Some(-1.0)).unwrap_err().to_string().contains("`max_magnitude`"));
}

#[test]
fn bad_inputs_name_the_argument() {
    let e = sparsity_loss(&[]).unwrap_err().to_string();
    assert!(e.contains("`flows`"), "{e}");
    let e = sparsity_loss(&[Tensor::zeros((1, 3, 4, 4), DType::F32, &DEV).unwrap()]).unwrap_err().to_string();
    assert!(e.contains("`flows`") && e.contains("[B,2,H,W]"), "{e}");
    let flow = Tensor::zeros((1, 2, 4, 4), DType::F32, &DEV).unwrap();
    let e = add_flow_to_coords(&Tensor::zeros((1, 4, 5, 2), DType::F32, &DEV).unwrap(), &flow).unwrap_err().to_string();
    assert!(e.contains("`coords`"), "{e}");
    let e = upsample_flow(&Tensor::zeros((1, 2, 4), DType::F32, &DEV).unwrap(), 8, 8).unwrap_err().to_string();
    assert!(e.contains("`flow`"), "{e}");
}
