//! The contract functions against PyTorch reference values within 1e-5 (rel + abs).

use allday_geometry::{
    Padding, backproject, bilinear_sample, bilinear_sample_composed, project, transformation_from_parameters,
};
use allday_testkit::{assert_close, crate_fixture, msg};
use candle_core::{Tensor, Var};

type R = std::result::Result<(), String>;
const TOL: f64 = 1e-5;

fn fx(name: &str) -> std::result::Result<Tensor, String> {
    crate_fixture(env!("CARGO_MANIFEST_DIR"), name)
}

#[test]
fn backproject_and_project_match_pytorch() -> R {
    let (depth, k, t) = (fx("geom_depth")?, fx("geom_k")?, fx("geom_t")?);
    let inv_k = Tensor::stack(
        &(0..2)
            .map(|b| {
                let kb = k.get(b)?.to_dtype(candle_core::DType::F64)?.to_vec2::<f64>()?;
                let m = nalgebra::Matrix3::from_fn(|i, j| kb[i][j])
                    .try_inverse()
                    .ok_or(candle_core::Error::Msg("singular".into()))?;
                Tensor::from_vec(
                    m.transpose().iter().map(|&v| v as f32).collect::<Vec<_>>(),
                    (3, 3),
                    &candle_core::Device::Cpu,
                )
            })
            .collect::<candle_core::Result<Vec<_>>>()
            .map_err(msg)?,
        0,
    )
    .map_err(msg)?;
    let points = backproject(&depth, &inv_k).map_err(msg)?;
    assert_close(&points, &fx("geom_points")?, TOL, "backproject")?;
    let pix = project(&fx("geom_points")?, &k, &t).map_err(msg)?;
    assert_close(&pix, &fx("geom_pixels")?, TOL, "project")
}

#[test]
fn transformation_from_parameters_matches_pytorch() -> R {
    let (aa, tr) = (fx("pose_axisangle")?, fx("pose_translation")?);
    let m = transformation_from_parameters(&aa, &tr, false).map_err(msg)?;
    assert_close(&m, &fx("pose_matrix")?, TOL, "invert=false")?;
    let mi = transformation_from_parameters(&aa, &tr, true).map_err(msg)?;
    assert_close(&mi, &fx("pose_matrix_inv")?, TOL, "invert=true")?;
    // The decoder's [B,1,3] layout is accepted too.
    let m1 = transformation_from_parameters(&aa.unsqueeze(1).map_err(msg)?, &tr.unsqueeze(1).map_err(msg)?, false)
        .map_err(msg)?;
    assert_close(&m1, &fx("pose_matrix")?, TOL, "[B,1,3]")
}

fn check_sampler(padding: Padding, name: &str, composed: bool) -> R {
    let image = Var::from_tensor(&fx("sample_image")?).map_err(msg)?;
    let coords = Var::from_tensor(&fx("sample_coords")?).map_err(msg)?;
    let out = if composed {
        bilinear_sample_composed(image.as_tensor(), coords.as_tensor(), padding)
    } else {
        bilinear_sample(image.as_tensor(), coords.as_tensor(), padding)
    }
    .map_err(msg)?;
    let what = format!("{name} composed={composed}");
    assert_close(&out, &fx(&format!("sample_{name}_out"))?, TOL, &format!("{what} out"))?;
    let loss = (out * fx("sample_upstream")?).and_then(|t| t.sum_all()).map_err(msg)?;
    let g = loss.backward().map_err(msg)?;
    let gi = g.get(image.as_tensor()).ok_or("no image grad")?;
    let gc = g.get(coords.as_tensor()).ok_or("no coords grad")?;
    assert_close(gi, &fx(&format!("sample_{name}_grad_image"))?, TOL, &format!("{what} grad image"))?;
    assert_close(gc, &fx(&format!("sample_{name}_grad_coords"))?, TOL, &format!("{what} grad coords"))
}

#[test]
fn sampler_border_matches_pytorch() -> R {
    check_sampler(Padding::Border, "border", false)?;
    check_sampler(Padding::Border, "border", true)
}

#[test]
fn sampler_zeros_matches_pytorch() -> R {
    check_sampler(Padding::Zeros, "zeros", false)?;
    check_sampler(Padding::Zeros, "zeros", true)
}
