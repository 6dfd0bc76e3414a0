//! How far chained visual odometry drifts from GPS: the VO track aligned to the GPS track in
//! 2-D (rotation + translation, least squares), then the residuals.

use crate::error::{Result, RobotcarError};
use crate::poses::{GpsFix, PoseSamples, VisualOdometry, gps_position_at};
use nalgebra::Vector2;

/// The drift of one chained track.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackDrift {
    /// First and last VO time of the track, µs.
    pub span: (i64, i64),
    /// Length travelled by VO, m.
    pub length_m: f64,
    /// VO samples compared (those within the GPS fixes' time range).
    pub samples: usize,
    /// RMS horizontal distance to GPS after alignment, m.
    pub rmse_m: f64,
    /// Largest distance after alignment, m.
    pub max_m: f64,
    /// Distance at the track's end after alignment, m.
    pub end_m: f64,
}

/// VO drift against GPS for a whole traversal.
#[derive(Clone, Debug, PartialEq)]
pub struct DriftReport {
    /// The whole file chained as the SDK does (rows chained across gaps).
    pub sdk_chain: TrackDrift,
    /// That chain's positions after the alignment, as (easting, northing) relative to the
    /// first GPS fix compared (for plotting).
    pub sdk_chain_track: Vec<(f64, f64)>,
    /// The GPS positions it was compared with, in the same frame.
    pub gps_track: Vec<(f64, f64)>,
    /// Each gap-free segment, aligned on its own (segments shorter than 50 m are left out).
    pub segments: Vec<TrackDrift>,
}

/// (easting, northing) points, metres, relative to a track's first GPS fix.
type Track2d = Vec<(f64, f64)>;

/// Aligns `track` (VO x, y) to `gps` positions in 2-D and measures the residuals; also
/// returns the aligned VO and the GPS positions.
fn track_drift(samples: &PoseSamples, gps: &[GpsFix]) -> Option<(TrackDrift, Track2d, Track2d)> {
    let mut pairs = Vec::new();
    let mut length = 0.0;
    for (k, (t, p)) in samples.timestamps.iter().zip(&samples.poses).enumerate() {
        if k > 0 {
            let q = &samples.poses[k - 1];
            length += Vector2::new(p[(0, 3)] - q[(0, 3)], p[(1, 3)] - q[(1, 3)]).norm();
        }
        if let Some((n, e)) = gps_position_at(gps, *t) {
            pairs.push((Vector2::new(p[(0, 3)], p[(1, 3)]), Vector2::new(n, e)));
        }
    }
    if pairs.len() < 3 {
        return None;
    }
    let n = pairs.len() as f64;
    let (pc, gc) = pairs.iter().fold((Vector2::zeros(), Vector2::zeros()), |(a, b), (p, g)| (a + p, b + g));
    let (pc, gc) = (pc / n, gc / n);
    let (mut s_cos, mut s_sin) = (0.0, 0.0);
    for (p, g) in &pairs {
        let (p, g) = (p - pc, g - gc);
        s_cos += p.x * g.x + p.y * g.y;
        s_sin += p.x * g.y - p.y * g.x;
    }
    let theta = s_sin.atan2(s_cos);
    let rot = nalgebra::Rotation2::new(theta);
    let aligned: Vec<Vector2<f64>> = pairs.iter().map(|(p, _)| rot * (p - pc) + gc).collect();
    let residuals: Vec<f64> = aligned.iter().zip(&pairs).map(|(a, (_, g))| (a - g).norm()).collect();
    let origin = pairs[0].1;
    let en = |v: &Vector2<f64>| (v.y - origin.y, v.x - origin.x);
    let drift = TrackDrift {
        span: (samples.timestamps[0], samples.timestamps[samples.timestamps.len() - 1]),
        length_m: length,
        samples: pairs.len(),
        rmse_m: (residuals.iter().map(|r| r * r).sum::<f64>() / n).sqrt(),
        max_m: residuals.iter().copied().fold(0.0, f64::max),
        end_m: residuals[residuals.len() - 1],
    };
    Some((drift, aligned.iter().map(en).collect(), pairs.iter().map(|(_, g)| en(g)).collect()))
}

/// Chains `vo` (whole file as the SDK, and per gap-free segment) and compares it with `gps`.
pub fn vo_drift(vo: &VisualOdometry, gps: &[GpsFix]) -> Result<DriftReport> {
    if vo.rows.is_empty() {
        return Err(RobotcarError::invalid("vo", "no rows"));
    }
    let chain = vo.sdk_chain();
    let (sdk_chain, sdk_chain_track, gps_track) = track_drift(&chain, gps).ok_or_else(|| {
        RobotcarError::invalid("gps", "fewer than 3 VO samples fall within the GPS fixes' time range")
    })?;
    let segments = vo
        .trajectory()
        .segments
        .iter()
        .filter_map(|s| track_drift(s, gps))
        .map(|t| t.0)
        .filter(|d| d.length_m >= 50.0)
        .collect();
    Ok(DriftReport { sdk_chain, sdk_chain_track, gps_track, segments })
}
