//! The fused convolution cut into one-row tiles (run in parallel, the input gradient in
//! two phases of disjoint bands, or in turn when there are few) equals candle's own
//! convolution: outputs and gradients, under a [`KernelPolicy`] scope of one-pixel tiles.

use allday_ops::RandomTensors;
use allday_ops::{ConvPadding, ConvSpec, ConvTiling, KernelPolicy, SeededRng, conv2d, conv2d_composed};
use allday_testkit::assert_close;
use candle_core::{DType, Device, Var};

mod common;

#[test]
fn one_row_tiles_equal_the_composed_convolution() {
    KernelPolicy { conv_tiling: ConvTiling { elems: 1, min_pixels: 1 }, ..KernelPolicy::default() }
        .scope(one_row_tiles_equal_the_composed_convolution_in_scope);
}

fn one_row_tiles_equal_the_composed_convolution_in_scope() {
    let dev = Device::Cpu;
    // (batch, cin, cout, h, w, k, stride, mode): every kernel size the networks use, both
    // paddings, stride 2, odd sizes; h chosen so that (h + 2p - k) and (w + 2p - k) are multiples of the
    // stride (candle's own backward fails otherwise).
    let cases = [
        (3, 3, 5, 23, 17, 3, 1, ConvPadding::Reflect),
        (1, 4, 6, 21, 19, 3, 1, ConvPadding::Zeros),
        (2, 3, 4, 25, 15, 7, 2, ConvPadding::Zeros),
        (3, 5, 3, 19, 11, 1, 2, ConvPadding::Zeros),
        (2, 4, 4, 21, 13, 3, 2, ConvPadding::Zeros),
        (1, 2, 3, 9, 30, 3, 1, ConvPadding::Reflect),
        (2, 3, 33, 11, 13, 3, 1, ConvPadding::Reflect),
        (1, 2, 40, 13, 9, 3, 2, ConvPadding::Zeros),
        // Three one-row tiles, too few to run in parallel: tiles in turn, the first
        // written and the others added into the weight gradient.
        (1, 3, 5, 3, 17, 3, 1, ConvPadding::Zeros),
    ];
    for (i, &(b, cin, cout, h, w, k, stride, mode)) in cases.iter().enumerate() {
        let mut rng = SeededRng::new(40 + i as u64);
        let x = Var::from_tensor(&rng.uniform((b, cin, h, w), -1.0, 1.0, DType::F32, &dev).unwrap()).unwrap();
        let wt = Var::from_tensor(&rng.uniform((cout, cin, k, k), -0.5, 0.5, DType::F32, &dev).unwrap()).unwrap();
        let bias = Var::from_tensor(&rng.uniform(cout, -0.5, 0.5, DType::F32, &dev).unwrap()).unwrap();
        let spec = ConvSpec { stride, padding: k / 2, mode };
        let yf = conv2d(x.as_tensor(), wt.as_tensor(), Some(bias.as_tensor()), spec).unwrap();
        let yc = conv2d_composed(x.as_tensor(), wt.as_tensor(), Some(bias.as_tensor()), spec).unwrap();
        let case = format!("case {i}");
        assert_close(&yf, &yc, 1e-4, &case).unwrap();
        let up = rng.uniform(yf.dims(), -1.0, 1.0, DType::F32, &dev).unwrap();
        common::assert_same_gradients(&yf, &yc, &up, &[("x", &x), ("weight", &wt), ("bias", &bias)], &case).unwrap();
    }
}
