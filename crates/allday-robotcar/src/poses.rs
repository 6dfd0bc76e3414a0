//! Poses: visual odometry (`vo/vo.csv`), the INS (`gps/ins.csv`), RTK (`rtk.csv`) and their
//! interpolation at arbitrary times, in the SDK's actual behaviour or corrected
//! (FORMAT.md §6, §10).
//!
//! Every pose returned is origin-relative: `inv(P(origin)) · P(t)`, which maps points at
//! time `t` into the frame at the origin time, in the pose source's own frame (the vehicle
//! frame for VO, the INS frame for INS and RTK).

use crate::error::{Result, RobotcarError, read_text};
use crate::text::Csv;
use crate::transform::{XyzRpy, matrix_from_xyzrpy, rotation_from_quaternion, sdk_quaternion_from_rotation};
use nalgebra::{Matrix3, Matrix4, Rotation3, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// How poses are interpolated and scans paired with them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum PoseMode {
    /// What the Python SDK computes: a zero-order hold (its floor division makes every
    /// interpolation fraction 0), clamping or index wrap-around outside the samples, VO rows
    /// chained across gaps, and in LiDAR accumulation the scan/pose off-by-one. For
    /// cross-checking against the SDK and regenerating ground truth made with it.
    SdkCompat,
    /// Linear translation and slerp rotation between the two samples around the request,
    /// requests outside the samples rejected, VO never chained across a gap, each scan
    /// paired with its own time. The default.
    #[default]
    Corrected,
}

/// One row of `vo/vo.csv`: the pose of the `source` frame in the `destination` frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VoRow {
    /// Time of the later frame, µs (the row's time for the SDK).
    pub source: i64,
    /// Time of the earlier frame, µs.
    pub destination: i64,
    /// `G_{destination <- source}` as x, y, z, roll, pitch, yaw.
    pub motion: XyzRpy,
    /// The 1-based line in the file.
    pub line: usize,
}

/// A restart of the visual odometry: the row's destination is not the previous row's
/// source, so the motion from `previous_source` to `destination` is missing from the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VoGap {
    /// Index of the row that starts after the gap.
    pub row: usize,
    /// Its 1-based line in the file.
    pub line: usize,
    /// The previous row's source time, µs.
    pub previous_source: i64,
    /// This row's destination time, µs.
    pub destination: i64,
}

impl VoGap {
    /// The span with no odometry, µs (negative when the row overlaps the previous one).
    pub fn missing_us(&self) -> i64 {
        self.destination - self.previous_source
    }
}

/// The VO header (FORMAT.md §6.1).
pub const VO_HEADER: [&str; 8] = ["source_timestamp", "destination_timestamp", "x", "y", "z", "roll", "pitch", "yaw"];

/// A traversal's visual odometry (made by [`VisualOdometry::parse`] or
/// [`VisualOdometry::read`]).
#[derive(Clone, Debug, PartialEq)]
pub struct VisualOdometry {
    /// The rows in file order.
    pub rows: Vec<VoRow>,
    /// The file they came from.
    pub path: PathBuf,
    /// The gap-free segments, chained on first use.
    trajectory: std::sync::OnceLock<VoTrajectory>,
}

impl VisualOdometry {
    /// Reads `vo.csv`.
    pub fn read(path: &Path) -> Result<VisualOdometry> {
        VisualOdometry::parse(&read_text(path)?, path)
    }

    /// Parses `vo.csv` text: the header by name, source times strictly increasing and each
    /// after its destination.
    pub fn parse(text: &str, path: &Path) -> Result<VisualOdometry> {
        let csv = Csv::parse(text, path, &VO_HEADER, false)?;
        let mut rows: Vec<VoRow> = Vec::with_capacity(csv.rows().len());
        for row in csv.rows() {
            let source = csv.timestamp(row, 0)?;
            let destination = csv.timestamp(row, 1)?;
            let mut motion = [0.0; 6];
            for (k, m) in motion.iter_mut().enumerate() {
                *m = csv.float(row, 2 + k)?;
            }
            if source <= destination {
                return Err(csv.error(row.0, format!("source {source} is not after destination {destination}")));
            }
            if let Some(prev) = rows.last()
                && source <= prev.source
            {
                return Err(
                    csv.error(row.0, format!("source {source} is not after the previous row's ({})", prev.source))
                );
            }
            rows.push(VoRow { source, destination, motion, line: row.0 });
        }
        if rows.is_empty() {
            return Err(RobotcarError::parse(path, 2, "no rows after the header"));
        }
        Ok(VisualOdometry { rows, path: path.to_path_buf(), trajectory: std::sync::OnceLock::new() })
    }

    /// Rows whose destination is not the previous row's source (FORMAT.md §6.1: 4 in the
    /// day traversal, 181 at night).
    pub fn gaps(&self) -> Vec<VoGap> {
        self.rows
            .windows(2)
            .enumerate()
            .filter(|(_, w)| w[1].destination != w[0].source)
            .map(|(i, w)| VoGap {
                row: i + 1,
                line: w[1].line,
                previous_source: w[0].source,
                destination: w[1].destination,
            })
            .collect()
    }

    /// The odometry chained into gap-free segments of absolute poses (chained once).
    pub fn trajectory(&self) -> &VoTrajectory {
        self.trajectory.get_or_init(|| {
            let mut segments: Vec<PoseSamples> = Vec::new();
            for (i, row) in self.rows.iter().enumerate() {
                match segments.last_mut() {
                    Some(seg) if i > 0 && row.destination == self.rows[i - 1].source => seg.chain(row),
                    _ => {
                        let mut seg = PoseSamples::start(row.destination);
                        seg.chain(row);
                        segments.push(seg);
                    }
                }
            }
            VoTrajectory { segments }
        })
    }

    /// The whole file chained as the SDK chains it (every row onto the previous one, gaps
    /// included), from the identity at the first row's destination.
    pub fn sdk_chain(&self) -> PoseSamples {
        let mut chain = PoseSamples::start(self.rows.first().map_or(0, |r| r.destination));
        for row in &self.rows {
            chain.chain(row);
        }
        chain
    }

    /// `inv(P(origin)) · P(t)` for each request, as `interpolate_vo_poses` of the SDK computes
    /// it (`SdkCompat`), or by true interpolation within one gap-free segment (`Corrected`).
    pub fn relative_poses(&self, requests: &[i64], origin: i64, mode: PoseMode) -> Result<Vec<Matrix4<f64>>> {
        match mode {
            PoseMode::SdkCompat => {
                let lower = requests.iter().fold(origin, |a, &b| a.min(b));
                let upper = requests.iter().fold(origin, |a, &b| a.max(b));
                let mut samples = PoseSamples::start(0);
                for row in &self.rows {
                    if row.source < lower {
                        samples.timestamps[0] = row.source;
                        continue;
                    }
                    samples.chain(row);
                    if row.source >= upper {
                        break;
                    }
                }
                samples.sdk_interpolate(requests, origin)
            }
            PoseMode::Corrected => self.trajectory().relative_poses(requests, origin),
        }
    }
}

/// Absolute poses at strictly increasing times.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseSamples {
    /// Sample times, µs.
    pub timestamps: Vec<i64>,
    /// The pose at each time.
    pub poses: Vec<Matrix4<f64>>,
}

/// `[R | t - t0]`: the pose with `t0` subtracted from its translation (f64 conditioning for
/// UTM coordinates of 5.7e6 m, FORMAT.md §6.7).
fn shifted(m: &Matrix4<f64>, t0: &Vector3<f64>) -> (Matrix3<f64>, Vector3<f64>) {
    (m.fixed_view::<3, 3>(0, 0).into_owned(), Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]) - t0)
}

fn compose(r0_inv: &Matrix3<f64>, r: &Matrix3<f64>, t: &Vector3<f64>) -> Matrix4<f64> {
    let mut out = Matrix4::identity();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&(r0_inv * r));
    out.fixed_view_mut::<3, 1>(0, 3).copy_from(&(r0_inv * t));
    out
}

impl PoseSamples {
    /// The identity at `t`.
    fn start(t: i64) -> PoseSamples {
        PoseSamples { timestamps: vec![t], poses: vec![Matrix4::identity()] }
    }

    /// Appends the pose at `row.source`: the last pose times the row's motion.
    fn chain(&mut self, row: &VoRow) {
        let last = self.poses.last().copied().unwrap_or_else(Matrix4::identity);
        self.timestamps.push(row.source);
        self.poses.push(last * matrix_from_xyzrpy(&row.motion));
    }

    fn check_increasing(&self) -> Result<()> {
        if self.timestamps.is_empty() || self.timestamps.len() != self.poses.len() {
            return Err(RobotcarError::invalid(
                "poses",
                format!("{} sample times for {} poses (at least one of each)", self.timestamps.len(), self.poses.len()),
            ));
        }
        if let Some(w) = self.timestamps.windows(2).find(|w| w[1] <= w[0]) {
            return Err(RobotcarError::invalid(
                "poses",
                format!("sample times not increasing: {} then {}", w[0], w[1]),
            ));
        }
        Ok(())
    }

    /// The SDK's `interpolate_poses`, literally: floor-divided fractions (a zero-order hold),
    /// upper index clamped to the last sample, a lower index of -1 wrapping to the last
    /// sample, the unnormalised quaternion blend, and a general inverse of the origin pose.
    pub fn sdk_interpolate(&self, requests: &[i64], origin: i64) -> Result<Vec<Matrix4<f64>>> {
        self.check_increasing()?;
        let n = self.timestamps.len() as i64;
        let quaternions: Vec<[f64; 4]> =
            self.poses.iter().map(|p| sdk_quaternion_from_rotation(&p.fixed_view::<3, 3>(0, 0).into_owned())).collect();
        let t0 = {
            let p = &self.poses[0];
            Vector3::new(p[(0, 3)], p[(1, 3)], p[(2, 3)])
        };
        let at = |t: i64| -> (Matrix3<f64>, Vector3<f64>) {
            let upper_raw = self.timestamps.partition_point(|&s| s <= t) as i64;
            let lower = (upper_raw - 1).rem_euclid(n) as usize;
            let upper = upper_raw.min(n - 1) as usize;
            let den = self.timestamps[upper] - self.timestamps[lower];
            let f = if den == 0 { 0.0 } else { (t - self.timestamps[lower]).div_euclid(den) as f64 };
            let (ql, qu) = (quaternions[lower], quaternions[upper]);
            let d: f64 = (0..4).map(|k| ql[k] * qu[k]).sum();
            let (s0, mut s1) = if d >= 1.0 {
                (1.0 - f, f)
            } else {
                let theta = d.abs().acos();
                (((1.0 - f) * theta).sin() / theta.sin(), (f * theta).sin() / theta.sin())
            };
            if d < 0.0 {
                s1 = -s1;
            }
            let q = [0, 1, 2, 3].map(|k| s0 * ql[k] + s1 * qu[k]);
            let (_, pl) = shifted(&self.poses[lower], &t0);
            let (_, pu) = shifted(&self.poses[upper], &t0);
            (rotation_from_quaternion(&q), pl * (1.0 - f) + pu * f)
        };
        let (r0, p0) = at(origin);
        let r0_inv = r0
            .try_inverse()
            .ok_or(RobotcarError::NoPose { timestamp: origin, reason: "singular origin pose".into() })?;
        Ok(requests
            .iter()
            .map(|&t| {
                let (r, p) = at(t);
                compose(&r0_inv, &r, &(p - p0))
            })
            .collect())
    }

    /// Whether `t` lies within the samples (inclusive).
    pub fn covers(&self, t: i64) -> bool {
        matches!((self.timestamps.first(), self.timestamps.last()), (Some(&a), Some(&b)) if a <= t && t <= b)
    }

    /// The pose at `t` by linear translation and normalised slerp rotation, translation
    /// relative to `t0`; errors outside the samples.
    fn interpolate_at(&self, t: i64, t0: &Vector3<f64>) -> Result<(UnitQuaternion<f64>, Vector3<f64>)> {
        if !self.covers(t) {
            return Err(RobotcarError::NoPose {
                timestamp: t,
                reason: format!(
                    "outside the pose samples [{}, {}]",
                    self.timestamps.first().copied().unwrap_or(0),
                    self.timestamps.last().copied().unwrap_or(0)
                ),
            });
        }
        let upper = self.timestamps.partition_point(|&s| s < t).max(1).min(self.timestamps.len() - 1);
        let lower = upper.saturating_sub(1);
        let (rl, pl) = shifted(&self.poses[lower], t0);
        let (ru, pu) = shifted(&self.poses[upper], t0);
        let den = (self.timestamps[upper] - self.timestamps[lower]) as f64;
        let f = if den > 0.0 { (t - self.timestamps[lower]) as f64 / den } else { 0.0 };
        let ql = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&rl));
        let qu = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&ru));
        let q = ql.try_slerp(&qu, f, 1e-12).unwrap_or(if f < 0.5 { ql } else { qu });
        Ok((q, pl * (1.0 - f) + pu * f))
    }

    /// `inv(P(origin)) · P(t)` by true interpolation; requests outside the samples are errors.
    pub fn relative_poses(&self, requests: &[i64], origin: i64) -> Result<Vec<Matrix4<f64>>> {
        self.check_increasing()?;
        let t0 = {
            let p = &self.poses[0];
            Vector3::new(p[(0, 3)], p[(1, 3)], p[(2, 3)])
        };
        let (q0, p0) = self.interpolate_at(origin, &t0)?;
        let r0_inv = q0.inverse().to_rotation_matrix().into_inner();
        requests
            .iter()
            .map(|&t| {
                let (q, p) = self.interpolate_at(t, &t0)?;
                Ok(compose(&r0_inv, &q.to_rotation_matrix().into_inner(), &(p - p0)))
            })
            .collect()
    }
}

/// Visual odometry chained into gap-free segments.
#[derive(Clone, Debug, PartialEq)]
pub struct VoTrajectory {
    /// Each segment's poses, the first one the identity at the first row's destination.
    pub segments: Vec<PoseSamples>,
}

impl VoTrajectory {
    /// The segment holding `t`.
    pub fn segment_of(&self, t: i64) -> Option<usize> {
        self.segments.iter().position(|s| s.covers(t))
    }

    /// `inv(P(origin)) · P(t)` by true interpolation; every request must lie in the
    /// origin's gap-free segment.
    pub fn relative_poses(&self, requests: &[i64], origin: i64) -> Result<Vec<Matrix4<f64>>> {
        let s = self.segment_of(origin).ok_or_else(|| RobotcarError::NoPose {
            timestamp: origin,
            reason: "the origin is not covered by the visual odometry".into(),
        })?;
        let seg = &self.segments[s];
        if let Some(&t) = requests.iter().find(|&&t| !seg.covers(t)) {
            return Err(RobotcarError::NoPose {
                timestamp: t,
                reason: format!(
                    "not in the VO segment of the origin {origin} ([{}, {}]); VO gaps are never bridged",
                    seg.timestamps[0],
                    seg.timestamps[seg.timestamps.len() - 1]
                ),
            });
        }
        seg.relative_poses(requests, origin)
    }
}

/// One INS or RTK sample: the INS body frame in local NED (x north, y east, z down).
#[derive(Clone, Debug, PartialEq)]
pub struct InsSample {
    /// µs.
    pub timestamp: i64,
    /// UTM northing, m.
    pub northing: f64,
    /// UTM easting, m.
    pub easting: f64,
    /// Down (= -altitude), m.
    pub down: f64,
    /// Roll, rad.
    pub roll: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Yaw, rad.
    pub yaw: f64,
    /// The solution status (`INS_SOLUTION_GOOD`, ...; empty for RTK).
    pub status: String,
}

impl InsSample {
    /// The SDK's pose `T(northing, easting, down, roll, pitch, yaw)`.
    pub fn pose(&self) -> Matrix4<f64> {
        matrix_from_xyzrpy(&[self.northing, self.easting, self.down, self.roll, self.pitch, self.yaw])
    }
}

/// The `gps/ins.csv` header (FORMAT.md §6.2).
pub const INS_HEADER: [&str; 15] = [
    "timestamp",
    "ins_status",
    "latitude",
    "longitude",
    "altitude",
    "northing",
    "easting",
    "down",
    "utm_zone",
    "velocity_north",
    "velocity_east",
    "velocity_down",
    "roll",
    "pitch",
    "yaw",
];

/// The first 14 columns of `rtk.csv` (FORMAT.md §6.4; MATLAB's 23-column variant has more after them).
pub const RTK_HEADER: [&str; 14] = [
    "timestamp",
    "latitude",
    "longitude",
    "altitude",
    "northing",
    "easting",
    "down",
    "utm_zone",
    "velocity_north",
    "velocity_east",
    "velocity_down",
    "roll",
    "pitch",
    "yaw",
];

/// An INS or RTK log.
#[derive(Clone, Debug, PartialEq)]
pub struct InsLog {
    /// Samples in file order (strictly increasing times).
    pub samples: Vec<InsSample>,
}

impl InsLog {
    /// Reads `gps/ins.csv`.
    pub fn read_ins(path: &Path) -> Result<InsLog> {
        InsLog::parse_ins(&read_text(path)?, path)
    }

    /// Reads `rtk.csv`.
    pub fn read_rtk(path: &Path) -> Result<InsLog> {
        InsLog::parse_rtk(&read_text(path)?, path)
    }

    /// Parses `ins.csv` text.
    pub fn parse_ins(text: &str, path: &Path) -> Result<InsLog> {
        InsLog::parse(text, path, &INS_HEADER, false, [5, 6, 7, 12, 13, 14], Some(1))
    }

    /// Parses `rtk.csv` text.
    pub fn parse_rtk(text: &str, path: &Path) -> Result<InsLog> {
        InsLog::parse(text, path, &RTK_HEADER, true, [4, 5, 6, 11, 12, 13], None)
    }

    fn parse(
        text: &str,
        path: &Path,
        header: &[&str],
        extra: bool,
        cols: [usize; 6],
        status: Option<usize>,
    ) -> Result<InsLog> {
        let csv = Csv::parse(text, path, header, extra)?;
        let mut samples: Vec<InsSample> = Vec::with_capacity(csv.rows().len());
        for row in csv.rows() {
            let timestamp = csv.timestamp(row, 0)?;
            let mut v = [0.0; 6];
            for (k, &c) in cols.iter().enumerate() {
                v[k] = csv.float(row, c)?;
            }
            let [northing, easting, down, roll, pitch, yaw] = v;
            if let Some(prev) = samples.last()
                && timestamp <= prev.timestamp
            {
                return Err(csv.error(
                    row.0,
                    format!("timestamp {timestamp} is not after the previous one ({})", prev.timestamp),
                ));
            }
            let status = status.map(|c| row.1[c].to_string()).unwrap_or_default();
            samples.push(InsSample { timestamp, northing, easting, down, roll, pitch, yaw, status });
        }
        if samples.is_empty() {
            return Err(RobotcarError::parse(path, 2, "no rows after the header"));
        }
        Ok(InsLog { samples })
    }

    /// All samples as absolute poses.
    pub fn pose_samples(&self) -> PoseSamples {
        PoseSamples {
            timestamps: self.samples.iter().map(|s| s.timestamp).collect(),
            poses: self.samples.iter().map(InsSample::pose).collect(),
        }
    }

    /// `inv(P(origin)) · P(t)` of the INS frame, as the SDK's `interpolate_ins_poses`
    /// (`SdkCompat`: rows up to the first at or after the last request) or interpolated.
    pub fn relative_poses(&self, requests: &[i64], origin: i64, mode: PoseMode) -> Result<Vec<Matrix4<f64>>> {
        match mode {
            PoseMode::SdkCompat => {
                let upper = requests.iter().fold(origin, |a, &b| a.max(b));
                let end = self.samples.iter().position(|s| s.timestamp >= upper).map_or(self.samples.len(), |i| i + 1);
                let loaded = &self.samples[..end];
                let samples = PoseSamples {
                    timestamps: loaded.iter().map(|s| s.timestamp).collect(),
                    poses: loaded.iter().map(InsSample::pose).collect(),
                };
                samples.sdk_interpolate(requests, origin)
            }
            PoseMode::Corrected => self.pose_samples().relative_poses(requests, origin),
        }
    }
}

/// One fix of `gps/gps.csv` (FORMAT.md §6.3; the SDK does not use this file).
#[derive(Clone, Debug, PartialEq)]
pub struct GpsFix {
    /// µs.
    pub timestamp: i64,
    /// Satellites in view.
    pub num_satellites: u32,
    /// Degrees.
    pub latitude: f64,
    /// Degrees.
    pub longitude: f64,
    /// Metres.
    pub altitude: f64,
    /// UTM northing, m.
    pub northing: f64,
    /// UTM easting, m.
    pub easting: f64,
    /// Down (= -altitude), m.
    pub down: f64,
    /// Horizontal sigma (the larger of latitude and longitude sigma), m.
    pub sigma: f64,
}

/// The `gps/gps.csv` header.
pub const GPS_HEADER: [&str; 12] = [
    "timestamp",
    "num_satellites",
    "latitude",
    "longitude",
    "altitude",
    "latitude_sigma",
    "longitude_sigma",
    "altitude_sigma",
    "northing",
    "easting",
    "down",
    "utm_zone",
];

/// Parses `gps/gps.csv` text.
pub fn parse_gps(text: &str, path: &Path) -> Result<Vec<GpsFix>> {
    let csv = Csv::parse(text, path, &GPS_HEADER, false)?;
    let mut out: Vec<GpsFix> = Vec::with_capacity(csv.rows().len());
    for row in csv.rows() {
        let timestamp = csv.timestamp(row, 0)?;
        let num_satellites = row.1[1]
            .parse::<u32>()
            .map_err(|_| csv.error(row.0, format!("column `num_satellites`: `{}` is not a count", row.1[1])))?;
        if let Some(prev) = out.last()
            && timestamp <= prev.timestamp
        {
            return Err(
                csv.error(row.0, format!("timestamp {timestamp} is not after the previous one ({})", prev.timestamp))
            );
        }
        out.push(GpsFix {
            timestamp,
            num_satellites,
            latitude: csv.float(row, 2)?,
            longitude: csv.float(row, 3)?,
            altitude: csv.float(row, 4)?,
            sigma: csv.float(row, 5)?.max(csv.float(row, 6)?),
            northing: csv.float(row, 8)?,
            easting: csv.float(row, 9)?,
            down: csv.float(row, 10)?,
        });
    }
    if out.is_empty() {
        return Err(RobotcarError::parse(path, 2, "no rows after the header"));
    }
    Ok(out)
}

/// The GPS (northing, easting) at `t`, linear between the fixes around it; `None` outside them.
pub fn gps_position_at(gps: &[GpsFix], t: i64) -> Option<(f64, f64)> {
    let i = gps.partition_point(|g| g.timestamp <= t);
    if i == gps.len() {
        // At or after the last fix: only its own time is covered.
        return gps.last().filter(|g| g.timestamp == t).map(|g| (g.northing, g.easting));
    }
    if i == 0 {
        return None;
    }
    let (a, b) = (&gps[i - 1], &gps[i]);
    let f = (t - a.timestamp) as f64 / (b.timestamp - a.timestamp) as f64;
    Some((a.northing + f * (b.northing - a.northing), a.easting + f * (b.easting - a.easting)))
}

/// Reads `gps/gps.csv`.
pub fn read_gps(path: &Path) -> Result<Vec<GpsFix>> {
    parse_gps(&read_text(path)?, path)
}
