//! Shared by the convolution test binaries.

use allday_ops::{ConvPadding, ConvSpec};

/// The "same"-padded (`k / 2`) convolution of an `h x w` input, or `None` where candle's
/// own convolution, the reference, cannot run it: reflection wider than the input, a
/// kernel larger than the padded input, or a stride that leaves input rows unused (candle
/// 0.11's backward fails there).
pub fn same_padded_spec(h: usize, w: usize, k: usize, stride: usize, reflect: bool) -> Option<ConvSpec> {
    let pad = k / 2;
    let fits = !(reflect && (pad >= h || pad >= w)) && h + 2 * pad >= k && w + 2 * pad >= k;
    if !fits || (h + 2 * pad - k) % stride != 0 || (w + 2 * pad - k) % stride != 0 {
        return None;
    }
    Some(ConvSpec { stride, padding: pad, mode: if reflect { ConvPadding::Reflect } else { ConvPadding::Zeros } })
}
