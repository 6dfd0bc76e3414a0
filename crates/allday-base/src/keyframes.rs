//! Keyframe and triplet selection by travelled distance, shared by the synthetic and the
//! RobotCar splits.
//!
//! A keyframe is a frame at least `min_distance` metres of travel after the previous
//! keyframe (the first frame is one), so a stationary car yields no keyframes. A triplet's
//! sources are the raw frames `centre - stride` and `centre + stride`, as in the paper's
//! split files (62.5 ms apart at stride 1 at 16 Hz).

use crate::error::{BaseError, Result};
use nalgebra::Point3;

/// A training sample: the centre (target) frame and its two source frames, as frame indices.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Triplet {
    /// The frame before the centre (`centre - stride`).
    pub previous: usize,
    /// The target frame.
    pub centre: usize,
    /// The frame after the centre (`centre + stride`).
    pub next: usize,
}

/// Cumulative distance travelled along `positions`, starting at 0 for the first one.
pub fn travelled_distance(positions: &[Point3<f64>]) -> Result<Vec<f64>> {
    let mut out = Vec::with_capacity(positions.len());
    let mut total = 0.0;
    for (i, p) in positions.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return Err(BaseError::invalid("positions", format!("position {i} is not finite: {p}")));
        }
        if i > 0 {
            total += (p - positions[i - 1]).norm();
        }
        out.push(total);
    }
    Ok(out)
}

/// Indices of the keyframes: the first frame, then each frame whose travelled distance since
/// the last keyframe is at least `min_distance` metres.
pub fn keyframes_by_distance(positions: &[Point3<f64>], min_distance: f64) -> Result<Vec<usize>> {
    if !(min_distance.is_finite() && min_distance >= 0.0) {
        return Err(BaseError::invalid("min_distance", format!("must be finite and >= 0, got {min_distance}")));
    }
    let distance = travelled_distance(positions)?;
    let mut keyframes = Vec::new();
    let mut last = f64::NEG_INFINITY;
    for (i, &d) in distance.iter().enumerate() {
        if d - last >= min_distance {
            keyframes.push(i);
            last = d;
        }
    }
    Ok(keyframes)
}

/// Triplets centred on `keyframes` with sources at `centre -/+ stride`; centres whose sources
/// fall outside `0..num_frames` are dropped.
pub fn triplets(keyframes: &[usize], num_frames: usize, stride: usize) -> Result<Vec<Triplet>> {
    if stride == 0 {
        return Err(BaseError::invalid("stride", "must be at least 1"));
    }
    Ok(keyframes
        .iter()
        .filter(|&&c| c >= stride && c + stride < num_frames)
        .map(|&c| Triplet { previous: c - stride, centre: c, next: c + stride })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(xs: &[f64]) -> Vec<Point3<f64>> {
        xs.iter().map(|&x| Point3::new(x, 0.0, 0.0)).collect()
    }

    #[test]
    fn keyframes_skip_stationary_frames() {
        let p = line(&[0.0, 0.2, 0.2, 0.2, 0.6, 0.9, 1.2, 1.2, 1.7]);
        // Travelled: 0, .2, .2, .2, .6, .9, 1.2, 1.2, 1.7 -> keyframes at 0, .6, 1.2, 1.7.
        assert_eq!(keyframes_by_distance(&p, 0.5).unwrap(), vec![0, 4, 6, 8]);
        assert_eq!(keyframes_by_distance(&p, 0.0).unwrap(), (0..9).collect::<Vec<_>>());
    }

    #[test]
    fn triplets_keep_sources_in_range() {
        let t = triplets(&[0, 1, 4, 8], 9, 1).unwrap();
        assert_eq!(t, vec![Triplet { previous: 0, centre: 1, next: 2 }, Triplet { previous: 3, centre: 4, next: 5 }]);
        let t2 = triplets(&[0, 1, 4, 8], 9, 2).unwrap();
        assert_eq!(t2, vec![Triplet { previous: 2, centre: 4, next: 6 }]);
        assert!(triplets(&[1], 3, 0).is_err());
    }

    #[test]
    fn non_finite_positions_are_rejected() {
        let p = vec![Point3::new(0.0, 0.0, 0.0), Point3::new(f64::NAN, 0.0, 0.0)];
        let err = keyframes_by_distance(&p, 0.5).unwrap_err().to_string();
        assert!(err.contains("position 1"), "{err}");
    }
}
