//! The paper's splits: the authors' geographic rule, keyframes and triplets (shared with
//! `allday-synth` through `allday_base::keyframes`), the 2 m test sub-sampling, and the
//! authors' own split files, shipped with this crate (MIT, AllDay-DeMoN; see
//! `data/splits/LICENSE-AllDay-DeMoN`).

use crate::error::{Result, RobotcarError};
use crate::poses::{GpsFix, InsLog, VisualOdometry, gps_position_at};
use crate::text::{TimestampEntry, parse_timestamp, parse_timestamps};
use allday_base::{keyframes_by_distance, travelled_distance, triplets};
use nalgebra::Point3;
use std::path::Path;

/// The paper's day traversal.
pub const DAY_TRAVERSAL: &str = "2014-12-09-13-21-02";
/// The paper's night traversal.
pub const NIGHT_TRAVERSAL: &str = "2014-12-16-18-44-24";

const SPLIT_FILES: &[(&str, &str)] = &[
    ("2014-12-09-13-21-02_test", include_str!("../data/splits/2014-12-09-13-21-02_test.txt")),
    ("2014-12-09-13-21-02_train_stride_1", include_str!("../data/splits/2014-12-09-13-21-02_train_stride_1.txt")),
    ("2014-12-09-13-21-02_train_stride_2", include_str!("../data/splits/2014-12-09-13-21-02_train_stride_2.txt")),
    ("2014-12-16-18-44-24_test", include_str!("../data/splits/2014-12-16-18-44-24_test.txt")),
    ("2014-12-16-18-44-24_train_stride_1", include_str!("../data/splits/2014-12-16-18-44-24_train_stride_1.txt")),
    ("2014-12-16-18-44-24_train_stride_2", include_str!("../data/splits/2014-12-16-18-44-24_train_stride_2.txt")),
];

fn shipped(name: &str) -> Result<&'static str> {
    SPLIT_FILES.iter().find(|(n, _)| *n == name).map(|(_, t)| *t).ok_or_else(|| {
        RobotcarError::invalid(
            "traversal",
            format!("no shipped split `{name}`: the paper's traversals are {DAY_TRAVERSAL} (day) and {NIGHT_TRAVERSAL} (night)"),
        )
    })
}

/// The paper's test frames of `traversal` (`timestamp chunk` lines).
pub fn paper_test_frames(traversal: &str) -> Result<Vec<TimestampEntry>> {
    let name = format!("{traversal}_test");
    parse_timestamps(shipped(&name)?, Path::new(&format!("data/splits/{name}.txt")))
}

/// The paper's training triplets of `traversal` at `stride` 1 or 2.
pub fn paper_train_triplets(traversal: &str, stride: usize) -> Result<Vec<[i64; 3]>> {
    let name = format!("{traversal}_train_stride_{stride}");
    parse_triplets(shipped(&name)?, Path::new(&format!("data/splits/{name}.txt")))
}

/// Parses a triplet file: `previous centre next` stereo timestamps per line, increasing within a line.
pub fn parse_triplets(text: &str, path: &Path) -> Result<Vec<[i64; 3]>> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        if fields.len() != 3 {
            return Err(RobotcarError::parse(
                path,
                i + 1,
                format!("expected `previous centre next`, found {} fields", fields.len()),
            ));
        }
        let mut t = [0i64; 3];
        for (k, name) in ["previous", "centre", "next"].into_iter().enumerate() {
            t[k] = parse_timestamp(fields[k], path, i + 1, name)?;
        }
        if !(t[0] < t[1] && t[1] < t[2]) {
            return Err(RobotcarError::parse(path, i + 1, "timestamps of a triplet must increase"));
        }
        out.push(t);
    }
    Ok(out)
}

/// Which split a position falls in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Region {
    /// Outside both grown squares.
    Train,
    /// Inside the validation square (shrunk by the inner margin).
    Val,
    /// Inside the test square (shrunk by the inner margin).
    Test,
    /// The buffer between: in no split.
    Buffer,
}

/// The authors' geographic rule (their `getOxSplits.py`, as described in
/// shared/robotcar/README.md): two axis-aligned UTM squares, val and test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeographicRule {
    /// Validation square centre (northing, easting), m.
    pub val_centre: (f64, f64),
    /// Its half-size, m.
    pub val_half: f64,
    /// Test square centre (northing, easting), m.
    pub test_centre: (f64, f64),
    /// Its half-size, m.
    pub test_half: f64,
    /// Val/test keep frames within half-size minus this.
    pub inner_margin: f64,
    /// Train keeps frames outside both half-sizes plus this.
    pub outer_margin: f64,
}

impl Default for GeographicRule {
    fn default() -> Self {
        GeographicRule {
            val_centre: (5735158.209064, 619861.387519),
            val_half: 150.0,
            test_centre: (5734776.164594, 619832.666353),
            test_half: 260.0,
            inner_margin: 10.0,
            outer_margin: 30.0,
        }
    }
}

impl GeographicRule {
    /// The region of a UTM position.
    pub fn classify(&self, northing: f64, easting: f64) -> Region {
        let within = |c: (f64, f64), half: f64| (northing - c.0).abs() <= half && (easting - c.1).abs() <= half;
        if within(self.test_centre, self.test_half - self.inner_margin) {
            Region::Test
        } else if within(self.val_centre, self.val_half - self.inner_margin) {
            Region::Val
        } else if !within(self.val_centre, self.val_half + self.outer_margin)
            && !within(self.test_centre, self.test_half + self.outer_margin)
        {
            Region::Train
        } else {
            Region::Buffer
        }
    }
}

/// Per-frame positions for rebuilding splits: `travel` for travelled distance (smooth),
/// `utm` (northing, easting) for the geographic rule.
#[derive(Clone, Debug, PartialEq)]
pub struct FramePositions {
    /// Position per frame for travelled distance, m.
    pub travel: Vec<Point3<f64>>,
    /// (northing, easting) per frame, m.
    pub utm: Vec<(f64, f64)>,
}

impl FramePositions {
    /// The authors' choice: each frame takes the nearest INS sample's northing, easting, down.
    pub fn from_ins_nearest(frames: &[i64], ins: &InsLog) -> Result<FramePositions> {
        let s = &ins.samples;
        if s.is_empty() {
            return Err(RobotcarError::invalid("ins", "no INS samples"));
        }
        let nearest = |t: i64| {
            let i = s.partition_point(|x| x.timestamp < t);
            let (a, b) = (i.saturating_sub(1), i.min(s.len() - 1));
            if (s[a].timestamp - t).abs() <= (s[b].timestamp - t).abs() { &s[a] } else { &s[b] }
        };
        let picked: Vec<_> = frames.iter().map(|&t| nearest(t)).collect();
        Ok(FramePositions {
            travel: picked.iter().map(|x| Point3::new(x.northing, x.easting, x.down)).collect(),
            utm: picked.iter().map(|x| (x.northing, x.easting)).collect(),
        })
    }

    /// Without `ins.csv`: travelled distance from VO chained over the whole file (as the SDK
    /// chains it; a frame takes the latest VO sample at or before it) and UTM positions from
    /// `gps.csv` interpolated linearly at the frame time (clamped at the ends).
    pub fn from_vo_and_gps(frames: &[i64], vo: &VisualOdometry, gps: &[GpsFix]) -> Result<FramePositions> {
        if gps.is_empty() {
            return Err(RobotcarError::invalid("gps", "no GPS fixes"));
        }
        if vo.rows.is_empty() {
            return Err(RobotcarError::invalid("vo", "no rows"));
        }
        let chain = vo.sdk_chain();
        let travel = frames
            .iter()
            .map(|&t| {
                let k = chain.timestamps.partition_point(|&s| s <= t).saturating_sub(1);
                let m = &chain.poses[k];
                Point3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)])
            })
            .collect();
        // Clamped to the first / last fix outside the fixes' span.
        let (first, last) = (&gps[0], &gps[gps.len() - 1]);
        let utm = frames
            .iter()
            .map(|&t| {
                gps_position_at(gps, t).unwrap_or(if t < first.timestamp {
                    (first.northing, first.easting)
                } else {
                    (last.northing, last.easting)
                })
            })
            .collect();
        Ok(FramePositions { travel, utm })
    }
}

/// Splits rebuilt from per-frame positions.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RebuiltSplits {
    /// Training triplets (timestamps).
    pub train: Vec<[i64; 3]>,
    /// Validation triplets.
    pub val: Vec<[i64; 3]>,
    /// Test triplets.
    pub test: Vec<[i64; 3]>,
    /// Test frames sub-sampled to the test spacing (the depth test list).
    pub test_frames: Vec<i64>,
}

/// Rebuilds the splits of one traversal from its frames' positions. Keyframes are `min_keyframe_m` apart (0.5), triplets at `stride`, and test centres
/// are thinned to `test_spacing_m` (2) of travel.
pub fn rebuild_splits(
    timestamps: &[i64],
    positions: &FramePositions,
    rule: &GeographicRule,
    stride: usize,
    min_keyframe_m: f64,
    test_spacing_m: f64,
) -> Result<RebuiltSplits> {
    let (travel, utm) = (&positions.travel, &positions.utm);
    if travel.len() != timestamps.len() || utm.len() != timestamps.len() {
        return Err(RobotcarError::invalid(
            "positions",
            format!("{} frames, {} travel positions, {} UTM positions", timestamps.len(), travel.len(), utm.len()),
        ));
    }
    let keyframes = keyframes_by_distance(travel, min_keyframe_m)?;
    let distance = travelled_distance(travel)?;
    let mut out = RebuiltSplits::default();
    let mut last_test = f64::NEG_INFINITY;
    for t in triplets(&keyframes, timestamps.len(), stride)? {
        let triple = [timestamps[t.previous], timestamps[t.centre], timestamps[t.next]];
        let (n, e) = utm[t.centre];
        match rule.classify(n, e) {
            Region::Train => out.train.push(triple),
            Region::Val => out.val.push(triple),
            Region::Test => {
                out.test.push(triple);
                if distance[t.centre] - last_test >= test_spacing_m {
                    out.test_frames.push(triple[1]);
                    last_test = distance[t.centre];
                }
            }
            Region::Buffer => {}
        }
    }
    Ok(out)
}

/// How a rebuilt frame list compares with a reference list.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Overlap {
    /// Frames in the reference.
    pub reference: usize,
    /// Frames rebuilt.
    pub rebuilt: usize,
    /// Reference frames also rebuilt exactly.
    pub exact: usize,
    /// Reference frames with a rebuilt frame at most one camera frame away (exact included).
    pub within_one_frame: usize,
}

/// Compares `rebuilt` with `reference`; `frames` is the camera's full frame list, which
/// defines "one frame away".
pub fn overlap(rebuilt: &[i64], reference: &[i64], frames: &[i64]) -> Overlap {
    let index = |t: i64| frames.binary_search(&t).ok();
    let ours: std::collections::HashSet<i64> = rebuilt.iter().copied().collect();
    let our_indices: std::collections::HashSet<usize> = rebuilt.iter().filter_map(|&t| index(t)).collect();
    let exact = reference.iter().filter(|t| ours.contains(t)).count();
    let within_one_frame = reference
        .iter()
        .filter(|&&t| {
            ours.contains(&t)
                || index(t).is_some_and(|i| our_indices.contains(&(i + 1)) || (i > 0 && our_indices.contains(&(i - 1))))
        })
        .count();
    Overlap { reference: reference.len(), rebuilt: rebuilt.len(), exact, within_one_frame }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_files_have_the_papers_counts() {
        assert_eq!(paper_test_frames(NIGHT_TRAVERSAL).unwrap().len(), 709);
        assert_eq!(paper_test_frames(DAY_TRAVERSAL).unwrap().len(), 702);
        assert_eq!(paper_train_triplets(DAY_TRAVERSAL, 1).unwrap().len(), 17_790);
        assert_eq!(paper_train_triplets(NIGHT_TRAVERSAL, 2).unwrap().len(), 19_613);
        assert!(paper_test_frames("2015-01-01-00-00-00").is_err());
    }

    #[test]
    fn the_rule_puts_the_squares_centres_in_their_splits() {
        let rule = GeographicRule::default();
        assert_eq!(rule.classify(5734776.164594, 619832.666353), Region::Test);
        assert_eq!(rule.classify(5735158.209064, 619861.387519), Region::Val);
        // 255 m south of the test centre: inside the square but outside its inner margin.
        assert_eq!(rule.classify(5734776.164594 - 255.0, 619832.666353), Region::Buffer);
        assert_eq!(rule.classify(5736000.0, 620600.0), Region::Train);
    }

    #[test]
    fn bad_triplet_lines_are_named() {
        let e = parse_triplets("1 2 3\n1 2\n", Path::new("t.txt")).unwrap_err().to_string();
        assert_eq!(e, "t.txt:2: expected `previous centre next`, found 2 fields");
        let e = parse_triplets("3 2 1\n", Path::new("t.txt")).unwrap_err().to_string();
        assert_eq!(e, "t.txt:1: timestamps of a triplet must increase");
    }

    #[test]
    fn overlap_counts_neighbouring_frames() {
        let frames = [10, 20, 30, 40, 50];
        let o = overlap(&[20, 50], &[20, 40, 10], &frames);
        assert_eq!(o, Overlap { reference: 3, rebuilt: 2, exact: 1, within_one_frame: 3 });
    }
}
