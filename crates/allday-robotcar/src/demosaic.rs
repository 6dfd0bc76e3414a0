//! Bayer demosaicing: the SDK's bilinear method, reproduced exactly, and an edge-aware
//! method (the default for training).
//!
//! Pattern names give the top-left 2x2 block row by row, as colour-demosaicing and MATLAB
//! name them (FORMAT.md §3.1): stereo GBRG, mono RGGB (OpenCV calls these BayerGR / BayerBG).

use crate::error::{Result, RobotcarError};
use crate::image::{BayerImage, RgbF32};
use rayon::prelude::*;

/// A Bayer colour filter layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BayerPattern {
    /// Row 0: G B, row 1: R G (the Bumblebee stereo lenses).
    Gbrg,
    /// Row 0: R G, row 1: G B (the Grasshopper mono cameras).
    Rggb,
}

impl BayerPattern {
    /// The colour (0 R, 1 G, 2 B) at row `y`, column `x`.
    #[inline]
    pub fn colour(self, x: usize, y: usize) -> usize {
        let cell = ((y & 1) << 1) | (x & 1);
        match self {
            BayerPattern::Gbrg => [1, 2, 0, 1][cell],
            BayerPattern::Rggb => [0, 1, 1, 2][cell],
        }
    }

    /// Samples an RGB image (values per pixel) into a mosaic of this pattern.
    pub fn mosaic(self, width: usize, height: usize, rgb: impl Fn(usize, usize) -> [u8; 3]) -> BayerImage {
        let mut data = vec![0u8; width * height];
        for y in 0..height {
            for x in 0..width {
                data[y * width + x] = rgb(x, y)[self.colour(x, y)];
            }
        }
        BayerImage { width, height, data }
    }
}

/// Which demosaicing method to use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Demosaic {
    /// The SDK's: bilinear kernels with scipy's half-sample-symmetric border, which
    /// over-brightens the outermost rows and columns (reproduced on purpose).
    Bilinear,
    /// Edge-directed green (Hamilton-Adams) and colour-difference red and blue, with a
    /// parity-preserving border. The default.
    #[default]
    EdgeAware,
}

fn check(raw: &BayerImage) -> Result<()> {
    if raw.width < 2 || raw.height < 2 || raw.data.len() != raw.width * raw.height {
        return Err(RobotcarError::invalid(
            "raw",
            format!(
                "a {}x{} mosaic with {} values: need at least 2x2 and width*height values",
                raw.width,
                raw.height,
                raw.data.len()
            ),
        ));
    }
    Ok(())
}

/// Demosaics with `method`.
pub fn demosaic(raw: &BayerImage, pattern: BayerPattern, method: Demosaic) -> Result<RgbF32> {
    match method {
        Demosaic::Bilinear => demosaic_bilinear(raw, pattern),
        Demosaic::EdgeAware => demosaic_edge_aware(raw, pattern),
    }
}

/// scipy.ndimage's `reflect` (half-sample symmetric): -1 -> 0, n -> n - 1.
#[inline]
fn reflect_half(i: isize, n: usize) -> usize {
    if i < 0 {
        (-i - 1) as usize
    } else if i as usize >= n {
        2 * n - 1 - i as usize
    } else {
        i as usize
    }
}

/// Whole-sample symmetric: -1 -> 1, n -> n - 2, repeated for reaches beyond the image (a
/// 2-pixel-wide image reflects -2 to 0); keeps the mosaic's 2-periodicity.
#[inline]
fn mirror(i: isize, n: usize) -> usize {
    if n == 1 {
        return 0;
    }
    let period = 2 * (n as isize - 1);
    let m = i.rem_euclid(period);
    if m >= n as isize { (period - m) as usize } else { m as usize }
}

/// The SDK's bilinear demosaic (colour-demosaicing's `demosaicing_CFA_Bayer_bilinear`):
/// each channel is the masked mosaic convolved with `K_G = [[0,1,0],[1,4,1],[0,1,0]]/4` or
/// `K_RB = [[1,2,1],[2,4,2],[1,2,1]]/4`, borders reflected half-sample. Not clipped.
pub fn demosaic_bilinear(raw: &BayerImage, pattern: BayerPattern) -> Result<RgbF32> {
    check(raw)?;
    const KG: [[f32; 3]; 3] = [[0.0, 0.25, 0.0], [0.25, 1.0, 0.25], [0.0, 0.25, 0.0]];
    const KRB: [[f32; 3]; 3] = [[0.25, 0.5, 0.25], [0.5, 1.0, 0.5], [0.25, 0.5, 0.25]];
    let (w, h) = (raw.width, raw.height);
    let xs: Vec<[usize; 3]> = (0..w as isize).map(|x| [-1, 0, 1].map(|d| reflect_half(x + d, w))).collect();
    let mut out = RgbF32::zeros(w, h);
    out.data.par_chunks_mut(3 * w).enumerate().for_each(|(y, row)| {
        let ys = [-1, 0, 1].map(|d| reflect_half(y as isize + d, h));
        for (x, xi) in xs.iter().enumerate() {
            let mut acc = [0.0f32; 3];
            for (dy, &ry) in ys.iter().enumerate() {
                let src = &raw.data[ry * w..(ry + 1) * w];
                for (dx, &rx) in xi.iter().enumerate() {
                    let c = pattern.colour(rx, ry);
                    let k = if c == 1 { KG[dy][dx] } else { KRB[dy][dx] };
                    acc[c] += k * src[rx] as f32;
                }
            }
            row[3 * x..3 * x + 3].copy_from_slice(&acc);
        }
    });
    Ok(out)
}

/// Edge-aware demosaic. Green at red and blue sites follows the direction of the smaller
/// gradient (Hamilton-Adams: green difference plus the colour's second derivative), or
/// averages both when they tie; red and blue are then interpolated as colour differences
/// to green, which keeps edges aligned across channels. Borders mirror whole samples, so
/// the mosaic's parity is kept. Output clamped to [0, 255].
pub fn demosaic_edge_aware(raw: &BayerImage, pattern: BayerPattern) -> Result<RgbF32> {
    check(raw)?;
    let (w, h) = (raw.width, raw.height);
    // Work on copies padded by 2 mirrored samples, so that the loops need no border cases;
    // whole-sample mirroring keeps the colour of every padded sample that of its position.
    const P: usize = 2;
    let pw = w + 2 * P;
    let xs: Vec<usize> = (0..pw as isize).map(|x| mirror(x - P as isize, w)).collect();
    let mut padded = vec![0.0f32; pw * (h + 2 * P)];
    padded.par_chunks_mut(pw).enumerate().for_each(|(py, row)| {
        let src = &raw.data[mirror(py as isize - P as isize, h) * w..][..w];
        for (o, &x) in row.iter_mut().zip(&xs) {
            *o = src[x] as f32;
        }
    });
    // Colour of (x, y) by parity, and the parity class of green sites with red/blue left-right.
    let colour = [[pattern.colour(0, 0), pattern.colour(1, 0)], [pattern.colour(0, 1), pattern.colour(1, 1)]];
    // Pass 1: full green plane (padded the same way). Green sites copy the mosaic; the
    // other sites (every second pixel of a row) are estimated; then the pad is mirrored.
    let mut green = vec![0.0f32; pw * (h + 2 * P)];
    green.par_chunks_mut(pw).enumerate().for_each(|(py, row)| {
        let y = mirror(py as isize - P as isize, h);
        let yy = y + P;
        let r = |dy: isize| &padded[(yy as isize + dy) as usize * pw..][..pw];
        let (m2, m1, c0, p1, p2) = (r(-2), r(-1), r(0), r(1), r(2));
        row.copy_from_slice(c0);
        let first = usize::from(colour[y & 1][0] == 1);
        for i in (P + first..P + w).step_by(2) {
            let c = c0[i];
            let (gl, gr, gu, gd) = (c0[i - 1], c0[i + 1], m1[i], p1[i]);
            let lap_h = 2.0 * c - c0[i - 2] - c0[i + 2];
            let lap_v = 2.0 * c - m2[i] - p2[i];
            let grad_h = (gl - gr).abs() + lap_h.abs();
            let grad_v = (gu - gd).abs() + lap_v.abs();
            let est_h = 0.5 * (gl + gr) + 0.25 * lap_h;
            let est_v = 0.5 * (gu + gd) + 0.25 * lap_v;
            row[i] = if grad_h < grad_v {
                est_h
            } else if grad_v < grad_h {
                est_v
            } else {
                0.5 * (est_h + est_v)
            };
        }
        for (p, &x) in xs.iter().enumerate().filter(|(p, _)| *p < P || *p >= P + w) {
            row[p] = row[x + P];
        }
    });
    // Pass 2: red and blue as colour differences to green, from the plane raw - green
    // (0 at green sites, R - G at red ones, B - G at blue ones). Each row holds two
    // alternating site classes, handled in two strided loops.
    let diff: Vec<f32> = padded.iter().zip(&green).map(|(r, g)| r - g).collect();
    let mut out = RgbF32::zeros(w, h);
    out.data.par_chunks_mut(3 * w).enumerate().for_each(|(y, row)| {
        let k = (y + P) * pw;
        let (du, dc, dd) = (&diff[k - pw..k], &diff[k..k + pw], &diff[k + pw..k + 2 * pw]);
        let (gc, rc) = (&green[k..k + pw], &padded[k..k + pw]);
        for parity in 0..2 {
            let own = colour[y & 1][parity];
            if own == 1 {
                // Green site: one colour sits left/right, the other above/below.
                let across = colour[y & 1][1 - parity];
                for x in (parity..w).step_by(2) {
                    let i = x + P;
                    let g = gc[i];
                    let px = &mut row[3 * x..3 * x + 3];
                    px[1] = g;
                    px[across] = g + 0.5 * (dc[i - 1] + dc[i + 1]);
                    px[2 - across] = g + 0.5 * (du[i] + dd[i]);
                }
            } else {
                // Red or blue site: the other colour sits on the four diagonals.
                for x in (parity..w).step_by(2) {
                    let i = x + P;
                    let g = gc[i];
                    let px = &mut row[3 * x..3 * x + 3];
                    px[1] = g;
                    px[own] = rc[i];
                    px[2 - own] = g + 0.25 * (du[i - 1] + du[i + 1] + dd[i - 1] + dd[i + 1]);
                }
            }
        }
        for v in row.iter_mut() {
            *v = v.clamp(0.0, 255.0);
        }
    });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sdk_mosaic() -> BayerImage {
        BayerImage { width: 6, height: 4, data: (1..=24).map(|k| (10 * k) as u8).collect() }
    }

    fn plane(img: &RgbF32, c: usize) -> Vec<f32> {
        img.data.iter().skip(c).step_by(3).copied().collect()
    }

    /// The edge-aware method written pixel by pixel with mirrored reads: the reference the
    /// padded, strided implementation must reproduce exactly.
    fn edge_aware_reference(raw: &BayerImage, pattern: BayerPattern) -> Result<RgbF32> {
        check(raw)?;
        let (w, h) = (raw.width, raw.height);
        let at = |x: isize, y: isize| raw.data[mirror(y, h) * w + mirror(x, w)] as f32;
        // Pass 1: full green plane.
        let mut green = vec![0.0f32; w * h];
        green.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            let yi = y as isize;
            for (x, g) in row.iter_mut().enumerate() {
                let xi = x as isize;
                let c = at(xi, yi);
                if pattern.colour(x, y) == 1 {
                    *g = c;
                    continue;
                }
                let (gl, gr, gu, gd) = (at(xi - 1, yi), at(xi + 1, yi), at(xi, yi - 1), at(xi, yi + 1));
                let lap_h = 2.0 * c - at(xi - 2, yi) - at(xi + 2, yi);
                let lap_v = 2.0 * c - at(xi, yi - 2) - at(xi, yi + 2);
                let grad_h = (gl - gr).abs() + lap_h.abs();
                let grad_v = (gu - gd).abs() + lap_v.abs();
                let est_h = 0.5 * (gl + gr) + 0.25 * lap_h;
                let est_v = 0.5 * (gu + gd) + 0.25 * lap_v;
                *g = if grad_h < grad_v {
                    est_h
                } else if grad_v < grad_h {
                    est_v
                } else {
                    0.5 * (est_h + est_v)
                };
            }
        });
        let g_at = |x: isize, y: isize| green[mirror(y, h) * w + mirror(x, w)];
        // Pass 2: red and blue as colour differences to green.
        let mut out = RgbF32::zeros(w, h);
        out.data.par_chunks_mut(3 * w).enumerate().for_each(|(y, row)| {
            let yi = y as isize;
            for x in 0..w {
                let xi = x as isize;
                let own = pattern.colour(x, y);
                let g = g_at(xi, yi);
                let diff = |dx: isize, dy: isize| at(xi + dx, yi + dy) - g_at(xi + dx, yi + dy);
                let mut rgb = [0.0f32; 3];
                rgb[1] = g;
                for c in [0usize, 2] {
                    rgb[c] = if own == c {
                        at(xi, yi)
                    } else if own == 1 {
                        // Green site: the colour sits either left/right or above/below.
                        if pattern.colour(mirror(xi + 1, w), y) == c {
                            g + 0.5 * (diff(-1, 0) + diff(1, 0))
                        } else {
                            g + 0.5 * (diff(0, -1) + diff(0, 1))
                        }
                    } else {
                        // The other colour's site: the colour sits on the four diagonals.
                        g + 0.25 * (diff(-1, -1) + diff(1, -1) + diff(-1, 1) + diff(1, 1))
                    };
                }
                for c in 0..3 {
                    row[3 * x + c] = rgb[c].clamp(0.0, 255.0);
                }
            }
        });
        Ok(out)
    }

    #[test]
    fn edge_aware_matches_its_pixel_by_pixel_reference() {
        let mut state = 12345u32;
        for (w, h) in [(2, 2), (3, 5), (7, 4), (16, 9), (33, 20)] {
            let data: Vec<u8> = (0..w * h)
                .map(|_| {
                    state = state.wrapping_mul(1664525).wrapping_add(1013904223);
                    (state >> 24) as u8
                })
                .collect();
            let raw = BayerImage { width: w, height: h, data };
            for pattern in [BayerPattern::Gbrg, BayerPattern::Rggb] {
                let fast = demosaic_edge_aware(&raw, pattern).unwrap();
                let reference = edge_aware_reference(&raw, pattern).unwrap();
                assert_eq!(fast, reference, "{w}x{h} {pattern:?}");
            }
        }
    }

    #[test]
    fn bilinear_matches_the_sdk_test_vector() {
        // FORMAT.md §3.2, from running colour-demosaicing's bilinear method.
        let rgb = demosaic_bilinear(&sdk_mosaic(), BayerPattern::Gbrg).unwrap();
        let r = [
            52.5, 40.0, 45.0, 50.0, 55.0, 27.5, 105.0, 80.0, 90.0, 100.0, 110.0, 55.0, 195.0, 140.0, 150.0, 160.0,
            170.0, 85.0, 427.5, 300.0, 315.0, 330.0, 345.0, 172.5,
        ];
        let g = [
            15.0, 30.0, 37.5, 45.0, 62.5, 42.5, 55.0, 80.0, 90.0, 100.0, 110.0, 150.0, 162.5, 140.0, 150.0, 160.0,
            170.0, 132.5, 82.5, 250.0, 142.5, 275.0, 157.5, 360.0,
        ];
        let b = [
            15.0, 30.0, 45.0, 60.0, 75.0, 135.0, 40.0, 80.0, 90.0, 100.0, 110.0, 180.0, 70.0, 140.0, 150.0, 160.0,
            170.0, 270.0, 35.0, 70.0, 75.0, 80.0, 85.0, 135.0,
        ];
        assert_eq!(plane(&rgb, 0), r);
        assert_eq!(plane(&rgb, 1), g);
        assert_eq!(plane(&rgb, 2), b);
        // After the SDK's uint8 cast the last R row wraps.
        let last_r: Vec<u8> = rgb.to_u8_sdk().iter().skip(3 * 18).step_by(3).copied().collect();
        assert_eq!(last_r, vec![171, 44, 59, 74, 89, 172]);
        let rggb = demosaic_bilinear(&sdk_mosaic(), BayerPattern::Rggb).unwrap();
        assert_eq!(plane(&rggb, 0)[..6], [22.5, 30.0, 45.0, 60.0, 75.0, 37.5]);
    }

    #[test]
    fn edge_aware_reproduces_flat_colours_everywhere() {
        for pattern in [BayerPattern::Gbrg, BayerPattern::Rggb] {
            let raw = pattern.mosaic(9, 7, |_, _| [200, 90, 30]);
            let rgb = demosaic_edge_aware(&raw, pattern).unwrap();
            for px in rgb.data.chunks(3) {
                assert_eq!(px, [200.0, 90.0, 30.0]);
            }
        }
    }

    #[test]
    fn edge_aware_beats_bilinear_on_a_sharp_edge() {
        // A vertical edge between two grey levels: bilinear smears colour fringes across it.
        let (w, h) = (16, 12);
        let scene = |x: usize, _y: usize| if x < 8 { [40u8, 40, 40] } else { [220, 220, 220] };
        let raw = BayerPattern::Gbrg.mosaic(w, h, scene);
        let err = |img: &RgbF32| -> f32 {
            let mut e = 0.0;
            for y in 2..h - 2 {
                for x in 2..w - 2 {
                    for c in 0..3 {
                        e += (img.data[3 * (y * w + x) + c] - scene(x, y)[c] as f32).abs();
                    }
                }
            }
            e
        };
        let edge = err(&demosaic_edge_aware(&raw, BayerPattern::Gbrg).unwrap());
        let bilinear = err(&demosaic_bilinear(&raw, BayerPattern::Gbrg).unwrap());
        assert!(edge < 0.5 * bilinear, "edge-aware {edge} vs bilinear {bilinear}");
    }

    #[test]
    fn tiny_mosaics_are_rejected() {
        let raw = BayerImage { width: 1, height: 4, data: vec![0; 4] };
        assert!(demosaic(&raw, BayerPattern::Gbrg, Demosaic::EdgeAware).is_err());
    }
}
