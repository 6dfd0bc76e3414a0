//! Depth metrics against the PyTorch/numpy reference and the protocol's invariants.

use allday_eval::{
    DepthErrors, DepthMap, EvalConfig, EvalError, depth_errors, evaluate_image, markdown_table, median,
    try_depth_errors,
};
use allday_testkit::{fixture, fixture_dir, values};
use proptest::prelude::*;

fn dir() -> std::path::PathBuf {
    fixture_dir(env!("CARGO_MANIFEST_DIR"))
}

fn expected(key: &str) -> f64 {
    let text = std::fs::read_to_string(dir().join("errors_expected.json")).unwrap();
    let at = text.find(&format!("\"{key}\":")).unwrap_or_else(|| panic!("{key} missing"));
    let rest = &text[at + key.len() + 3..];
    let end = rest.find([',', '\n', '}']).unwrap();
    rest[..end].trim().parse().unwrap()
}

#[test]
fn depth_errors_match_the_reference() {
    let gt: Vec<f32> = values(&fixture(dir(), "errors_gt").unwrap()).unwrap().iter().map(|&v| v as f32).collect();
    let pred: Vec<f32> = values(&fixture(dir(), "errors_pred").unwrap()).unwrap().iter().map(|&v| v as f32).collect();
    let e = depth_errors(&gt, &pred);
    for (name, got) in [
        ("abs_rel", e.abs_rel),
        ("sq_rel", e.sq_rel),
        ("rmse", e.rmse),
        ("rmse_log", e.rmse_log),
        ("a1", e.a1),
        ("a2", e.a2),
        ("a3", e.a3),
    ] {
        let want = expected(name);
        assert!((got - want).abs() <= 1e-5 + 1e-5 * want.abs(), "{name}: {got} vs {want}");
    }
}

#[test]
fn bad_metric_input_is_nan_or_a_named_error() {
    assert!(depth_errors(&[], &[]).abs_rel.is_nan());
    assert!(depth_errors(&[1.0, 2.0], &[1.0]).to_array().iter().all(|v| v.is_nan()));
    let e = try_depth_errors(&[1.0, 2.0], &[1.0]).unwrap_err().to_string();
    assert!(e.contains("`pred`"), "{e}");
    let e = try_depth_errors(&[1.0, f32::NAN], &[1.0, 1.0]).unwrap_err().to_string();
    assert!(e.contains("`gt`") && e.contains("index 1"), "{e}");
}

fn map(data: &[f32], w: usize, h: usize) -> DepthMap<'_> {
    DepthMap::new(data, w, h, "map").unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Median-scaled errors do not change when the prediction is multiplied by any
    /// positive constant.
    #[test]
    fn median_scaling_removes_scale(gt in proptest::collection::vec(0.5f32..45.0, 24), noise in proptest::collection::vec(0.7f32..1.4, 24), k in 0.01f32..100.0) {
        let pred: Vec<f32> = gt.iter().zip(&noise).map(|(g, n)| g * n).collect();
        let scaled: Vec<f32> = pred.iter().map(|p| p * k).collect();
        let cfg = EvalConfig { pred_cap: 1e6, ..EvalConfig::default() };
        let a = evaluate_image(map(&gt, 6, 4), map(&pred, 6, 4), &cfg).unwrap();
        let b = evaluate_image(map(&gt, 6, 4), map(&scaled, 6, 4), &cfg).unwrap();
        for (x, y) in a.errors.to_array().iter().zip(b.errors.to_array()) {
            prop_assert!((x - y).abs() < 1e-4 * (1.0 + x.abs()), "{x} vs {y}");
        }
    }

    /// A perfect prediction (up to scale) gives zero error and a1 = 1.
    #[test]
    fn perfect_prediction_is_zero_error(gt in proptest::collection::vec(0.5f32..45.0, 12), k in 0.1f32..10.0) {
        let pred: Vec<f32> = gt.iter().map(|g| g * k).collect();
        let e = evaluate_image(map(&gt, 4, 3), map(&pred, 4, 3), &EvalConfig::default()).unwrap().errors;
        prop_assert!(e.abs_rel < 1e-6 && e.sq_rel < 1e-5 && e.rmse < 1e-4 && e.rmse_log < 1e-6);
        prop_assert!(e.a1 == 1.0 && e.a2 == 1.0 && e.a3 == 1.0);
    }

    /// numpy's median: middle value, or the mean of the two middle values.
    #[test]
    fn median_is_numpys(mut v in proptest::collection::vec(-100.0f64..100.0, 1..40)) {
        let mut sorted = v.clone();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let want = if n % 2 == 1 { sorted[n / 2] } else { 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]) };
        prop_assert_eq!(median(&mut v), Some(want));
    }
}

#[test]
fn range_and_cap_are_applied() {
    // gt 40 m and 60 m: only 40 m is valid at tau = 50; at tau = 30 neither 40 nor 60.
    let gt = [10.0f32, 40.0, 60.0, 20.0];
    let pred = [10.0f32, 200.0, 60.0, 20.0];
    let e = evaluate_image(map(&gt, 2, 2), map(&pred, 2, 2), &EvalConfig::default()).unwrap();
    assert_eq!(e.valid_pixels, 3);
    // median(gt) = 20, median(pred) = 20 -> scale 1; 200 m is capped to 100 m.
    assert!((e.scale - 1.0).abs() < 1e-12);
    assert!((e.errors.abs_rel - (60.0 / 40.0) / 3.0).abs() < 1e-6, "{:?}", e.errors);
    let t3 = evaluate_image(map(&gt, 2, 2), map(&pred, 2, 2), &EvalConfig::capped_at_range(50.0)).unwrap();
    assert!((t3.errors.abs_rel - (10.0 / 40.0) / 3.0).abs() < 1e-6, "{:?}", t3.errors);
    let t2 = evaluate_image(map(&gt, 2, 2), map(&pred, 2, 2), &EvalConfig::up_to(30.0)).unwrap();
    assert_eq!(t2.valid_pixels, 2);
}

#[test]
fn prediction_is_upsampled_to_the_ground_truth() {
    let gt = vec![5.0f32; 8 * 6];
    let pred = vec![1.0f32; 4 * 3];
    let e = evaluate_image(map(&gt, 8, 6), map(&pred, 4, 3), &EvalConfig::default()).unwrap();
    assert_eq!(e.valid_pixels, 48);
    assert!((e.scale - 5.0).abs() < 1e-9 && e.errors.rmse < 1e-5);
}

#[test]
fn bad_protocol_input_names_the_argument() {
    let gt = [f32::NAN, 1.0];
    let e = evaluate_image(map(&gt, 2, 1), map(&[1.0, 1.0], 2, 1), &EvalConfig::default()).unwrap_err().to_string();
    assert!(e.contains("`gt`") && e.contains("NaN"), "{e}");
    let e = evaluate_image(map(&[1.0, 1.0], 2, 1), map(&[f32::NAN, 1.0], 2, 1), &EvalConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("`pred`"), "{e}");
    let e = DepthMap::new(&[1.0, 2.0, 3.0], 2, 2, "gt").unwrap_err().to_string();
    assert!(e.contains("`gt`"), "{e}");
    let none = evaluate_image(map(&[0.0, 0.0], 2, 1), map(&[1.0, 1.0], 2, 1), &EvalConfig::default()).unwrap_err();
    assert!(matches!(none, EvalError::NoValidPixels { .. }));
    let bad = EvalConfig { max_depth: -1.0, ..Default::default() };
    assert!(
        evaluate_image(map(&[1.0, 1.0], 2, 1), map(&[1.0, 1.0], 2, 1), &bad)
            .unwrap_err()
            .to_string()
            .contains("`config`")
    );
}

#[test]
fn mean_and_table() {
    let a = DepthErrors { abs_rel: 0.1, sq_rel: 1.0, rmse: 4.0, rmse_log: 0.2, a1: 0.8, a2: 0.9, a3: 1.0 };
    let b = DepthErrors { abs_rel: 0.3, sq_rel: 3.0, rmse: 6.0, rmse_log: 0.4, a1: 0.6, a2: 0.7, a3: 0.8 };
    let m = DepthErrors::mean(&[a, b]).unwrap();
    assert!((m.abs_rel - 0.2).abs() < 1e-12 && (m.rmse - 5.0).abs() < 1e-12 && (m.a1 - 0.7).abs() < 1e-12);
    assert!(DepthErrors::mean(&[]).is_none());
    let t = markdown_table(&[("Monodepth2", a), ("ours", m)]);
    let lines: Vec<&str> = t.lines().collect();
    assert_eq!(lines.len(), 4);
    assert!(lines[0].starts_with("| Method | Abs Rel | Sq Rel | RMSE | RMSE log |"));
    assert_eq!(lines[2], "| Monodepth2 | 0.100 | 1.000 | 4.000 | 0.200 | 0.800 | 0.900 | 1.000 |");
}
