//! The ops against PyTorch reference values: outputs and input gradients of
//! `loss = sum(out * upstream)`, fused and composed paths, within 1e-5 (rel + abs).

use allday_ops::{MaxPool2d, Result};
use allday_testkit::{assert_close, fixture, fixture_dir};
use candle_core::{Tensor, Var};

const TOL: f64 = 1e-5;

fn dir() -> std::path::PathBuf {
    fixture_dir(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `op` on the fixture input, compares output and gradient with `<case>_out/_grad`.
fn check(case: &str, op: impl Fn(&Tensor) -> Result<Tensor>) -> std::result::Result<(), String> {
    let x = Var::from_tensor(&fixture(dir(), "nnops_input")?).map_err(|e| e.to_string())?;
    let up = fixture(dir(), &format!("nnops_{case}_upstream"))?;
    let out = op(x.as_tensor()).map_err(|e| e.to_string())?;
    assert_close(&out, &fixture(dir(), &format!("nnops_{case}_out"))?, TOL, &format!("{case} out"))?;
    let loss = (out * up).and_then(|t| t.sum_all()).map_err(|e| e.to_string())?;
    let grads = loss.backward().map_err(|e| e.to_string())?;
    let g = grads.get(x.as_tensor()).ok_or("no gradient")?;
    assert_close(g, &fixture(dir(), &format!("nnops_{case}_grad"))?, TOL, &format!("{case} grad"))
}

#[test]
fn reflection_pad_matches_pytorch() -> std::result::Result<(), String> {
    check("reflect_pad", |x| allday_ops::reflection_pad2d(x, 1))?;
    check("reflect_pad", |x| allday_ops::reflection_pad2d_composed(x, 1))
}

#[test]
fn max_pool_matches_pytorch() -> std::result::Result<(), String> {
    check("maxpool", |x| allday_ops::max_pool2d(x, MaxPool2d::RESNET_STEM))?;
    check("maxpool", |x| allday_ops::max_pool2d_composed(x, MaxPool2d::RESNET_STEM))
}

#[test]
fn nearest_upsampling_matches_pytorch() -> std::result::Result<(), String> {
    check("upsample_nearest", |x| allday_ops::upsample_nearest(x, 2))?;
    check("upsample_nearest", |x| allday_ops::upsample_nearest_composed(x, 2))
}

#[test]
fn bilinear_upsampling_matches_pytorch() -> std::result::Result<(), String> {
    check("resize_bilinear", |x| allday_ops::resize_bilinear(x, 20, 31))?;
    check("resize_bilinear", |x| allday_ops::resize_bilinear_composed(x, 20, 31))
}

#[test]
fn bilinear_downsampling_matches_pytorch() -> std::result::Result<(), String> {
    check("downsample_bilinear", |x| allday_ops::resize_bilinear(x, 4, 7))?;
    check("downsample_bilinear", |x| allday_ops::resize_bilinear_composed(x, 4, 7))
}
