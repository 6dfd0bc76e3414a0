//! The fused batch norm (+ ReLU) equals the composed one — outputs, batch statistics and
//! the gradients of input, weight and bias — in train and eval mode over random shapes
//! (batch 1 and 3, odd sizes), and its gradients match finite differences in f64.

use allday_ops::RandomTensors;
use allday_ops::{
    NormStats, SeededRng, batch_norm2d, batch_norm2d_add_relu, batch_norm2d_add_relu_composed, batch_norm2d_composed,
};
use allday_testkit::{assert_close, check_gradient};
use candle_core::{DType, Device, Tensor, Var};
use proptest::prelude::*;

const DEV: Device = Device::Cpu;

fn params(rng: &mut SeededRng, c: usize, dtype: DType) -> (Tensor, Tensor, Tensor, Tensor) {
    let w = rng.uniform(c, 0.5, 1.5, dtype, &DEV).unwrap();
    let b = rng.uniform(c, -0.5, 0.5, dtype, &DEV).unwrap();
    let mean = rng.uniform(c, -0.3, 0.3, dtype, &DEV).unwrap();
    let var = rng.uniform(c, 0.5, 2.0, dtype, &DEV).unwrap();
    (w, b, mean, var)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(30))]

    #[test]
    fn fused_equals_composed(seed in 0u64..1000, b in prop::sample::select(vec![1usize, 3]), c in 1usize..6,
                             h in 1usize..9, w in 2usize..11, relu in proptest::bool::ANY, train in proptest::bool::ANY) {
        let mut rng = SeededRng::new(seed);
        let x = Var::from_tensor(&(rng.uniform((b, c, h, w), -2.0, 2.0, DType::F32, &DEV).unwrap() + 0.7).unwrap()).unwrap();
        let (wt, bias, mean, var) = params(&mut rng, c, DType::F32);
        let (wv, bv) = (Var::from_tensor(&wt).unwrap(), Var::from_tensor(&bias).unwrap());
        let stats = if train { NormStats::Batch } else { NormStats::Running { mean: &mean, var: &var } };
        let f = batch_norm2d(x.as_tensor(), wv.as_tensor(), bv.as_tensor(), stats, 1e-5, relu).unwrap();
        let r = batch_norm2d_composed(x.as_tensor(), wv.as_tensor(), bv.as_tensor(), stats, 1e-5, relu).unwrap();
        assert_close(&f.y, &r.y, 1e-4, "y").map_err(TestCaseError::fail)?;
        prop_assert_eq!(f.batch_stats.is_some(), train);
        if let (Some((fm, fv)), Some((rm, rv))) = (&f.batch_stats, &r.batch_stats) {
            assert_close(fm, rm, 1e-5, "batch mean").map_err(TestCaseError::fail)?;
            assert_close(fv, rv, 1e-4, "batch var").map_err(TestCaseError::fail)?;
        }
        let up = rng.uniform(f.y.dims(), -1.0, 1.0, DType::F32, &DEV).unwrap();
        let gf = (&f.y * &up).unwrap().sum_all().unwrap().backward().unwrap();
        let gr = (&r.y * &up).unwrap().sum_all().unwrap().backward().unwrap();
        for (name, v) in [("x", &x), ("weight", &wv), ("bias", &bv)] {
            assert_close(gf.get(v.as_tensor()).unwrap(), gr.get(v.as_tensor()).unwrap(), 1e-4, name)
                .map_err(TestCaseError::fail)?;
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(30))]

    #[test]
    fn fused_residual_block_tail_equals_composed(seed in 0u64..1000, b in prop::sample::select(vec![1usize, 3]),
                                                 c in 1usize..6, h in 1usize..9, w in 2usize..11,
                                                 train in proptest::bool::ANY) {
        let mut rng = SeededRng::new(seed);
        let x = Var::from_tensor(&rng.uniform((b, c, h, w), -2.0, 2.0, DType::F32, &DEV).unwrap()).unwrap();
        let skip = Var::from_tensor(&rng.uniform((b, c, h, w), -1.5, 1.5, DType::F32, &DEV).unwrap()).unwrap();
        let (wt, bias, mean, var) = params(&mut rng, c, DType::F32);
        let (wv, bv) = (Var::from_tensor(&wt).unwrap(), Var::from_tensor(&bias).unwrap());
        let stats = if train { NormStats::Batch } else { NormStats::Running { mean: &mean, var: &var } };
        let (xt, st) = (x.as_tensor(), skip.as_tensor());
        let f = batch_norm2d_add_relu(xt, st, wv.as_tensor(), bv.as_tensor(), stats, 1e-5).unwrap();
        let r = batch_norm2d_add_relu_composed(xt, st, wv.as_tensor(), bv.as_tensor(), stats, 1e-5).unwrap();
        assert_close(&f.y, &r.y, 1e-4, "y").map_err(TestCaseError::fail)?;
        if let (Some((fm, fv)), Some((rm, rv))) = (&f.batch_stats, &r.batch_stats) {
            assert_close(fm, rm, 1e-5, "batch mean").map_err(TestCaseError::fail)?;
            assert_close(fv, rv, 1e-4, "batch var").map_err(TestCaseError::fail)?;
        }
        prop_assert_eq!(f.batch_stats.is_some(), train);
        let up = rng.uniform(f.y.dims(), -1.0, 1.0, DType::F32, &DEV).unwrap();
        let gf = (&f.y * &up).unwrap().sum_all().unwrap().backward().unwrap();
        let gr = (&r.y * &up).unwrap().sum_all().unwrap().backward().unwrap();
        for (name, v) in [("x", &x), ("residual", &skip), ("weight", &wv), ("bias", &bv)] {
            assert_close(gf.get(v.as_tensor()).unwrap(), gr.get(v.as_tensor()).unwrap(), 1e-4, name)
                .map_err(TestCaseError::fail)?;
        }
    }
}

#[test]
fn residual_gradients_match_finite_differences() {
    let mut rng = SeededRng::new(5);
    let x = rng.uniform((3, 2, 3, 5), -1.0, 1.0, DType::F64, &DEV).unwrap();
    // A skip connection large enough that the ReLU never clamps (its kink would make finite
    // differences unreliable; the masks are compared with the composed op above).
    let skip = (rng.uniform((3, 2, 3, 5), -1.0, 1.0, DType::F64, &DEV).unwrap() + 10.0).unwrap();
    let (w, b, _, _) = params(&mut rng, 2, DType::F64);
    let up = rng.uniform((3, 2, 3, 5), -1.0, 1.0, DType::F64, &DEV).unwrap();
    let e = |e: allday_ops::OpsError| candle_core::Error::Msg(e.to_string());
    let (w1, b1, s1, u1) = (w.clone(), b.clone(), skip.clone(), up.clone());
    let loss = move |x: &Tensor| {
        batch_norm2d_add_relu(x, &s1, &w1, &b1, NormStats::Batch, 1e-5).map_err(e)?.y.mul(&u1)?.sum_all()
    };
    check_gradient(&x, loss, 1e-6, 1e-6, "x").unwrap();
    let (x2, w2, b2, u2) = (x.clone(), w.clone(), b.clone(), up.clone());
    let loss = move |s: &Tensor| {
        batch_norm2d_add_relu(&x2, s, &w2, &b2, NormStats::Batch, 1e-5).map_err(e)?.y.mul(&u2)?.sum_all()
    };
    check_gradient(&skip, loss, 1e-6, 1e-6, "residual").unwrap();
    let (x3, s3, b3, u3) = (x.clone(), skip.clone(), b.clone(), up.clone());
    let loss = move |w: &Tensor| {
        batch_norm2d_add_relu(&x3, &s3, w, &b3, NormStats::Batch, 1e-5).map_err(e)?.y.mul(&u3)?.sum_all()
    };
    check_gradient(&w, loss, 1e-6, 1e-6, "weight").unwrap();
}

#[test]
fn gradients_match_finite_differences() {
    let mut rng = SeededRng::new(3);
    let x = rng.uniform((3, 2, 3, 5), -1.0, 1.0, DType::F64, &DEV).unwrap();
    let (w, b, mean, var) = params(&mut rng, 2, DType::F64);
    let up = rng.uniform((3, 2, 3, 5), -1.0, 1.0, DType::F64, &DEV).unwrap();
    let e = |e: allday_ops::OpsError| candle_core::Error::Msg(e.to_string());
    for train in [true, false] {
        let s = if train { NormStats::Batch } else { NormStats::Running { mean: &mean, var: &var } };
        // Without the ReLU (its kink makes finite differences unreliable; the fused and
        // composed ReLU masks are compared above).
        let (w1, b1, u1) = (w.clone(), b.clone(), up.clone());
        check_gradient(
            &x,
            move |x| batch_norm2d(x, &w1, &b1, s, 1e-5, false).map_err(e)?.y.mul(&u1)?.sum_all(),
            1e-6,
            1e-6,
            "x",
        )
        .unwrap();
        let (x2, b2, u2) = (x.clone(), b.clone(), up.clone());
        check_gradient(
            &w,
            move |w| batch_norm2d(&x2, w, &b2, s, 1e-5, false).map_err(e)?.y.mul(&u2)?.sum_all(),
            1e-6,
            1e-6,
            "weight",
        )
        .unwrap();
        let (x3, w3, u3) = (x.clone(), w.clone(), up.clone());
        check_gradient(
            &b,
            move |b| batch_norm2d(&x3, &w3, b, s, 1e-5, false).map_err(e)?.y.mul(&u3)?.sum_all(),
            1e-6,
            1e-6,
            "bias",
        )
        .unwrap();
    }
}

#[test]
fn bad_arguments_are_named() {
    let x = Tensor::zeros((2, 3, 4, 4), DType::F32, &DEV).unwrap();
    let ok = Tensor::ones(3, DType::F32, &DEV).unwrap();
    let short = Tensor::ones(2, DType::F32, &DEV).unwrap();
    let err = |r: allday_ops::Result<allday_ops::BatchNormOutput>| r.unwrap_err().to_string();
    assert!(err(batch_norm2d(&x, &short, &ok, NormStats::Batch, 1e-5, false)).contains("`weight`"));
    assert!(err(batch_norm2d(&x, &ok, &short, NormStats::Batch, 1e-5, false)).contains("`bias`"));
    let stats = NormStats::Running { mean: &ok, var: &short };
    assert!(err(batch_norm2d(&x, &ok, &ok, stats, 1e-5, false)).contains("`var`"));
    assert!(err(batch_norm2d(&x, &ok, &ok, NormStats::Batch, 0.0, false)).contains("`eps`"));
    let one = Tensor::zeros((1, 3, 1, 1), DType::F32, &DEV).unwrap();
    assert!(err(batch_norm2d(&one, &ok, &ok, NormStats::Batch, 1e-5, false)).contains("`x`"));
    let skip = Tensor::zeros((2, 3, 4, 3), DType::F32, &DEV).unwrap();
    assert!(err(batch_norm2d_add_relu(&x, &skip, &ok, &ok, NormStats::Batch, 1e-5)).contains("`residual`"));
}
