//! The fused convolution + batch norm (+ ReLU) equals candle's convolution then the
//! composed batch norm — output, batch statistics, and the gradients of input, conv
//! weight, and batch norm's weight and bias — over random shapes (kernels 1/3/7, strides 1
//! and 2, batch 1 and 3, odd sizes, train and eval statistics), through candle's backward
//! and through `allday_ops::backward`, at small shapes and at shapes wide enough for the
//! direct kernel; bad arguments are named errors.

mod common;

use allday_ops::RandomTensors;
use allday_ops::{
    ConvSpec, KernelPolicy, NormStats, OpsError, Preference, SeededRng, backward, conv2d_batch_norm,
    conv2d_batch_norm_composed,
};
use allday_testkit::assert_close;
use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor, Var};
use proptest::prelude::*;

const DEV: Device = Device::Cpu;

struct Case {
    x: Var,
    w: Var,
    gamma: Var,
    beta: Var,
    mean: Tensor,
    var: Tensor,
}

impl Case {
    fn new(seed: u64, [b, cin, h, w]: [usize; 4], cout: usize, k: usize) -> Case {
        let mut rng = SeededRng::new(seed);
        let var = |t: Tensor| Var::from_tensor(&t).unwrap();
        let x = var(rng.uniform((b, cin, h, w), -1.0, 1.0, DType::F32, &DEV).unwrap());
        let w = var(rng.normal((cout, cin, k, k), 0.0, (2.0 / (cin * k * k) as f64).sqrt(), DType::F32, &DEV).unwrap());
        let gamma = var(rng.uniform(cout, 0.5, 1.5, DType::F32, &DEV).unwrap());
        let beta = var(rng.uniform(cout, -0.5, 0.5, DType::F32, &DEV).unwrap());
        let mean = rng.uniform(cout, -0.3, 0.3, DType::F32, &DEV).unwrap();
        let var = rng.uniform(cout, 0.5, 2.0, DType::F32, &DEV).unwrap();
        Case { x, w, gamma, beta, mean, var }
    }

    fn stats(&self, train: bool) -> NormStats<'_> {
        if train { NormStats::Batch } else { NormStats::Running { mean: &self.mean, var: &self.var } }
    }

    /// The fused op against the composed one: outputs, statistics and gradients.
    fn check(&self, spec: ConvSpec, train: bool, relu: bool, ours: bool, seed: u64) -> Result<(), String> {
        let (x, w, g, b) = (self.x.as_tensor(), self.w.as_tensor(), self.gamma.as_tensor(), self.beta.as_tensor());
        let f = conv2d_batch_norm(x, w, spec, g, b, self.stats(train), 1e-5, relu).map_err(|e| e.to_string())?;
        let r =
            conv2d_batch_norm_composed(x, w, spec, g, b, self.stats(train), 1e-5, relu).map_err(|e| e.to_string())?;
        assert_close(&f.y, &r.y, 1e-4, "y").map_err(|e| e.to_string())?;
        if f.batch_stats.is_some() != train {
            return Err(format!("batch statistics returned: {}, train: {train}", f.batch_stats.is_some()));
        }
        if let (Some((fm, fv)), Some((rm, rv))) = (&f.batch_stats, &r.batch_stats) {
            assert_close(fm, rm, 1e-5, "batch mean").map_err(|e| e.to_string())?;
            assert_close(fv, rv, 1e-4, "batch var").map_err(|e| e.to_string())?;
        }
        let up = SeededRng::new(seed + 1).uniform(f.y.dims(), -1.0, 1.0, DType::F32, &DEV).unwrap();
        let grads = |y: &Tensor| -> Result<GradStore, String> {
            let loss = (y * &up).and_then(|t| t.sum_all()).map_err(|e| e.to_string())?;
            if ours { backward(&loss).map_err(|e| e.to_string()) } else { loss.backward().map_err(|e| e.to_string()) }
        };
        let (gf, gr) = (grads(&f.y)?, grads(&r.y)?);
        for (name, v) in [("x", &self.x), ("weight", &self.w), ("bn weight", &self.gamma), ("bn bias", &self.beta)] {
            let a = gf.get(v.as_tensor()).ok_or(format!("{name}: no fused gradient"))?;
            let e = gr.get(v.as_tensor()).ok_or(format!("{name}: no composed gradient"))?;
            assert_close(a, e, 1e-4, name).map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]

    #[test]
    fn fused_equals_composed(seed in 0u64..1000, b in prop::sample::select(vec![1usize, 3]), cin in 1usize..5,
                             cout in 1usize..6, h in 4usize..12, w in 4usize..13,
                             k in prop::sample::select(vec![1usize, 3, 7]), stride in 1usize..3,
                             train in proptest::bool::ANY, relu in proptest::bool::ANY, ours in proptest::bool::ANY) {
        let spec = common::same_padded_spec(h, w, k, stride, false);
        prop_assume!(spec.is_some());
        let case = Case::new(seed, [b, cin, h, w], cout, k);
        case.check(spec.unwrap(), train, relu, ours, seed).map_err(TestCaseError::fail)?;
    }
}

/// ResNet's stem and a first-layer 3x3 at widths where the direct kernel runs (forced on,
/// and off, so that both convolution paths sit under the fused op).
#[test]
fn fused_equals_composed_at_direct_kernel_widths() {
    for direct in [Preference::Always, Preference::Never] {
        let policy = KernelPolicy { direct_conv: direct, ..KernelPolicy::default() };
        let stem = Case::new(5, [2, 3, 22, 132], 8, 7);
        let l1 = Case::new(6, [1, 8, 10, 96], 8, 3);
        let results = policy.scope(|| {
            [
                stem.check(ConvSpec::zeros(2, 3), true, true, true, 5),
                l1.check(ConvSpec::zeros(1, 1), true, true, false, 6),
                l1.check(ConvSpec::zeros(1, 1), false, false, true, 7),
            ]
        });
        for r in results {
            r.unwrap_or_else(|e| panic!("direct {direct:?}: {e}"));
        }
    }
}

#[test]
fn bad_arguments_are_named() {
    let case = Case::new(1, [1, 2, 6, 6], 3, 3);
    let (x, w, g, b) = (case.x.as_tensor(), case.w.as_tensor(), case.gamma.as_tensor(), case.beta.as_tensor());
    let short = Tensor::zeros(2, DType::F32, &DEV).unwrap();
    let spec = ConvSpec::zeros(1, 1);
    let arg = |r: Result<_, OpsError>| match r {
        Err(OpsError::Shape { arg, .. }) | Err(OpsError::Invalid { arg, .. }) => arg,
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("accepted a bad argument"),
    };
    assert_eq!(arg(conv2d_batch_norm(x, w, spec, &short, b, NormStats::Batch, 1e-5, true)), "bn_weight");
    assert_eq!(arg(conv2d_batch_norm(x, w, spec, g, &short, NormStats::Batch, 1e-5, true)), "bn_bias");
    assert_eq!(arg(conv2d_batch_norm(x, &short, spec, g, b, NormStats::Batch, 1e-5, true)), "weight");
    assert_eq!(arg(conv2d_batch_norm(x, w, spec, g, b, NormStats::Batch, 0.0, true)), "eps");
}
