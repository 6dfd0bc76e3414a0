//! Monodepth2's augmentation: colour jitter (p = 0.5; brightness, contrast, saturation in
//! [0.8, 1.2], hue in [-0.1, 0.1], applied in a random order as torchvision's
//! `ColorJitter`), the same for every frame of a sample and applied to the network inputs
//! only; horizontal flips (p = 0.5) of every frame, with `cx' = W - 1 - cx`.

use super::{Frame, Sample};
use allday_ops::SeededRng;

/// One draw of torchvision's `ColorJitter(0.2, 0.2, 0.2, 0.1)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColorJitter {
    /// Brightness factor.
    pub brightness: f32,
    /// Contrast factor.
    pub contrast: f32,
    /// Saturation factor.
    pub saturation: f32,
    /// Hue shift, in turns.
    pub hue: f32,
    /// Order of the four adjustments (0 brightness, 1 contrast, 2 saturation, 3 hue).
    pub order: [u8; 4],
}

fn grey(p: [f32; 3]) -> f32 {
    // torchvision's rgb_to_grayscale weights.
    0.2989 * p[0] + 0.587 * p[1] + 0.114 * p[2]
}

fn shift_hue(p: [f32; 3], shift: f32) -> [f32; 3] {
    let (r, g, b) = (p[0], p[1], p[2]);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    if delta <= 0.0 {
        return p;
    }
    let h = if max == r {
        ((g - b) / delta).rem_euclid(6.0)
    } else if max == g {
        (b - r) / delta + 2.0
    } else {
        (r - g) / delta + 4.0
    } / 6.0;
    let (s, v) = (delta / max, max);
    let h = (h + shift).rem_euclid(1.0) * 6.0;
    let i = h.floor();
    let f = h - i;
    let (pp, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    match i as i32 % 6 {
        0 => [v, t, pp],
        1 => [q, v, pp],
        2 => [pp, v, t],
        3 => [pp, q, v],
        4 => [t, pp, v],
        _ => [v, pp, q],
    }
}

impl ColorJitter {
    /// A uniform draw of the factors and the order.
    pub fn draw(rng: &mut SeededRng) -> ColorJitter {
        let mut u = |lo: f64, hi: f64| (lo + (hi - lo) * rng.next_f64()) as f32;
        let (brightness, contrast, saturation, hue) = (u(0.8, 1.2), u(0.8, 1.2), u(0.8, 1.2), u(-0.1, 0.1));
        let mut order = [0u8, 1, 2, 3];
        for i in (1..4).rev() {
            let j = (rng.next_f64() * (i + 1) as f64) as usize % (i + 1);
            order.swap(i, j);
        }
        ColorJitter { brightness, contrast, saturation, hue, order }
    }

    /// The jittered frame (values clamped to [0, 1] after each adjustment, as torchvision).
    pub fn apply(&self, frame: &Frame) -> Frame {
        let mut px = frame.pixels.clone();
        for op in self.order {
            match op {
                0 => px.iter_mut().for_each(|p| *p = p.map(|v| (v * self.brightness).clamp(0.0, 1.0))),
                1 => {
                    let mean = px.iter().map(|p| grey(*p)).sum::<f32>() / px.len().max(1) as f32;
                    let c = self.contrast;
                    px.iter_mut().for_each(|p| *p = p.map(|v| (c * v + (1.0 - c) * mean).clamp(0.0, 1.0)));
                }
                2 => {
                    let s = self.saturation;
                    px.iter_mut().for_each(|p| {
                        let g = grey(*p);
                        *p = p.map(|v| (s * v + (1.0 - s) * g).clamp(0.0, 1.0));
                    });
                }
                _ => px.iter_mut().for_each(|p| *p = shift_hue(*p, self.hue)),
            }
        }
        Frame { width: frame.width, height: frame.height, pixels: px }
    }
}

/// The augmentation of one sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Augmentation {
    /// Colour jitter of the network inputs, or none.
    pub jitter: Option<ColorJitter>,
    /// Mirror every frame horizontally.
    pub flip: bool,
}

impl Augmentation {
    /// Draws with probability 0.5 each for jitter and flip (when enabled).
    pub fn draw(rng: &mut SeededRng, color_jitter: bool, flip: bool) -> Augmentation {
        let jitter = (color_jitter && rng.next_f64() < 0.5).then(|| ColorJitter::draw(rng));
        let flip = flip && rng.next_f64() < 0.5;
        Augmentation { jitter, flip }
    }

    /// Flips the sample's frames and intrinsics in place if drawn.
    pub fn flip_sample(&self, sample: &mut Sample) {
        if !self.flip {
            return;
        }
        for f in sample.frames.iter_mut().chain(sample.loss_frames.iter_mut().flatten()) {
            for row in f.pixels.chunks_mut(f.width) {
                row.reverse();
            }
        }
        sample.intrinsics = sample.intrinsics.flipped_horizontally();
    }

    /// The network input for a (flipped) frame: jittered if drawn.
    pub fn network_input(&self, frame: &Frame) -> Frame {
        self.jitter.map_or_else(|| frame.clone(), |j| j.apply(frame))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> Frame {
        Frame {
            width: 3,
            height: 2,
            pixels: vec![
                [0.9, 0.1, 0.1],
                [0.2, 0.5, 0.7],
                [0.3, 0.3, 0.3],
                [0.0, 1.0, 0.0],
                [0.6, 0.4, 0.2],
                [0.1, 0.2, 0.9],
            ],
        }
    }

    #[test]
    fn jitter_identity_hue_and_contrast() {
        let f = frame();
        let identity = ColorJitter { brightness: 1.0, contrast: 1.0, saturation: 1.0, hue: 0.0, order: [3, 2, 1, 0] };
        let out = identity.apply(&f);
        for (a, b) in out.pixels.iter().zip(&f.pixels) {
            assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5), "{a:?} vs {b:?}");
        }
        // A third of a turn maps pure green to pure blue.
        assert_eq!(shift_hue([0.0, 1.0, 0.0], 1.0 / 3.0).map(|v| (v * 1e4).round() / 1e4), [0.0, 0.0, 1.0]);
        // Zero contrast leaves the mean grey everywhere.
        let flat = ColorJitter { contrast: 0.0, ..identity }.apply(&f);
        assert!(flat.pixels.windows(2).all(|w| w[0] == w[1]));
    }

    #[test]
    fn flipping_twice_restores_the_sample() {
        let mut s = Sample {
            loss_frames: None,
            paths: Vec::new(),
            frames: vec![frame()],
            offsets: vec![0],
            intrinsics: allday_geometry::Intrinsics::new(10.0, 10.0, 0.7, 0.5, 3, 2).unwrap(),
            timestamp_us: 0,
        };
        let orig = s.clone();
        let aug = Augmentation { jitter: None, flip: true };
        aug.flip_sample(&mut s);
        assert_eq!(s.frames[0].pixels[0], orig.frames[0].pixels[2]);
        assert!((s.intrinsics.cx - (3.0 - 1.0 - 0.7)).abs() < 1e-12);
        aug.flip_sample(&mut s);
        assert_eq!(s, orig);
        let mut rng = SeededRng::new(1);
        let draws: Vec<Augmentation> = (0..200).map(|_| Augmentation::draw(&mut rng, true, true)).collect();
        let (jit, flips) =
            (draws.iter().filter(|a| a.jitter.is_some()).count(), draws.iter().filter(|a| a.flip).count());
        assert!((70..130).contains(&jit) && (70..130).contains(&flips), "{jit} {flips}");
        assert!(
            draws.iter().filter_map(|a| a.jitter).all(|j| (0.8..=1.2).contains(&j.brightness) && j.hue.abs() <= 0.1)
        );
    }
}
