//! With the input gradient's patch gradient forced pixel-major (the layout the deep layers
//! use) and the direct kernel off, the fast convolution's gradients still equal candle's
//! own over random shapes, on both schedules: many one-row tiles in parallel, and few
//! tiles with each tile's channels split across threads. The choices are this test's own
//! [`KernelPolicy`] scope.

use allday_ops::RandomTensors;
use allday_ops::{ConvTiling, KernelPolicy, PatchGradLayout, Preference, SeededRng, conv2d, conv2d_composed};
use candle_core::{DType, Device, Var};
use proptest::prelude::*;

mod common;

const DEV: Device = Device::Cpu;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]

    #[test]
    fn pixel_major_patch_gradient_equals_composed(seed in 0u64..1000, b in prop::sample::select(vec![1usize, 3]),
                                                  cin in 1usize..7, cout in 1usize..12, h in 3usize..12, w in 3usize..20,
                                                  k in prop::sample::select(vec![1usize, 3, 5, 7]), stride in 1usize..3,
                                                  reflect in proptest::bool::ANY, one_row_tiles in proptest::bool::ANY) {
        let conv_tiling = if one_row_tiles { ConvTiling { elems: 1, min_pixels: 1 } } else { ConvTiling::default() };
        let policy = KernelPolicy {
            direct_conv: Preference::Never,
            patch_grad_layout: PatchGradLayout::PixelMajor,
            conv_tiling,
            ..KernelPolicy::default()
        };
        policy.scope(|| -> Result<(), TestCaseError> {
        let Some(spec) = common::same_padded_spec(h, w, k, stride, reflect) else {
            return Err(TestCaseError::reject("candle's convolution cannot run this shape"));
        };
        let mut rng = SeededRng::new(seed);
        let x = Var::from_tensor(&rng.uniform((b, cin, h, w), -1.0, 1.0, DType::F32, &DEV).unwrap()).unwrap();
        let wt = Var::from_tensor(&rng.uniform((cout, cin, k, k), -0.5, 0.5, DType::F32, &DEV).unwrap()).unwrap();
        let yf = conv2d(x.as_tensor(), wt.as_tensor(), None, spec).unwrap();
        let yc = conv2d_composed(x.as_tensor(), wt.as_tensor(), None, spec).unwrap();
        let up = rng.uniform(yf.dims(), -1.0, 1.0, DType::F32, &DEV).unwrap();
        common::assert_same_gradients(&yf, &yc, &up, &[("x", &x), ("weight", &wt)], "pixel-major")
            .map_err(TestCaseError::fail)
        })?;
    }
}
