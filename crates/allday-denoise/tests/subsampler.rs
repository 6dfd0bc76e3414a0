//! The neighbour sub-sampler picks, in every 2x2 cell, two distinct 4-adjacent pixels,
//! the same for every channel, and its 8 choices are uniform.

use allday_denoise::{NeighbourChoice, PAIRS};
use allday_ops::SeededRng;
use candle_core::{Device, Tensor};
use proptest::prelude::*;

/// A `[B,C,H,W]` tensor whose value is the flat index of the element.
fn indexed(b: usize, c: usize, h: usize, w: usize) -> Tensor {
    Tensor::arange(0f32, (b * c * h * w) as f32, &Device::Cpu).unwrap().reshape((b, c, h, w)).unwrap()
}

proptest! {
    #[test]
    fn sub_images_take_distinct_adjacent_pixels_of_each_cell(seed in 0u64..1000, b in 1usize..3, hc in 1usize..6, wc in 1usize..6) {
        let (c, h, w) = (3, 2 * hc, 2 * wc);
        let choice = NeighbourChoice::random(b, h, w, &mut SeededRng::new(seed)).unwrap();
        let y = indexed(b, c, h, w);
        let (g1, g2) = choice.apply(&y).unwrap();
        prop_assert_eq!(g1.dims(), &[b, c, hc, wc]);
        let (g1, g2): (Vec<f32>, Vec<f32>) = (g1.flatten_all().unwrap().to_vec1().unwrap(), g2.flatten_all().unwrap().to_vec1().unwrap());
        let decode = |v: f32| {
            let i = v as usize;
            (i / (c * h * w), (i / (h * w)) % c, (i / w) % h, i % w)
        };
        for bi in 0..b {
            for r in 0..hc {
                for col in 0..wc {
                    let mut first = None;
                    for ch in 0..c {
                        let k = ((bi * c + ch) * hc + r) * wc + col;
                        let (b1, c1, y1, x1) = decode(g1[k]);
                        let (b2, c2, y2, x2) = decode(g2[k]);
                        // Same image and channel, both inside this cell, distinct and 4-adjacent.
                        prop_assert_eq!((b1, c1, b2, c2), (bi, ch, bi, ch));
                        prop_assert!(y1 / 2 == r && x1 / 2 == col && y2 / 2 == r && x2 / 2 == col);
                        prop_assert_eq!(y1.abs_diff(y2) + x1.abs_diff(x2), 1);
                        // The same choice in every channel.
                        let at = ((y1, x1), (y2, x2));
                        prop_assert!(first.is_none_or(|f| f == at));
                        first = Some(at);
                        prop_assert_eq!(choice.source(bi, r, col, 0), Some((y1, x1)));
                    }
                }
            }
        }
    }
}

#[test]
fn every_cell_is_used_exactly_once_per_sub_image() {
    let (h, w) = (8, 10);
    let choice = NeighbourChoice::random(1, h, w, &mut SeededRng::new(4)).unwrap();
    for which in 0..2 {
        let mut hits = vec![0usize; (h / 2) * (w / 2)];
        for r in 0..h / 2 {
            for c in 0..w / 2 {
                let (y, x) = choice.source(0, r, c, which).unwrap();
                hits[(y / 2) * (w / 2) + x / 2] += 1;
            }
        }
        assert!(hits.iter().all(|&n| n == 1));
    }
}

#[test]
fn the_eight_choices_are_uniform() {
    // Chi-square with 7 degrees of freedom over 80,000 cells: the 99.9 % quantile is 24.3.
    let choice = NeighbourChoice::random(5, 160, 200, &mut SeededRng::new(17)).unwrap();
    let mut counts = [0f64; 8];
    for &p in &choice.pairs {
        counts[p as usize] += 1.0;
    }
    let expected = choice.pairs.len() as f64 / 8.0;
    let chi2: f64 = counts.iter().map(|c| (c - expected).powi(2) / expected).sum();
    assert!(chi2 < 24.3, "chi-square {chi2} over {counts:?}");
    // And the pairs are exactly the 4-adjacent ones, both orders, no diagonals.
    for (a, b) in PAIRS {
        let (ya, xa, yb, xb) = (a / 2, a % 2, b / 2, b % 2);
        assert_eq!(ya.abs_diff(yb) + xa.abs_diff(xb), 1);
    }
    assert!(NeighbourChoice::random(1, 7, 8, &mut SeededRng::new(1)).is_err());
    assert_eq!(choice.source(5, 0, 0, 0), None);
}
