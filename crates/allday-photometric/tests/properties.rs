//! Invariants of SSIM and the minimum reprojection, and fused == composed.

use allday_ops::RandomTensors;
use allday_ops::SeededRng;
use allday_photometric::{
    edge_aware_second_order_smoothness, edge_aware_smoothness, invalid_to_infinity, mean_of_finite, min_reprojection,
    photometric_error, photometric_error_composed, ssim_loss, ssim_loss_composed,
};
use allday_testkit::{assert_close, check_gradient, values};
use candle_core::{DType, Device, Tensor, Var};
use proptest::prelude::*;

const DEV: Device = Device::Cpu;

fn image(shape: (usize, usize, usize, usize), seed: u64) -> Tensor {
    SeededRng::new(seed).uniform(shape, 0.0, 1.0, DType::F32, &DEV).unwrap()
}

fn shapes() -> impl Strategy<Value = (usize, usize, usize, usize)> {
    (1usize..3, 1usize..4, 2usize..13, 2usize..14)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]

    /// SSIM loss of an image with itself is 0; it is symmetric and lies in [0, 1];
    /// permuting channels permutes it.
    #[test]
    fn ssim_invariants(s in shapes(), seed in 0u64..1000) {
        let (x, y) = (image(s, seed), image(s, seed + 7));
        let same = values(&ssim_loss(&x, &x).unwrap()).unwrap();
        prop_assert!(same.iter().all(|v| v.abs() < 1e-6), "self {:?}", same.iter().cloned().fold(0.0, f64::max));
        let (a, b) = (ssim_loss(&x, &y).unwrap(), ssim_loss(&y, &x).unwrap());
        assert_close(&a, &b, 1e-6, "symmetric").map_err(TestCaseError::fail)?;
        prop_assert!(values(&a).unwrap().iter().all(|v| (0.0..=1.0).contains(v)));
        if s.1 > 1 {
            let flip = |t: &Tensor| t.flip(&[1]).unwrap();
            assert_close(&ssim_loss(&flip(&x), &flip(&y)).unwrap(), &flip(&a), 1e-6, "channels").map_err(TestCaseError::fail)?;
        }
    }

    /// The fused SSIM equals the composed one, outputs and both gradients.
    #[test]
    fn ssim_fused_equals_composed(s in shapes(), seed in 0u64..1000) {
        let x = Var::from_tensor(&image(s, seed)).unwrap();
        let y = Var::from_tensor(&image(s, seed + 1)).unwrap();
        let up = SeededRng::new(seed + 2).uniform(s, -1.0, 1.0, DType::F32, &DEV).unwrap();
        let run = |composed: bool| {
            let out = if composed { ssim_loss_composed(x.as_tensor(), y.as_tensor()) } else { ssim_loss(x.as_tensor(), y.as_tensor()) }.unwrap();
            let g = (&out * &up).unwrap().sum_all().unwrap().backward().unwrap();
            (out, g.get(x.as_tensor()).unwrap().clone(), g.get(y.as_tensor()).unwrap().clone())
        };
        let (of, gxf, gyf) = run(false);
        let (oc, gxc, gyc) = run(true);
        assert_close(&of, &oc, 1e-5, "out").map_err(TestCaseError::fail)?;
        assert_close(&gxf, &gxc, 1e-4, "grad x").map_err(TestCaseError::fail)?;
        assert_close(&gyf, &gyc, 1e-4, "grad y").map_err(TestCaseError::fail)?;
    }

    /// The fused photometric error equals the composed one, outputs and both gradients,
    /// for any SSIM weight (the endpoints included) and a broadcast upstream gradient.
    #[test]
    fn photometric_fused_equals_composed(s in shapes(), seed in 0u64..1000, alpha in prop_oneof![Just(0.0), Just(1.0), 0.0f64..1.0]) {
        let x = Var::from_tensor(&image(s, seed)).unwrap();
        let y = Var::from_tensor(&image(s, seed + 1)).unwrap();
        let up = SeededRng::new(seed + 2).uniform((s.0, 1, s.2, s.3), -1.0, 1.0, DType::F32, &DEV).unwrap();
        let run = |composed: bool| {
            let f = if composed { photometric_error_composed } else { photometric_error };
            let out = f(x.as_tensor(), y.as_tensor(), alpha).unwrap();
            prop_assert_eq!(out.dims(), &[s.0, 1, s.2, s.3]);
            // Weighted by `up` for one run and by the broadcast gradient of `sum` for the other.
            let loss = if seed % 2 == 0 { (&out * &up).unwrap().sum_all().unwrap() } else { out.sum_all().unwrap() };
            let g = loss.backward().unwrap();
            Ok((out, g.get(x.as_tensor()).unwrap().clone(), g.get(y.as_tensor()).unwrap().clone()))
        };
        let (of, gxf, gyf) = run(false)?;
        let (oc, gxc, gyc) = run(true)?;
        assert_close(&of, &oc, 1e-5, "out").map_err(TestCaseError::fail)?;
        assert_close(&gxf, &gxc, 1e-4, "grad pred").map_err(TestCaseError::fail)?;
        assert_close(&gyf, &gyc, 1e-4, "grad target").map_err(TestCaseError::fail)?;
    }

    /// The minimum picks the smallest candidate; `+inf` candidates never win while a
    /// finite one exists; the mean skips pixels with no finite candidate.
    #[test]
    fn min_reprojection_picks_the_minimum(seed in 0u64..1000, h in 1usize..6, w in 1usize..6) {
        let mut rng = SeededRng::new(seed);
        let a = rng.uniform((1, 1, h, w), 0.0, 1.0, DType::F32, &DEV).unwrap();
        let b = rng.uniform((1, 1, h, w), 0.0, 1.0, DType::F32, &DEV).unwrap();
        let id = rng.uniform((1, 1, h, w), 0.0, 1.0, DType::F32, &DEV).unwrap();
        let mask = rng.uniform((1, 1, h, w), 0.0, 1.0, DType::F32, &DEV).unwrap().ge(0.3).unwrap().to_dtype(DType::F32).unwrap();
        let a_masked = invalid_to_infinity(&a, &mask).unwrap();
        let m = min_reprojection(&[a_masked.clone(), b.clone()], std::slice::from_ref(&id), &mut rng).unwrap();
        let (va, vb, vi, vm) = (values(&a).unwrap(), values(&b).unwrap(), values(&id).unwrap(), values(&mask).unwrap());
        let (loss, win) = (values(&m.loss).unwrap(), values(&m.winner.to_dtype(DType::F64).unwrap()).unwrap());
        for p in 0..h * w {
            let cands = [vi[p], if vm[p] > 0.0 { va[p] } else { f64::INFINITY }, vb[p]];
            let (best, bv) = cands.iter().enumerate().fold((0, f64::INFINITY), |acc, (i, &v)| if v < acc.1 { (i, v) } else { acc });
            // The identity's 1e-5 noise can only flip a near-tie.
            prop_assert!((loss[p] - bv).abs() < 1e-4);
            if (cands[best] - cands.iter().enumerate().filter(|(i, _)| *i != best).map(|(_, v)| *v).fold(f64::INFINITY, f64::min)).abs() > 1e-3 {
                prop_assert_eq!(win[p] as usize, best);
            }
        }
        let all_inf = invalid_to_infinity(&a, &a.zeros_like().unwrap()).unwrap();
        let mixed = Tensor::cat(&[all_inf, a.clone()], 3).unwrap();
        assert_close(&mean_of_finite(&mixed).unwrap(), &a.mean_all().unwrap(), 1e-6, "finite mean").map_err(TestCaseError::fail)?;
    }
}

#[test]
fn ssim_gradients_match_finite_differences() {
    let mut rng = SeededRng::new(5);
    let x = rng.uniform((1, 2, 5, 6), 0.0, 1.0, DType::F64, &DEV).unwrap();
    let y = rng.uniform((1, 2, 5, 6), 0.0, 1.0, DType::F64, &DEV).unwrap();
    let up = rng.uniform((1, 2, 5, 6), -1.0, 1.0, DType::F64, &DEV).unwrap();
    let e = |e: allday_photometric::PhotometricError| candle_core::Error::Msg(e.to_string());
    let (yy, u) = (y.clone(), up.clone());
    check_gradient(&x, move |x| ssim_loss(x, &yy).map_err(e)?.mul(&u)?.sum_all(), 1e-6, 1e-5, "ssim x").unwrap();
    let (xx, u) = (x.clone(), up.clone());
    check_gradient(&y, move |y| ssim_loss(&xx, y).map_err(e)?.mul(&u)?.sum_all(), 1e-6, 1e-5, "ssim y").unwrap();
    let (yy, u) = (y.clone(), up.narrow(1, 0, 1).unwrap());
    check_gradient(
        &x,
        move |x| photometric_error(x, &yy, 0.85).map_err(e)?.mul(&u)?.sum_all(),
        1e-6,
        1e-5,
        "photometric pred",
    )
    .unwrap();
    let (xx, u) = (x.clone(), up.narrow(1, 0, 1).unwrap());
    check_gradient(
        &y,
        move |y| photometric_error(&xx, y, 0.3).map_err(e)?.mul(&u)?.sum_all(),
        1e-6,
        1e-5,
        "photometric target",
    )
    .unwrap();
    let img = rng.uniform((1, 3, 5, 6), 0.0, 1.0, DType::F64, &DEV).unwrap();
    let disp = rng.uniform((1, 1, 5, 6), 0.1, 1.0, DType::F64, &DEV).unwrap();
    check_gradient(&disp, move |d| edge_aware_smoothness(d, &img).map_err(e), 1e-6, 1e-5, "smoothness").unwrap();
}

#[test]
fn tie_break_is_seeded() {
    let id = Tensor::full(0.5f32, (1, 1, 4, 4), &DEV).unwrap();
    let rep = Tensor::full(0.5f32, (1, 1, 4, 4), &DEV).unwrap();
    let run = |seed| {
        min_reprojection(std::slice::from_ref(&rep), std::slice::from_ref(&id), &mut SeededRng::new(seed)).unwrap()
    };
    let (a, b) = (run(3), run(3));
    assert_close(&a.loss, &b.loss, 0.0, "same seed").unwrap();
    assert_eq!(
        values(&a.winner.to_dtype(DType::F32).unwrap()).unwrap(),
        values(&b.winner.to_dtype(DType::F32).unwrap()).unwrap()
    );
    // Noise is ~1e-5: about half the tied pixels go each way.
    let won = values(&a.reprojection_won().unwrap()).unwrap().iter().sum::<f64>();
    assert!(won > 0.0 && won < 16.0, "{won}");
}

#[test]
fn bad_inputs_name_the_argument() {
    let x = Tensor::zeros((2, 3, 4, 5), DType::F32, &DEV).unwrap();
    let e = ssim_loss(&x, &Tensor::zeros((2, 3, 4, 6), DType::F32, &DEV).unwrap()).unwrap_err().to_string();
    assert!(e.contains("`y`"), "{e}");
    let e = ssim_loss(
        &Tensor::zeros((2, 3, 1, 5), DType::F32, &DEV).unwrap(),
        &Tensor::zeros((2, 3, 1, 5), DType::F32, &DEV).unwrap(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("`x`") && e.contains("H, W >= 2"), "{e}");
    let e = photometric_error(&x, &x, 1.5).unwrap_err().to_string();
    assert!(e.contains("`alpha`"), "{e}");
    let e = photometric_error(&x.to_dtype(DType::U8).unwrap(), &x, 0.85).unwrap_err().to_string();
    assert!(e.contains("`pred`") && e.contains("dtype"), "{e}");
    let e = edge_aware_smoothness(&x, &x).unwrap_err().to_string();
    assert!(e.contains("`disp`") && e.contains("[B,1,H,W]"), "{e}");
    let one = Tensor::zeros((2, 1, 4, 5), DType::F32, &DEV).unwrap();
    let e = min_reprojection(
        std::slice::from_ref(&one),
        &[Tensor::zeros((1, 1, 4, 5), DType::F32, &DEV).unwrap()],
        &mut SeededRng::new(0),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("`identity`"), "{e}");
    let e = min_reprojection(&[], &[one], &mut SeededRng::new(0)).unwrap_err().to_string();
    assert!(e.contains("`reprojection`"), "{e}");
}

#[test]
fn second_order_smoothness_is_zero_on_planes_and_counts_curvature() {
    // Disparity affine in (x, y), like a road or a facade: no cost at second order, a
    // cost at first order.
    let (h, w) = (6, 7);
    let plane: Vec<f32> = (0..h * w).map(|i| 0.2 + 0.03 * (i % w) as f32 + 0.05 * (i / w) as f32).collect();
    let plane = Tensor::from_vec(plane, (1, 1, h, w), &DEV).unwrap();
    let img = image((1, 3, h, w), 3);
    let second = edge_aware_second_order_smoothness(&plane, &img).unwrap().to_scalar::<f32>().unwrap();
    let first = edge_aware_smoothness(&plane, &img).unwrap().to_scalar::<f32>().unwrap();
    assert!(second.abs() < 1e-6 && first > 1e-3, "second {second}, first {first}");
    // A unit bump in the centre of a 3x3 map, a flat image (weights 1): the one second
    // difference per direction is |0 - 2 + 0| = 2, averaged over 3 rows (columns): 2/3 each.
    let mut bump = vec![0f32; 9];
    bump[4] = 1.0;
    let bump = Tensor::from_vec(bump, (1, 1, 3, 3), &DEV).unwrap();
    let flat = Tensor::full(0.5f32, (1, 3, 3, 3), &DEV).unwrap();
    let v = edge_aware_second_order_smoothness(&bump, &flat).unwrap().to_scalar::<f32>().unwrap();
    assert!((v - 4.0 / 3.0).abs() < 1e-6, "got {v}");
    // An image edge at the bump lowers its cost.
    let edged =
        Tensor::from_vec((0..27).map(|i| if i % 3 == 2 { 1f32 } else { 0.0 }).collect::<Vec<_>>(), (1, 3, 3, 3), &DEV)
            .unwrap();
    let lower = edge_aware_second_order_smoothness(&bump, &edged).unwrap().to_scalar::<f32>().unwrap();
    assert!(lower < v, "{lower} vs {v}");
    let err = edge_aware_second_order_smoothness(&bump.narrow(2, 0, 2).unwrap(), &flat.narrow(2, 0, 2).unwrap())
        .unwrap_err()
        .to_string();
    assert!(err.contains("disp") && err.contains(">= 3"), "{err}");
}

#[test]
fn second_order_smoothness_gradient_matches_finite_differences() {
    let mut rng = SeededRng::new(12);
    let e = |e: allday_photometric::PhotometricError| candle_core::Error::Msg(e.to_string());
    let img = rng.uniform((1, 3, 5, 6), 0.0, 1.0, DType::F64, &DEV).unwrap();
    let disp = rng.uniform((1, 1, 5, 6), 0.1, 1.0, DType::F64, &DEV).unwrap();
    check_gradient(&disp, move |d| edge_aware_second_order_smoothness(d, &img).map_err(e), 1e-6, 1e-5, "second order")
        .unwrap();
}
