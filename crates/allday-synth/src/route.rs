//! The road's centreline: straight runs and gentle circular curves, exact in closed form,
//! with route coordinates (s along, l to the left) for any ground point.

use allday_base::SeededRng;
use nalgebra::{Point2, Vector2};

/// One piece of centreline: a straight (`curvature == 0`) or a circular arc.
#[derive(Clone, Copy, Debug)]
struct Piece {
    s0: f64,
    start: Point2<f64>,
    heading0: f64,
    length: f64,
    /// Signed curvature, 1/m; positive turns left.
    curvature: f64,
}

impl Piece {
    fn point(&self, d: f64) -> Point2<f64> {
        let h0 = self.heading0;
        if self.curvature == 0.0 {
            self.start + Vector2::new(h0.cos(), h0.sin()) * d
        } else {
            let k = self.curvature;
            let h = h0 + k * d;
            self.start + Vector2::new((h.sin() - h0.sin()) / k, -(h.cos() - h0.cos()) / k)
        }
    }

    /// Unclamped distance along the piece and signed lateral offset of `p`.
    fn locate(&self, p: &Point2<f64>) -> (f64, f64) {
        let h0 = self.heading0;
        if self.curvature == 0.0 {
            let dir = Vector2::new(h0.cos(), h0.sin());
            let q = p - self.start;
            (q.dot(&dir), dir.x * q.y - dir.y * q.x)
        } else {
            let k = self.curvature;
            let radius = 1.0 / k.abs();
            let centre = self.start + Vector2::new(-h0.sin(), h0.cos()) * k.signum() * radius;
            let r0 = self.start - centre;
            let q = p - centre;
            let swept = (r0.x * q.y - r0.y * q.x).atan2(r0.dot(&q)) * k.signum();
            (swept * radius, k.signum() * (radius - q.norm()))
        }
    }
}

/// A road centreline from `s = 0` to `length()`, extended straight beyond both ends.
#[derive(Clone, Debug)]
pub struct Route {
    pieces: Vec<Piece>,
}

impl Route {
    /// A seeded route at least `length` metres long, starting at the origin heading along +x.
    pub fn generate(rng: &mut SeededRng, length: f64) -> Route {
        let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.next_f64();
        let mut pieces: Vec<Piece> = Vec::new();
        let (mut s, mut start, mut heading) = (0.0, Point2::origin(), 0.0);
        let mut straight = true;
        while s < length {
            let piece = if straight {
                Piece { s0: s, start, heading0: heading, length: u(50.0, 160.0), curvature: 0.0 }
            } else {
                let radius = u(90.0, 260.0);
                let angle = u(10f64.to_radians(), 35f64.to_radians());
                let sign = if u(0.0, 1.0) < 0.5 { -1.0 } else { 1.0 };
                Piece { s0: s, start, heading0: heading, length: angle * radius, curvature: sign / radius }
            };
            start = piece.point(piece.length);
            heading += piece.curvature * piece.length;
            s += piece.length;
            pieces.push(piece);
            straight = !straight;
        }
        // End on a straight, so the extension beyond the end is straight too.
        if straight {
            pieces.push(Piece { s0: s, start, heading0: heading, length: 50.0, curvature: 0.0 });
        }
        Route { pieces }
    }

    /// A straight route along +x (tests and examples).
    pub fn straight(length: f64) -> Route {
        Route { pieces: vec![Piece { s0: 0.0, start: Point2::origin(), heading0: 0.0, length, curvature: 0.0 }] }
    }

    /// Total length of the curved part, metres.
    pub fn length(&self) -> f64 {
        self.pieces.last().map_or(0.0, |p| p.s0 + p.length)
    }

    fn piece_at(&self, s: f64) -> &Piece {
        let i = self.pieces.partition_point(|p| p.s0 <= s).saturating_sub(1);
        &self.pieces[i]
    }

    /// Centreline point at distance `s` (straight extension outside `[0, length]`).
    pub fn point(&self, s: f64) -> Point2<f64> {
        let p = self.piece_at(s);
        p.point(s - p.s0)
    }

    /// Heading (radians from +x, counter-clockwise) at distance `s`.
    pub fn heading(&self, s: f64) -> f64 {
        let p = self.piece_at(s);
        p.heading0 + p.curvature * (s - p.s0)
    }

    /// The point `l` metres to the left of the centreline at `s`.
    pub fn offset(&self, s: f64, l: f64) -> Point2<f64> {
        let h = self.heading(s);
        self.point(s) + Vector2::new(-h.sin(), h.cos()) * l
    }

    /// Route coordinates `(s, l)` of a ground point: distance along the centreline of its
    /// nearest point and signed offset to the left.
    pub fn locate(&self, p: &Point2<f64>) -> (f64, f64) {
        let last = self.pieces.len() - 1;
        let mut best = (f64::INFINITY, 0.0, 0.0);
        for (i, piece) in self.pieces.iter().enumerate() {
            let (along, lateral) = piece.locate(p);
            // The first and last pieces are straight and extend beyond the route's ends.
            let lo = if i == 0 { f64::NEG_INFINITY } else { 0.0 };
            let hi = if i == last { f64::INFINITY } else { piece.length };
            let d = along.clamp(lo, hi);
            let cost = lateral * lateral + (along - d) * (along - d);
            if cost < best.0 {
                best = (cost, piece.s0 + d, lateral);
            }
        }
        (best.1, best.2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// `locate` inverts `offset` for points near the road, on curves and past the ends.
        #[test]
        fn locate_inverts_offset(seed in 0u64..50, frac in -0.05f64..1.05, l in -15.0f64..15.0) {
            let route = Route::generate(&mut SeededRng::new(seed), 600.0);
            let s = frac * route.length();
            let p = route.offset(s, l);
            let (s2, l2) = route.locate(&p);
            prop_assert!((s2 - s).abs() < 1e-6 && (l2 - l).abs() < 1e-6, "({s}, {l}) -> ({s2}, {l2})");
        }
    }

    #[test]
    fn pieces_join_continuously() {
        let route = Route::generate(&mut SeededRng::new(9), 2000.0);
        let mut prev = route.point(0.0);
        for i in 1..20000 {
            let p = route.point(i as f64 * 0.1);
            assert!(((p - prev).norm() - 0.1).abs() < 1e-4, "jump at s = {}", i as f64 * 0.1);
            prev = p;
        }
    }
}
