//! SSIM, photometric error and smoothness against PyTorch within 1e-5 (rel + abs).

use allday_photometric::{
    edge_aware_smoothness, photometric_error, photometric_error_composed, ssim_loss, ssim_loss_composed,
};
use allday_testkit::{assert_close, crate_fixture, msg};
use candle_core::{Tensor, Var};

type R = std::result::Result<(), String>;
const TOL: f64 = 1e-5;

fn fx(name: &str) -> std::result::Result<Tensor, String> {
    crate_fixture(env!("CARGO_MANIFEST_DIR"), name)
}

#[test]
fn ssim_matches_pytorch_fused_and_composed() -> R {
    for composed in [false, true] {
        let x = Var::from_tensor(&fx("ssim_x")?).map_err(msg)?;
        let y = Var::from_tensor(&fx("ssim_y")?).map_err(msg)?;
        let out = if composed {
            ssim_loss_composed(x.as_tensor(), y.as_tensor())
        } else {
            ssim_loss(x.as_tensor(), y.as_tensor())
        }
        .map_err(msg)?;
        assert_close(&out, &fx("ssim_out")?, TOL, &format!("ssim out composed={composed}"))?;
        let g = (out * fx("ssim_upstream")?).and_then(|t| t.sum_all()).and_then(|t| t.backward()).map_err(msg)?;
        assert_close(
            g.get(x.as_tensor()).ok_or("no grad x")?,
            &fx("ssim_grad_x")?,
            TOL,
            &format!("grad x composed={composed}"),
        )?;
        assert_close(
            g.get(y.as_tensor()).ok_or("no grad y")?,
            &fx("ssim_grad_y")?,
            TOL,
            &format!("grad y composed={composed}"),
        )?;
    }
    Ok(())
}

#[test]
fn photometric_error_matches_pytorch_fused_and_composed() -> R {
    for composed in [false, true] {
        let f = if composed { photometric_error_composed } else { photometric_error };
        let pred = Var::from_tensor(&fx("ssim_x")?).map_err(msg)?;
        let out = f(pred.as_tensor(), &fx("ssim_y")?, 0.85).map_err(msg)?;
        assert_close(&out, &fx("photometric_out")?, TOL, &format!("photometric out composed={composed}"))?;
        let g = out.sum_all().and_then(|t| t.backward()).map_err(msg)?;
        let grad = g.get(pred.as_tensor()).ok_or("no grad")?;
        assert_close(grad, &fx("photometric_grad_pred")?, TOL, &format!("photometric grad composed={composed}"))?;
    }
    Ok(())
}

#[test]
fn smoothness_matches_pytorch() -> R {
    let disp = Var::from_tensor(&fx("smooth_disp")?).map_err(msg)?;
    let out = edge_aware_smoothness(disp.as_tensor(), &fx("smooth_image")?).map_err(msg)?;
    assert_close(&out.reshape(1).map_err(msg)?, &fx("smooth_out")?, TOL, "smoothness")?;
    let g = out.backward().map_err(msg)?;
    assert_close(g.get(disp.as_tensor()).ok_or("no grad")?, &fx("smooth_grad_disp")?, TOL, "smoothness grad")
}
