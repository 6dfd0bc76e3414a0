//! The Neighbor2Neighbor loss: L = mean((f(g1 y) - g2 y)^2) + gamma mean((f(g1 y) - g2 y -
//! (g1 f(y) - g2 f(y)))^2), with f(y) computed without gradient.

use crate::error::Result;
use crate::subsample::{NeighbourChoice, check_images};
use crate::unet::Unet;
use allday_ops::SeededRng;
use candle_core::Tensor;

/// One evaluation of the loss.
#[derive(Debug)]
pub struct N2nLoss {
    /// The loss to differentiate (a scalar tensor).
    pub total: Tensor,
    /// The reconstruction term.
    pub reconstruction: f64,
    /// The regulariser, before the gamma weight.
    pub regularisation: f64,
}

/// The loss of `net` on noisy images `y` `[B,3,H,W]` (H, W multiples of 64, so the
/// half-resolution sub-images suit the UNet), with a fresh neighbour choice from `rng`.
pub fn n2n_loss(net: &Unet, y: &Tensor, gamma: f64, rng: &mut SeededRng) -> Result<N2nLoss> {
    let (b, _, h, w) = check_images(y, "y")?;
    let y = y.detach();
    let choice = NeighbourChoice::random(b, h, w, rng)?;
    let (g1, g2) = choice.apply(&y)?;
    let fy = net.frozen().forward(&y)?;
    let (fg1, fg2) = choice.apply(&fy)?;
    let residual = (net.forward(&g1)? - &g2)?;
    let reconstruction = residual.sqr()?.mean_all()?;
    let regularisation = (&residual - (fg1 - fg2)?)?.sqr()?.mean_all()?;
    let total = (&reconstruction + (&regularisation * gamma)?)?;
    Ok(N2nLoss {
        reconstruction: reconstruction.to_scalar::<f32>()? as f64,
        regularisation: regularisation.to_scalar::<f32>()? as f64,
        total,
    })
}
