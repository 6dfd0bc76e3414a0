//! The fast convolution equals candle's own (outputs and gradients of input, weight and
//! bias) over random shapes — 1x1, 3x3, 7x7 kernels, stride 1 and 2, zero and reflection
//! padding, odd sizes, batch 1 and 3 — and finite differences in f64.

use allday_ops::RandomTensors;
use allday_ops::{ConvPadding, ConvSpec, SeededRng, conv2d, conv2d_composed, conv2d_elu, conv2d_elu_composed};
use allday_testkit::{assert_close, check_gradient};
use candle_core::{DType, Device, Tensor, Var};
use proptest::prelude::*;

mod common;

const DEV: Device = Device::Cpu;

#[allow(clippy::too_many_arguments)]
fn case(
    seed: u64,
    b: usize,
    cin: usize,
    cout: usize,
    h: usize,
    w: usize,
    k: usize,
    dtype: DType,
) -> (Tensor, Tensor, Tensor) {
    let mut rng = SeededRng::new(seed);
    let x = rng.uniform((b, cin, h, w), -1.0, 1.0, dtype, &DEV).unwrap();
    let wt = rng.uniform((cout, cin, k, k), -0.5, 0.5, dtype, &DEV).unwrap();
    let bias = rng.uniform(cout, -0.5, 0.5, dtype, &DEV).unwrap();
    (x, wt, bias)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]

    #[test]
    fn fast_equals_composed(seed in 0u64..1000, b in prop::sample::select(vec![1usize, 3]), cin in 1usize..5, cout in 1usize..6,
                            h in 5usize..14, w in 5usize..15, k in prop::sample::select(vec![1usize, 3, 7]),
                            stride in 1usize..3, reflect in proptest::bool::ANY, with_bias in proptest::bool::ANY) {
        let pad = k / 2;
        let spec = ConvSpec { stride, padding: pad, mode: if reflect { ConvPadding::Reflect } else { ConvPadding::Zeros } };
        prop_assume!(!(reflect && (pad >= h || pad >= w)));
        let (x, wt, bias) = case(seed, b, cin, cout, h, w, k, DType::F32);
        let (xv, wv, bv) = (Var::from_tensor(&x).unwrap(), Var::from_tensor(&wt).unwrap(), Var::from_tensor(&bias).unwrap());
        let bias_arg = with_bias.then(|| bv.as_tensor());
        let yf = conv2d(xv.as_tensor(), wv.as_tensor(), bias_arg, spec).unwrap();
        let yc = conv2d_composed(xv.as_tensor(), wv.as_tensor(), bias_arg, spec).unwrap();
        assert_close(&yf, &yc, 1e-4, "output").map_err(TestCaseError::fail)?;
        // candle 0.11's own conv2d backward fails ("shape mismatch in add") when a strided
        // conv does not use the last input rows / columns; those shapes are covered by the
        // finite-difference test instead.
        let aligned = (h + 2 * pad - k) % stride == 0 && (w + 2 * pad - k) % stride == 0;
        prop_assume!(aligned);
        let up = SeededRng::new(seed + 1).uniform(yf.dims(), -1.0, 1.0, DType::F32, &DEV).unwrap();
        let mut vars = vec![("x", &xv), ("weight", &wv)];
        if with_bias {
            vars.push(("bias", &bv));
        }
        common::assert_same_gradients(&yf, &yc, &up, &vars, "conv").map_err(TestCaseError::fail)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(25))]

    /// The conv + ELU op (Monodepth2's ConvBlock) equals conv then candle's ELU.
    #[test]
    fn fused_elu_equals_composed(seed in 0u64..1000, b in prop::sample::select(vec![1usize, 3]), cin in 1usize..5,
                                 cout in 1usize..6, h in 5usize..14, w in 5usize..15, with_bias in proptest::bool::ANY,
                                 alpha in prop::sample::select(vec![0.5f64, 1.0])) {
        let spec = ConvSpec::reflect(1);
        let (x, wt, bias) = case(seed, b, cin, cout, h, w, 3, DType::F32);
        let (xv, wv, bv) = (Var::from_tensor(&x).unwrap(), Var::from_tensor(&wt).unwrap(), Var::from_tensor(&bias).unwrap());
        let bias_arg = with_bias.then(|| bv.as_tensor());
        let yf = conv2d_elu(xv.as_tensor(), wv.as_tensor(), bias_arg, spec, alpha).unwrap();
        let yc = conv2d_elu_composed(xv.as_tensor(), wv.as_tensor(), bias_arg, spec, alpha).unwrap();
        assert_close(&yf, &yc, 1e-4, "output").map_err(TestCaseError::fail)?;
        let up = SeededRng::new(seed + 1).uniform(yf.dims(), -1.0, 1.0, DType::F32, &DEV).unwrap();
        let mut vars = vec![("x", &xv), ("weight", &wv)];
        if with_bias {
            vars.push(("bias", &bv));
        }
        common::assert_same_gradients(&yf, &yc, &up, &vars, "conv + ELU").map_err(TestCaseError::fail)?;
    }
}

#[test]
fn fused_elu_gradients_match_finite_differences() {
    let (x, wt, bias) = case(9, 2, 3, 4, 6, 7, 3, DType::F64);
    let up = SeededRng::new(10).uniform((2, 4, 6, 7), -1.0, 1.0, DType::F64, &DEV).unwrap();
    let e = |e: allday_ops::OpsError| candle_core::Error::Msg(e.to_string());
    let (w1, b1, u1) = (wt.clone(), bias.clone(), up.clone());
    let loss =
        move |x: &Tensor| conv2d_elu(x, &w1, Some(&b1), ConvSpec::reflect(1), 1.0).map_err(e)?.mul(&u1)?.sum_all();
    check_gradient(&x, loss, 1e-6, 1e-5, "x").unwrap();
    let (x2, b2, u2) = (x.clone(), bias.clone(), up.clone());
    let loss =
        move |w: &Tensor| conv2d_elu(&x2, w, Some(&b2), ConvSpec::reflect(1), 1.0).map_err(e)?.mul(&u2)?.sum_all();
    check_gradient(&wt, loss, 1e-6, 1e-5, "weight").unwrap();
}

#[test]
fn gradients_match_finite_differences() {
    let (x, wt, bias) = case(4, 2, 2, 3, 6, 7, 3, DType::F64);
    let up = SeededRng::new(5).uniform((2, 3, 3, 4), -1.0, 1.0, DType::F64, &DEV).unwrap();
    let spec = ConvSpec { stride: 2, padding: 1, mode: ConvPadding::Reflect };
    let e = |e: allday_ops::OpsError| candle_core::Error::Msg(e.to_string());
    let (w1, b1, u1) = (wt.clone(), bias.clone(), up.clone());
    check_gradient(&x, move |x| conv2d(x, &w1, Some(&b1), spec).map_err(e)?.mul(&u1)?.sum_all(), 1e-6, 1e-6, "x")
        .unwrap();
    let (x2, b2, u2) = (x.clone(), bias.clone(), up.clone());
    check_gradient(&wt, move |w| conv2d(&x2, w, Some(&b2), spec).map_err(e)?.mul(&u2)?.sum_all(), 1e-6, 1e-6, "weight")
        .unwrap();
    let (x3, w3, u3) = (x.clone(), wt.clone(), up.clone());
    check_gradient(&bias, move |b| conv2d(&x3, &w3, Some(b), spec).map_err(e)?.mul(&u3)?.sum_all(), 1e-6, 1e-6, "bias")
        .unwrap();
}

#[test]
fn an_untracked_input_gets_no_gradient_work() {
    let (x, wt, _) = case(6, 1, 3, 4, 8, 8, 3, DType::F32);
    let wv = Var::from_tensor(&wt).unwrap();
    let y = conv2d(&x, wv.as_tensor(), None, ConvSpec::zeros(1, 1)).unwrap();
    let g = y.sum_all().unwrap().backward().unwrap();
    assert!(g.get(&x).is_none());
    assert!(g.get(wv.as_tensor()).is_some());
}

#[test]
fn bad_arguments_are_named() {
    let x = Tensor::zeros((1, 3, 8, 8), DType::F32, &DEV).unwrap();
    let e = conv2d(&x, &Tensor::zeros((4, 2, 3, 3), DType::F32, &DEV).unwrap(), None, ConvSpec::zeros(1, 1))
        .unwrap_err()
        .to_string();
    assert!(e.contains("`weight`"), "{e}");
    let w = Tensor::zeros((4, 3, 3, 3), DType::F32, &DEV).unwrap();
    let e = conv2d(&x, &w, Some(&Tensor::zeros(3, DType::F32, &DEV).unwrap()), ConvSpec::zeros(1, 1))
        .unwrap_err()
        .to_string();
    assert!(e.contains("`bias`"), "{e}");
    let e = conv2d(&x, &w, None, ConvSpec::zeros(0, 1)).unwrap_err().to_string();
    assert!(e.contains("`spec`"), "{e}");
    let e = conv2d(&x, &w, None, ConvSpec::reflect(8)).unwrap_err().to_string();
    assert!(e.contains("`spec`"), "{e}");
    let e = conv2d_elu(&x, &w, None, ConvSpec::zeros(1, 1), f64::NAN).unwrap_err().to_string();
    assert!(e.contains("`alpha`"), "{e}");
}

#[test]
fn empty_inputs_are_named_errors() {
    // Zero input channels or zero batch items: refused with the argument named, by both
    // the plain and the ELU-fused convolution (never a panic in the tiling).
    let w = Tensor::zeros((4, 0, 3, 3), DType::F32, &DEV).unwrap();
    let x = Tensor::zeros((2, 0, 5, 6), DType::F32, &DEV).unwrap();
    let e = conv2d(&x, &w, None, ConvSpec::zeros(1, 1)).unwrap_err().to_string();
    assert!(e.contains("`x`") && e.contains("empty"), "{e}");
    let w = Tensor::ones((4, 3, 3, 3), DType::F32, &DEV).unwrap();
    let x = Tensor::zeros((0, 3, 5, 6), DType::F32, &DEV).unwrap();
    let e = conv2d_elu(&x, &w, None, ConvSpec::reflect(1), 1.0).unwrap_err().to_string();
    assert!(e.contains("`x`") && e.contains("empty"), "{e}");
}
