//! The lighting model: identity at zero, bounds, gradients, errors.

use allday_lighting::{LightingModel, LightingParams, apply, apply_scale, lighting_from_raw};
use allday_ops::RandomTensors;
use allday_ops::SeededRng;
use allday_testkit::{assert_close, check_gradient, values};
use candle_core::{DType, Device, Tensor};
use proptest::prelude::*;

const DEV: Device = Device::Cpu;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// Zero raw output is exactly the identity, for both models.
    #[test]
    fn zero_raw_is_identity(b in 1usize..3, h in 1usize..7, w in 1usize..7, seed in 0u64..500) {
        let img = SeededRng::new(seed).uniform((b, 3, h, w), 0.0, 1.0, DType::F32, &DEV).unwrap();
        for model in [LightingModel::Affine, LightingModel::ScaleOnly] {
            let raw = Tensor::zeros((b, model.channels(), h, w), DType::F32, &DEV).unwrap();
            let out = lighting_from_raw(&raw, model, LightingParams::default()).unwrap().apply(&img).unwrap();
            assert_close(&out, &img, 0.0, "identity").map_err(TestCaseError::fail)?;
        }
    }

    /// C stays in [1/c_max, c_max] and positive, B in [-b_max, b_max], for any raw value.
    #[test]
    fn parametrisation_is_bounded(seed in 0u64..500, scale in 0.1..100.0f64, cmax in 1.5..8.0f64, bmax in 0.1..2.0f64) {
        let raw = SeededRng::new(seed).normal((1, 2, 4, 5), 0.0, scale, DType::F32, &DEV).unwrap();
        let p = LightingParams { max_contrast: cmax, max_brightness: bmax };
        let ch = lighting_from_raw(&raw, LightingModel::Affine, p).unwrap();
        let c = values(&ch.contrast).unwrap();
        prop_assert!(c.iter().all(|&v| v > 0.0 && v >= 1.0 / cmax - 1e-5 && v <= cmax + 1e-5));
        let bb = values(ch.brightness.as_ref().unwrap()).unwrap();
        prop_assert!(bb.iter().all(|&v| v.abs() <= bmax + 1e-6));
    }
}

#[test]
fn transform_is_c_times_i_plus_b() {
    let img = Tensor::new(&[[[[0.2f32, 0.4]], [[0.6, 0.8]]]], &DEV).unwrap(); // [1,2,1,2]
    let c = Tensor::new(&[[[[2.0f32, 0.5]]]], &DEV).unwrap();
    let b = Tensor::new(&[[[[0.1f32, -0.1]]]], &DEV).unwrap();
    let out = values(&apply(&c, &b, &img).unwrap()).unwrap();
    let expect = [0.5, 0.1, 1.3, 0.3];
    assert!(out.iter().zip(expect).all(|(a, e)| (a - e).abs() < 1e-6), "{out:?}");
    let out = values(&apply_scale(&c, &img).unwrap()).unwrap();
    assert!(out.iter().zip([0.4, 0.2, 1.2, 0.4]).all(|(a, e)| (a - e).abs() < 1e-6), "{out:?}");
}

#[test]
fn gradients_match_finite_differences() {
    let mut rng = SeededRng::new(1);
    let img = rng.uniform((1, 3, 3, 4), 0.0, 1.0, DType::F64, &DEV).unwrap();
    let raw = rng.normal((1, 2, 3, 4), 0.0, 1.0, DType::F64, &DEV).unwrap();
    let up = rng.uniform((1, 3, 3, 4), -1.0, 1.0, DType::F64, &DEV).unwrap();
    let e = |e: allday_lighting::LightingError| candle_core::Error::Msg(e.to_string());
    check_gradient(
        &raw,
        |r| {
            lighting_from_raw(r, LightingModel::Affine, LightingParams::default())
                .map_err(e)?
                .apply(&img)
                .map_err(e)?
                .mul(&up)?
                .sum_all()
        },
        1e-6,
        1e-6,
        "raw",
    )
    .unwrap();
}

#[test]
fn bad_inputs_name_the_argument() {
    let img = Tensor::zeros((2, 3, 4, 5), DType::F32, &DEV).unwrap();
    let raw1 = Tensor::zeros((2, 1, 4, 5), DType::F32, &DEV).unwrap();
    let e = lighting_from_raw(&raw1, LightingModel::Affine, LightingParams::default()).unwrap_err().to_string();
    assert!(e.contains("`raw`") && e.contains("Affine"), "{e}");
    let e = apply(&raw1, &Tensor::zeros((2, 1, 4, 4), DType::F32, &DEV).unwrap(), &img).unwrap_err().to_string();
    assert!(e.contains("`brightness`"), "{e}");
    let e = apply_scale(&Tensor::zeros((2, 3, 4, 5), DType::F32, &DEV).unwrap(), &img).unwrap_err().to_string();
    assert!(e.contains("`contrast`"), "{e}");
    let p = LightingParams { max_contrast: 0.5, ..Default::default() };
    let e = lighting_from_raw(&raw1, LightingModel::ScaleOnly, p).unwrap_err().to_string();
    assert!(e.contains("`max_contrast`"), "{e}");
}
