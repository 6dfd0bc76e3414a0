//! The fused ELU equals candle's (output and gradient) and its gradient matches finite
//! differences in f64.

use allday_ops::RandomTensors;
use allday_ops::{SeededRng, elu, elu_composed};
use allday_testkit::{assert_close, check_gradient};
use candle_core::{DType, Device, Var};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20))]

    #[test]
    fn fused_equals_composed(seed in 0u64..1000, n in 1usize..40_000, alpha in prop::sample::select(vec![1.0f64, 0.5])) {
        let x = Var::from_tensor(&SeededRng::new(seed).uniform((n,), -3.0, 3.0, DType::F32, &Device::Cpu).unwrap()).unwrap();
        let (yf, yc) = (elu(x.as_tensor(), alpha).unwrap(), elu_composed(x.as_tensor(), alpha).unwrap());
        assert_close(&yf, &yc, 1e-6, "y").map_err(TestCaseError::fail)?;
        let up = SeededRng::new(seed + 1).uniform((n,), -1.0, 1.0, DType::F32, &Device::Cpu).unwrap();
        let gf = (&yf * &up).unwrap().sum_all().unwrap().backward().unwrap();
        let gc = (&yc * &up).unwrap().sum_all().unwrap().backward().unwrap();
        assert_close(gf.get(x.as_tensor()).unwrap(), gc.get(x.as_tensor()).unwrap(), 1e-5, "dx").map_err(TestCaseError::fail)?;
    }
}

#[test]
fn gradient_matches_finite_differences() {
    let x = SeededRng::new(2).uniform((2, 3, 4, 5), -2.0, 2.0, DType::F64, &Device::Cpu).unwrap();
    let up = SeededRng::new(3).uniform((2, 3, 4, 5), -1.0, 1.0, DType::F64, &Device::Cpu).unwrap();
    let e = |e: allday_ops::OpsError| candle_core::Error::Msg(e.to_string());
    check_gradient(&x, move |x| elu(x, 1.0).map_err(e)?.mul(&up)?.sum_all(), 1e-6, 1e-6, "x").unwrap();
}

#[test]
fn bad_alpha_is_named() {
    let x = candle_core::Tensor::zeros(3, DType::F32, &Device::Cpu).unwrap();
    assert!(elu(&x, f64::NAN).unwrap_err().to_string().contains("`alpha`"));
}
