//! With the direct kernel forced onto every stride-1 (and stride-2 forward) f32
//! convolution, the fast convolution still equals candle's own: outputs, ELU outputs and
//! the gradients of input, weight and bias over random shapes whose rows span partial and
//! whole vectors, with the AVX-512 tiles and with the AVX2 ones (on a CPU that lacks the
//! set asked for, the convolution takes im2col + GEMM and must equal candle's all the
//! same). The choice is this test's own [`KernelPolicy`] scope: other tests running at
//! the same time keep theirs.

use allday_ops::RandomTensors;
use allday_ops::{
    DirectIsa, KernelPolicy, Preference, SeededRng, conv2d, conv2d_composed, conv2d_elu, conv2d_elu_composed,
};
use allday_testkit::assert_close;
use candle_core::{DType, Device, Tensor, Var};
use proptest::prelude::*;

mod common;

const DEV: Device = Device::Cpu;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn direct_equals_composed(seed in 0u64..1000, b in prop::sample::select(vec![1usize, 3]), cin in 1usize..7,
                              cout in 1usize..12, h in 5usize..12, w in 5usize..40,
                              k in prop::sample::select(vec![1usize, 3, 5, 7]), stride in 1usize..3,
                              reflect in proptest::bool::ANY, with_bias in proptest::bool::ANY, elu in proptest::bool::ANY,
                              avx2 in proptest::bool::ANY) {
        let isa = if avx2 { DirectIsa::Avx2 } else { DirectIsa::Avx512 };
        let policy = KernelPolicy { direct_conv: Preference::Always, direct_isa: isa, ..KernelPolicy::default() };
        policy.scope(|| -> Result<(), TestCaseError> {
        let Some(spec) = common::same_padded_spec(h, w, k, stride, reflect) else {
            return Err(TestCaseError::reject("candle's convolution cannot run this shape"));
        };
        let mut rng = SeededRng::new(seed);
        let x = Var::from_tensor(&rng.uniform((b, cin, h, w), -1.0, 1.0, DType::F32, &DEV).unwrap()).unwrap();
        let wt = Var::from_tensor(&rng.uniform((cout, cin, k, k), -0.5, 0.5, DType::F32, &DEV).unwrap()).unwrap();
        let bias = Var::from_tensor(&rng.uniform(cout, -0.5, 0.5, DType::F32, &DEV).unwrap()).unwrap();
        let bias_arg = with_bias.then(|| bias.as_tensor());
        let run = |fast: bool| -> Tensor {
            match (fast, elu) {
                (true, false) => conv2d(x.as_tensor(), wt.as_tensor(), bias_arg, spec).unwrap(),
                (false, false) => conv2d_composed(x.as_tensor(), wt.as_tensor(), bias_arg, spec).unwrap(),
                (true, true) => conv2d_elu(x.as_tensor(), wt.as_tensor(), bias_arg, spec, 1.0).unwrap(),
                (false, true) => conv2d_elu_composed(x.as_tensor(), wt.as_tensor(), bias_arg, spec, 1.0).unwrap(),
            }
        };
        let (yf, yc) = (run(true), run(false));
        assert_close(&yf, &yc, 1e-4, "output").map_err(TestCaseError::fail)?;
        let up = rng.uniform(yf.dims(), -1.0, 1.0, DType::F32, &DEV).unwrap();
        let mut vars = vec![("x", &x), ("weight", &wt)];
        if with_bias {
            vars.push(("bias", &bias));
        }
        common::assert_same_gradients(&yf, &yc, &up, &vars, "direct").map_err(TestCaseError::fail)
        })?;
    }
}
