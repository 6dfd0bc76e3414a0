//! Shared by the convolution test binaries (each uses part of it).
#![allow(dead_code)]

use allday_ops::{ConvPadding, ConvSpec};
use allday_testkit::assert_close;
use candle_core::{Tensor, Var};

/// The "same"-padded (`k / 2`) convolution of an `h x w` input, or `None` where candle's
/// own convolution, the reference, cannot run it: reflection wider than the input, a
/// kernel larger than the padded input, or a stride that leaves input rows unused (candle
/// 0.11's backward fails there).
pub fn same_padded_spec(h: usize, w: usize, k: usize, stride: usize, reflect: bool) -> Option<ConvSpec> {
    let pad = k / 2;
    let fits = !(reflect && (pad >= h || pad >= w)) && h + 2 * pad >= k && w + 2 * pad >= k;
    if !fits || !(h + 2 * pad - k).is_multiple_of(stride) || !(w + 2 * pad - k).is_multiple_of(stride) {
        return None;
    }
    Some(ConvSpec { stride, padding: pad, mode: if reflect { ConvPadding::Reflect } else { ConvPadding::Zeros } })
}

/// Back-propagates `sum(y · up)` through the fast output `fast` and the composed `composed`
/// and holds the gradients of each named variable equal (1e-4); the error names the case
/// and the variable.
pub fn assert_same_gradients(
    fast: &Tensor,
    composed: &Tensor,
    up: &Tensor,
    vars: &[(&str, &Var)],
    case: &str,
) -> Result<(), String> {
    let backward =
        |y: &Tensor| (y * up).and_then(|t| t.sum_all()).and_then(|t| t.backward()).map_err(|e| e.to_string());
    let (gf, gc) = (backward(fast)?, backward(composed)?);
    for (name, v) in vars {
        let what = format!("{case}: {name}");
        let a = gf.get(v.as_tensor()).ok_or(format!("{what}: no fast gradient"))?;
        let e = gc.get(v.as_tensor()).ok_or(format!("{what}: no composed gradient"))?;
        assert_close(a, e, 1e-4, &what).map_err(|e| e.to_string())?;
    }
    Ok(())
}
