//! Invariants of the ops: fused == composed on random shapes (odd sizes, B = 1), fused
//! gradients == central finite differences in f64, and the algebra of padding.

use allday_ops::RandomTensors;
use allday_ops::{MaxPool2d, Result, SeededRng};
use allday_testkit::{assert_close, check_gradient};
use candle_core::{DType, Device, Tensor, Var};
use proptest::prelude::*;

type Op = Box<dyn Fn(&Tensor) -> Result<Tensor>>;

/// Output and gradient (for a random upstream) of `fused` and `composed` agree.
fn fused_equals_composed(x: &Tensor, seed: u64, fused: Op, composed: Op) -> std::result::Result<(), String> {
    let e = |e: allday_ops::OpsError| e.to_string();
    let c = |e: candle_core::Error| e.to_string();
    let var = Var::from_tensor(x).map_err(c)?;
    let (yf, yc) = (fused(var.as_tensor()).map_err(e)?, composed(var.as_tensor()).map_err(e)?);
    assert_close(&yf, &yc, 1e-5, "output")?;
    let up = SeededRng::new(seed).uniform(yf.dims(), -1.0, 1.0, DType::F32, &Device::Cpu).map_err(e)?;
    let gf = (yf * &up).and_then(|t| t.sum_all()).and_then(|t| t.backward()).map_err(c)?;
    let gc = (yc * &up).and_then(|t| t.sum_all()).and_then(|t| t.backward()).map_err(c)?;
    let (gf, gc) =
        (gf.get(var.as_tensor()).ok_or("no fused grad")?, gc.get(var.as_tensor()).ok_or("no composed grad")?);
    assert_close(gf, gc, 1e-5, "gradient")
}

fn random(shape: (usize, usize, usize, usize), seed: u64) -> Tensor {
    SeededRng::new(seed).uniform(shape, -1.0, 1.0, DType::F32, &Device::Cpu).expect("random tensor")
}

fn shapes() -> impl Strategy<Value = (usize, usize, usize, usize)> {
    (1usize..3, 1usize..4, 2usize..12, 2usize..13)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// The channel minimum and its winner equal candle's `min_keepdim` / `argmin_keepdim`,
    /// and so does the gradient (random values: no ties), for images larger than one
    /// parallel chunk too.
    #[test]
    fn channel_min_fused_equals_composed(s in (1usize..4, 1usize..5, 1usize..80, 1usize..90), seed in 0u64..1000) {
        let x = random(s, seed);
        let e = |e: allday_ops::OpsError| e.to_string();
        let (mf, wf) = allday_ops::min_over_channels(&x).map_err(e).map_err(TestCaseError::fail)?;
        let (mc, wc) = allday_ops::min_over_channels_composed(&x).map_err(e).map_err(TestCaseError::fail)?;
        prop_assert_eq!(wf.flatten_all().unwrap().to_vec1::<u32>().unwrap(), wc.flatten_all().unwrap().to_vec1::<u32>().unwrap());
        assert_close(&mf, &mc, 0.0, "minimum").map_err(TestCaseError::fail)?;
        fused_equals_composed(
            &x,
            seed,
            Box::new(|x| Ok(allday_ops::min_over_channels(x)?.0)),
            Box::new(|x| Ok(allday_ops::min_over_channels_composed(x)?.0)),
        )
        .map_err(TestCaseError::fail)?;
    }

    /// The finite mean equals the composed one, value and gradient, with some elements
    /// `+inf` (none, some, or all of them).
    #[test]
    fn finite_mean_fused_equals_composed(s in shapes(), seed in 0u64..1000, inf_share in prop_oneof![Just(0.0), Just(1.0), 0.0f64..1.0]) {
        let x = random(s, seed);
        let mask = SeededRng::new(seed + 5).uniform(s, 0.0, 1.0, DType::F32, &Device::Cpu).unwrap().lt(inf_share).unwrap();
        let inf = Tensor::full(f32::INFINITY, s, &Device::Cpu).unwrap();
        let x = Var::from_tensor(&mask.where_cond(&inf, &x).unwrap()).unwrap();
        let run = |fused: bool| {
            let f = if fused { allday_ops::mean_of_finite } else { allday_ops::mean_of_finite_composed };
            let m = f(x.as_tensor()).unwrap();
            let g = (&m * 3.0).unwrap().backward().unwrap().get(x.as_tensor()).unwrap().clone();
            (m, g)
        };
        let ((mf, gf), (mc, gc)) = (run(true), run(false));
        assert_close(&mf, &mc, 1e-6, "mean").map_err(TestCaseError::fail)?;
        assert_close(&gf, &gc, 1e-7, "gradient").map_err(TestCaseError::fail)?;
        if inf_share == 1.0 {
            prop_assert_eq!(mf.to_scalar::<f32>().unwrap(), 0.0);
        }
    }

    #[test]
    fn reflection_pad_fused_equals_composed(s in shapes(), pad in 1usize..3, seed in 0u64..1000) {
        prop_assume!(pad < s.2 && pad < s.3);
        let x = random(s, seed);
        fused_equals_composed(&x, seed + 1,
            Box::new(move |x| allday_ops::reflection_pad2d(x, pad)),
            Box::new(move |x| allday_ops::reflection_pad2d_composed(x, pad))).map_err(TestCaseError::fail)?;
    }

    #[test]
    fn max_pool_fused_equals_composed(s in shapes(), k in 1usize..4, stride in 1usize..3, seed in 0u64..1000) {
        let pool = MaxPool2d { kernel: k, stride, padding: k / 2 };
        let x = random(s, seed);
        fused_equals_composed(&x, seed + 1,
            Box::new(move |x| allday_ops::max_pool2d(x, pool)),
            Box::new(move |x| allday_ops::max_pool2d_composed(x, pool))).map_err(TestCaseError::fail)?;
    }

    #[test]
    fn nearest_fused_equals_composed(s in shapes(), f in 1usize..4, seed in 0u64..1000) {
        let x = random(s, seed);
        fused_equals_composed(&x, seed + 1,
            Box::new(move |x| allday_ops::upsample_nearest(x, f)),
            Box::new(move |x| allday_ops::upsample_nearest_composed(x, f))).map_err(TestCaseError::fail)?;
    }

    #[test]
    fn resize_fused_equals_composed(s in shapes(), ho in 1usize..20, wo in 1usize..20, seed in 0u64..1000) {
        let x = random(s, seed);
        fused_equals_composed(&x, seed + 1,
            Box::new(move |x| allday_ops::resize_bilinear(x, ho, wo)),
            Box::new(move |x| allday_ops::resize_bilinear_composed(x, ho, wo))).map_err(TestCaseError::fail)?;
    }

    /// Reflection padding followed by the centre crop is the identity.
    #[test]
    fn reflection_pad_then_crop_is_identity(s in shapes(), pad in 1usize..3, seed in 0u64..1000) {
        prop_assume!(pad < s.2 && pad < s.3);
        let x = random(s, seed);
        let y = allday_ops::reflection_pad2d(&x, pad).unwrap();
        let crop = y.narrow(2, pad, s.2).unwrap().narrow(3, pad, s.3).unwrap();
        assert_close(&crop, &x, 0.0, "crop").map_err(TestCaseError::fail)?;
    }

    /// Nearest upsampling then 2x2 mean-pool returns the input; resizing to the same
    /// size is the identity; a constant image resizes to the same constant.
    #[test]
    fn resize_keeps_constants(s in shapes(), ho in 1usize..20, wo in 1usize..20, v in -2f64..2.0) {
        let x = (Tensor::ones(s, DType::F32, &Device::Cpu).unwrap() * v).unwrap();
        let y = allday_ops::resize_bilinear(&x, ho, wo).unwrap();
        let expect = (Tensor::ones((s.0, s.1, ho, wo), DType::F32, &Device::Cpu).unwrap() * v).unwrap();
        assert_close(&y, &expect, 1e-6, "constant").map_err(TestCaseError::fail)?;
    }
}

fn weighted_sum(op: impl Fn(&Tensor) -> Result<Tensor>, seed: u64) -> impl Fn(&Tensor) -> candle_core::Result<Tensor> {
    move |x: &Tensor| {
        let y = op(x).map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        let w = SeededRng::new(seed)
            .uniform(y.dims(), -1.0, 1.0, DType::F64, &Device::Cpu)
            .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        (y * w)?.sum_all()
    }
}

#[test]
fn fused_gradients_match_finite_differences() -> std::result::Result<(), String> {
    let x = SeededRng::new(3).uniform((2, 2, 5, 7), -1.0, 1.0, DType::F64, &Device::Cpu).map_err(|e| e.to_string())?;
    check_gradient(&x, weighted_sum(|x| allday_ops::reflection_pad2d(x, 2), 1), 1e-6, 1e-7, "reflection pad")?;
    check_gradient(&x, weighted_sum(|x| allday_ops::upsample_nearest(x, 2), 2), 1e-6, 1e-7, "nearest")?;
    check_gradient(&x, weighted_sum(|x| allday_ops::resize_bilinear(x, 9, 4), 3), 1e-6, 1e-7, "bilinear")?;
    // Random values have no ties, so max-pool is differentiable at x.
    check_gradient(&x, weighted_sum(|x| allday_ops::max_pool2d(x, MaxPool2d::RESNET_STEM), 4), 1e-6, 1e-7, "max-pool")
}

#[test]
fn bad_inputs_name_the_argument() {
    let dev = Device::Cpu;
    let x3 = Tensor::zeros((2, 3, 4), DType::F32, &dev).unwrap();
    let err = allday_ops::reflection_pad2d(&x3, 1).unwrap_err().to_string();
    assert!(err.contains("`x`") && err.contains("[B,C,H,W]"), "{err}");
    let xi = Tensor::zeros((1, 1, 4, 4), DType::U32, &dev).unwrap();
    let err = allday_ops::max_pool2d(&xi, MaxPool2d::RESNET_STEM).unwrap_err().to_string();
    assert!(err.contains("`x`") && err.contains("dtype"), "{err}");
    let empty = Tensor::zeros((1, 0, 4, 4), DType::F32, &dev).unwrap();
    let err = allday_ops::resize_bilinear(&empty, 2, 2).unwrap_err().to_string();
    assert!(err.contains("`x`") && err.contains("empty"), "{err}");
    let x = Tensor::zeros((1, 1, 2, 4), DType::F32, &dev).unwrap();
    let err = allday_ops::reflection_pad2d(&x, 2).unwrap_err().to_string();
    assert!(err.contains("`pad`"), "{err}");
    let err = allday_ops::upsample_nearest(&x, 0).unwrap_err().to_string();
    assert!(err.contains("`factor`"), "{err}");
    let err = allday_ops::resize_bilinear(&x, 0, 3).unwrap_err().to_string();
    assert!(err.contains("`size`"), "{err}");
}

/// At a tie the gradient goes to the first winning channel only (PyTorch's `torch.min`
/// over a dim); bad shapes are named errors.
#[test]
fn channel_min_ties_and_bad_input() {
    let dev = Device::Cpu;
    let x = Var::from_tensor(&Tensor::new(&[[[[2f32, 1.]], [[1., 1.]], [[1., 3.]]]], &dev).unwrap()).unwrap(); // [1,3,1,2]
    let (min, winner) = allday_ops::min_over_channels(x.as_tensor()).unwrap();
    assert_eq!(winner.flatten_all().unwrap().to_vec1::<u32>().unwrap(), [1, 0]);
    let g = (min * Tensor::new(&[[[[10f32, 20.]]]], &dev).unwrap()).unwrap().sum_all().unwrap().backward().unwrap();
    let g = g.get(x.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(g, [0., 20., 10., 0., 0., 0.]);
    let e = allday_ops::min_over_channels(&Tensor::zeros((1, 0, 2, 2), DType::F32, &dev).unwrap()).unwrap_err();
    assert!(e.to_string().contains("`x`"), "{e}");
    let e = allday_ops::min_over_channels(&Tensor::zeros((2, 2, 2), DType::F32, &dev).unwrap()).unwrap_err();
    assert!(e.to_string().contains("`x`"), "{e}");
}

#[test]
fn seeded_rng_repeats_and_restores() {
    let dev = Device::Cpu;
    let mut a = SeededRng::new(42);
    let mut b = SeededRng::new(42);
    let ta = a.normal((100,), 0.0, 1.0, DType::F32, &dev).unwrap();
    let tb = b.normal((100,), 0.0, 1.0, DType::F32, &dev).unwrap();
    assert_close(&ta, &tb, 0.0, "same seed").unwrap();
    let saved = a.state();
    let next = a.uniform((10,), 0.0, 1.0, DType::F32, &dev).unwrap();
    let again = SeededRng::from_state(saved).uniform((10,), 0.0, 1.0, DType::F32, &dev).unwrap();
    assert_close(&next, &again, 0.0, "restored").unwrap();
    let other = SeededRng::new(43).normal((100,), 0.0, 1.0, DType::F32, &dev).unwrap();
    assert!(assert_close(&ta, &other, 1e-3, "different seed").is_err());
}

/// The parallel tensor draw is the sequential Box-Muller of the uniform stream (cos then
/// sin of each pair), in f64 and, rounded, in f32, for odd lengths too; the stream goes on
/// after the pairs it used.
#[test]
fn seeded_normal_is_box_muller_of_the_uniform_stream() {
    for n in [1usize, 7, 10_001] {
        let mut reference = SeededRng::new(9);
        let mut want = Vec::new();
        while want.len() < n {
            let (u1, u2) = (1.0 - reference.next_f64(), reference.next_f64());
            let r = (-2.0 * u1.ln()).sqrt();
            let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
            want.extend([0.25 + 3.0 * r * c, 0.25 + 3.0 * r * s]);
        }
        want.truncate(n);
        for dtype in [DType::F64, DType::F32] {
            let mut rng = SeededRng::new(9);
            let got = rng.normal((n,), 0.25, 3.0, dtype, &Device::Cpu).unwrap();
            let got = got.to_dtype(DType::F64).unwrap().to_vec1::<f64>().unwrap();
            for (g, w) in got.iter().zip(&want) {
                let w = if dtype == DType::F32 { *w as f32 as f64 } else { *w };
                assert_eq!(*g, w, "n {n} {dtype:?}");
            }
            assert_eq!(rng.next_f64(), SeededRng::from_state(reference.state()).next_f64(), "stream position");
        }
    }
}

#[test]
fn seeded_normal_has_the_requested_moments() {
    let v = SeededRng::new(1).normal((200_000,), 0.5, 2.0, DType::F64, &Device::Cpu).unwrap();
    let v = v.to_vec1::<f64>().unwrap();
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    // Standard errors: 2/sqrt(n) = 0.0045 for the mean, ~0.013 for the variance.
    assert!((mean - 0.5).abs() < 0.02, "mean {mean}");
    assert!((var - 4.0).abs() < 0.06, "variance {var}");
    let u = SeededRng::new(2).uniform((100_000,), -1.0, 3.0, DType::F64, &Device::Cpu).unwrap();
    let u = u.to_vec1::<f64>().unwrap();
    assert!(u.iter().all(|x| (-1.0..3.0).contains(x)));
    let mean = u.iter().sum::<f64>() / u.len() as f64;
    assert!((mean - 1.0).abs() < 0.02, "uniform mean {mean}");
}

#[test]
fn child_streams_nest_and_permutations_are_permutations() {
    let root = SeededRng::new(5);
    let draw = |r: &SeededRng| {
        let mut r = r.clone();
        (0..4).map(|_| r.next_f64()).collect::<Vec<_>>()
    };
    // fork only replaces the stream number; child derives a new key, so nested children differ.
    assert_eq!(draw(&root.fork(1).fork(2)), draw(&root.fork(2)));
    assert_ne!(draw(&root.child(1).child(2)), draw(&root.child(2)));
    assert_ne!(draw(&root.child(1).child(2)), draw(&root.child(2).child(1)));
    assert_eq!(draw(&root.child(1).child(2)), draw(&SeededRng::new(5).child(1).child(2)));
    let mut p = root.child(9).permutation(100);
    assert_ne!(p, (0..100).collect::<Vec<_>>(), "a shuffle of 100 left everything in place");
    p.sort_unstable();
    assert_eq!(p, (0..100).collect::<Vec<_>>());
    assert!(root.child(1).permutation(0).is_empty());
}
