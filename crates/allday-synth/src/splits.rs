//! Geographically disjoint train / val / test splits by distance along the route, with
//! gaps between them, and triplets centred on keyframes (shared rule in `allday-geometry`).

use crate::config::SplitConfig;
use crate::error::Result;
use allday_base::{Triplet, keyframes_by_distance, travelled_distance, triplets};
use nalgebra::Point3;

/// The triplets of each split, as frame indices.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Splits {
    /// Training triplets with sources at centre -/+ 1.
    pub train_stride_1: Vec<Triplet>,
    /// Training triplets with sources at centre -/+ 2.
    pub train_stride_2: Vec<Triplet>,
    /// Validation triplets (stride 1).
    pub val: Vec<Triplet>,
    /// Test triplets (stride 1).
    pub test: Vec<Triplet>,
}

/// Splits the drive through `positions` (camera centres per frame): train first, then
/// val, then test, each a fraction of the travelled distance, with `gap_m` metres (at most
/// a tenth of the route) unused between them; a triplet belongs to a split only if all three frames lie inside it.
pub fn split(positions: &[Point3<f64>], config: &SplitConfig) -> Result<Splits> {
    let distance = travelled_distance(positions)?;
    let total = distance.last().copied().unwrap_or(0.0);
    let keyframes = keyframes_by_distance(positions, config.min_keyframe_distance)?;
    let train_end = total * (1.0 - config.val_fraction - config.test_fraction);
    let val_end = total * (1.0 - config.test_fraction);
    // Short drives keep all three splits: a gap is at most a tenth of the route.
    let half_gap = config.gap_m.min(0.1 * total) / 2.0;
    let ranges = [
        (f64::NEG_INFINITY, train_end - half_gap),
        (train_end + half_gap, val_end - half_gap),
        (val_end + half_gap, f64::INFINITY),
    ];
    let n = positions.len();
    let within = |t: &Triplet, (lo, hi): (f64, f64)| {
        [t.previous, t.centre, t.next].iter().all(|&i| distance[i] >= lo && distance[i] <= hi)
    };
    let pick = |stride: usize, range: (f64, f64)| -> Result<Vec<Triplet>> {
        Ok(triplets(&keyframes, n, stride)?.into_iter().filter(|t| within(t, range)).collect())
    };
    let has_val = config.val_fraction > 0.0;
    let has_test = config.test_fraction > 0.0;
    Ok(Splits {
        train_stride_1: pick(1, ranges[0])?,
        train_stride_2: pick(2, ranges[0])?,
        val: if has_val { pick(1, ranges[1])? } else { Vec::new() },
        test: if has_test { pick(1, ranges[2])? } else { Vec::new() },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_are_disjoint_with_gaps() {
        // 1000 frames 0.3 m apart, with a 50-frame stop in the middle.
        let mut x = 0.0;
        let positions: Vec<Point3<f64>> = (0..1000)
            .map(|i| {
                if !(400..450).contains(&i) {
                    x += 0.3;
                }
                Point3::new(x, 0.0, 0.0)
            })
            .collect();
        let config = SplitConfig { val_fraction: 0.1, test_fraction: 0.2, gap_m: 20.0, min_keyframe_distance: 0.5 };
        let s = split(&positions, &config).unwrap();
        let span = |t: &[Triplet]| (t.first().unwrap().previous, t.last().unwrap().next);
        let (train, val, test) = (span(&s.train_stride_1), span(&s.val), span(&s.test));
        let d = |i: usize| positions[i].x;
        assert!(d(val.0) - d(train.1) >= 20.0 - 0.31 && d(test.0) - d(val.1) >= 20.0 - 0.31);
        // Centres are at least 0.5 m apart and none falls in the stop.
        for w in s.train_stride_1.windows(2) {
            assert!(d(w[1].centre) - d(w[0].centre) >= 0.5 - 1e-9);
        }
        assert!(s.train_stride_2.iter().all(|t| t.next - t.centre == 2));
        assert!(!s.test.is_empty() && !s.val.is_empty());
    }
}
