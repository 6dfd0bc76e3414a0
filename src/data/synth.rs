//! Samples from sequences written by `allday-synth` (`docs/data-formats.md`): the split
//! files name `<previous> <centre> <next>` timestamps, `rgb/<t>.png` holds the frames and
//! `sequence.toml` the intrinsics.

use super::{DataError, Dataset, Frame, Sample, Split};
use allday_geometry::Intrinsics;
use std::path::{Path, PathBuf};

/// The synthetic reader's split was its own enum; it is [`Split`] now.
#[deprecated(since = "0.1.0", note = "use allday::data::Split (the same three splits, shared by every reader)")]
pub type SynthSplit = Split;

#[derive(Clone, Debug)]
struct Entry {
    sequence: usize,
    timestamps: [u64; 3],
}

#[derive(Clone, Debug)]
struct SequenceDir {
    dir: PathBuf,
    intrinsics: Intrinsics,
    condition: String,
    /// World-from-camera per frame timestamp (`poses.txt`).
    poses: std::collections::HashMap<u64, nalgebra::Isometry3<f64>>,
}

/// Reads `poses.txt`: a comment line, then `timestamp r00 r01 r02 tx r10 ... tz` per frame.
fn read_poses(path: &Path) -> Result<std::collections::HashMap<u64, nalgebra::Isometry3<f64>>, DataError> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let mut out = std::collections::HashMap::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#')) {
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|f| f.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| DataError::file(path, Some(i + 1), format!("not a number: {e}")))?;
        if v.len() != 13 {
            return Err(DataError::file(
                path,
                Some(i + 1),
                format!("expected a timestamp and 12 numbers, got {}", v.len()),
            ));
        }
        let m = nalgebra::Matrix3::new(v[1], v[2], v[3], v[5], v[6], v[7], v[9], v[10], v[11]);
        let rotation = nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix(&m));
        out.insert(
            v[0] as u64,
            nalgebra::Isometry3::from_parts(nalgebra::Translation3::new(v[4], v[8], v[12]), rotation),
        );
    }
    Ok(out)
}

/// Every sample of one split over one or more synthetic sequences.
#[derive(Clone, Debug)]
pub struct SynthDataset {
    sequences: Vec<SequenceDir>,
    entries: Vec<Entry>,
    offsets: Vec<i32>,
    size: (usize, usize),
}

/// The intrinsics and the condition (`day`, `dusk`, `night`) of a `sequence.toml`.
pub(crate) fn read_header(path: &Path) -> Result<(Intrinsics, String), DataError> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let table: toml::Table = text.parse().map_err(|e| DataError::file(path, None, e))?;
    let condition = table
        .get("condition")
        .and_then(|v| v.as_str())
        .ok_or_else(|| DataError::file(path, None, "no string `condition`"))?
        .to_string();
    let k = table
        .get("intrinsics")
        .and_then(|v| v.as_table())
        .ok_or_else(|| DataError::file(path, None, "no [intrinsics] table"))?;
    let num = |key: &str| -> Result<f64, DataError> {
        k.get(key)
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
            .ok_or_else(|| DataError::file(path, None, format!("[intrinsics] has no number `{key}`")))
    };
    let (w, h) = (num("width")?, num("height")?);
    let k = Intrinsics::new(num("fx")?, num("fy")?, num("cx")?, num("cy")?, w as usize, h as usize)
        .map_err(|e| DataError::file(path, None, e))?;
    Ok((k, condition))
}

fn read_split(path: &Path, sequence: usize) -> Result<Vec<Entry>, DataError> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let mut entries = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let values: Vec<u64> = line
            .split_whitespace()
            .map(|v| v.parse::<u64>())
            .collect::<Result<_, _>>()
            .map_err(|e| DataError::file(path, Some(i + 1), format!("not a timestamp: {e}")))?;
        let [a, b, c] = values[..] else {
            return Err(DataError::file(path, Some(i + 1), format!("expected 3 timestamps, got {}", values.len())));
        };
        if !(a < b && b < c) {
            return Err(DataError::file(path, Some(i + 1), "timestamps must increase: <previous> <centre> <next>"));
        }
        entries.push(Entry { sequence, timestamps: [a, b, c] });
    }
    Ok(entries)
}

impl SynthDataset {
    /// Opens `root` (a sequence folder, or a folder of them) for `split`; samples hold the
    /// frames at `offsets` (a subset of -1, 0, 1 with 0 first) resized to `width x height`.
    pub fn open(
        root: &Path,
        split: Split,
        stride: usize,
        offsets: &[i32],
        width: usize,
        height: usize,
    ) -> Result<Self, DataError> {
        super::check_offsets(offsets)?;
        if !(1..=2).contains(&stride) {
            return Err(DataError::Invalid { arg: "stride", reason: format!("must be 1 or 2, got {stride}") });
        }
        if width == 0 || height == 0 {
            return Err(DataError::Invalid { arg: "width/height", reason: "must be positive".into() });
        }
        let dirs = super::sequence_dirs(root, "sequence.toml", "synthetic sequence")?;
        let file = match split {
            Split::Train => format!("train_stride_{stride}.txt"),
            Split::Val => "val.txt".into(),
            Split::Test => "test.txt".into(),
        };
        let mut sequences = Vec::new();
        let mut entries = Vec::new();
        for (i, dir) in dirs.into_iter().enumerate() {
            let (intrinsics, condition) = read_header(&dir.join("sequence.toml"))?;
            entries.extend(read_split(&dir.join("splits").join(&file), i)?);
            let poses = read_poses(&dir.join("poses.txt"))?;
            sequences.push(SequenceDir { dir, intrinsics, condition, poses });
        }
        Ok(SynthDataset { sequences, entries, offsets: offsets.to_vec(), size: (width, height) })
    }

    fn load(&self, path: &Path) -> Result<Frame, DataError> {
        super::load_frame(path, self.size)
    }
}

impl SynthDataset {
    fn entry(&self, index: usize) -> Result<(&Entry, &SequenceDir), DataError> {
        let entry = self.entries.get(index).ok_or_else(|| DataError::Invalid {
            arg: "index",
            reason: format!("{index} is out of range for {} samples", self.entries.len()),
        })?;
        Ok((entry, &self.sequences[entry.sequence]))
    }

    fn path(seq: &SequenceDir, folder: &str, timestamp: u64, ext: &str) -> PathBuf {
        seq.dir.join(folder).join(format!("{timestamp}.{ext}"))
    }

    /// Sample `index`'s sequence, its target and next frame times, and the true motion of
    /// the next frame in the target's camera, `T_{target <- next}`.
    pub fn motion_truth(&self, index: usize) -> Result<(usize, u64, u64, nalgebra::Isometry3<f64>), DataError> {
        let (entry, seq) = self.entry(index)?;
        let [_, t, n] = entry.timestamps;
        let pose = |ts: u64| {
            seq.poses
                .get(&ts)
                .ok_or_else(|| DataError::file(&seq.dir.join("poses.txt"), None, format!("no pose for frame {ts}")))
        };
        Ok((entry.sequence, t, n, pose(t)?.inverse() * pose(n)?))
    }

    /// The lighting condition (`day`, `dusk`, `night`) of sample `index`'s sequence.
    pub fn condition(&self, index: usize) -> Result<&str, DataError> {
        Ok(&self.entry(index)?.1.condition)
    }

    /// The ground truth of the target of sample `index` at the dataset's output resolution.
    pub fn truth(&self, index: usize) -> Result<SynthTruth, DataError> {
        let (entry, seq) = self.entry(index)?;
        let t = entry.timestamps[1];
        let (w, h) = self.size;
        let read = |folder: &str, channels: usize| -> Result<Vec<f32>, DataError> {
            let path = Self::path(seq, folder, t, "npy");
            let (shape, data) = allday_geometry::npy::read_npy(&path).map_err(|e| DataError::file(&path, None, e))?;
            let (gh, gw) = match shape[..] {
                [gh, gw] if channels == 1 => (gh, gw),
                [gh, gw, c] if c == channels => (gh, gw),
                _ => {
                    return Err(DataError::file(
                        &path,
                        None,
                        format!("expected [H, W{}], got {shape:?}", if channels == 1 { "" } else { ", 2" }),
                    ));
                }
            };
            resample_nearest(
                &data,
                gw,
                gh,
                channels,
                w,
                h,
                if folder == "flow" { (w as f32 / gw as f32, h as f32 / gh as f32) } else { (1.0, 1.0) },
            )
            .ok_or_else(|| DataError::file(&path, None, "empty map"))
        };
        let mask_path = Self::path(seq, "mask", t, "png");
        let mask = image::open(&mask_path).map_err(|e| DataError::image(&mask_path, e))?.to_luma8();
        let (mw, mh) = (mask.width() as usize, mask.height() as usize);
        let mask: Vec<f32> = mask.pixels().map(|p| if p.0[0] > 127 { 1.0 } else { 0.0 }).collect();
        let moving = resample_nearest(&mask, mw, mh, 1, w, h, (1.0, 1.0))
            .ok_or_else(|| DataError::file(&mask_path, None, "empty mask"))?
            .into_iter()
            .map(|v| v > 0.5)
            .collect();
        let flow = read("flow", 2)?;
        Ok(SynthTruth {
            width: w,
            height: h,
            depth: read("depth", 1)?,
            flow: flow.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
            lighting_image: read("lighting_image", 1)?,
            moving,
        })
    }
}

/// Nearest-neighbour resampling of an interleaved `channels`-plane map (ground truth must
/// not be blended across depth edges); `scale` multiplies the values per channel pair
/// (flow in pixels changes with the resolution).
fn resample_nearest(
    data: &[f32],
    w: usize,
    h: usize,
    channels: usize,
    ow: usize,
    oh: usize,
    scale: (f32, f32),
) -> Option<Vec<f32>> {
    if w == 0 || h == 0 || data.len() != w * h * channels {
        return None;
    }
    let mut out = Vec::with_capacity(ow * oh * channels);
    for y in 0..oh {
        let sy = ((y as f64 + 0.5) * h as f64 / oh as f64) as usize;
        for x in 0..ow {
            let sx = ((x as f64 + 0.5) * w as f64 / ow as f64) as usize;
            let at = (sy.min(h - 1) * w + sx.min(w - 1)) * channels;
            for c in 0..channels {
                let s = if c % 2 == 0 { scale.0 } else { scale.1 };
                out.push(data[at + c] * s);
            }
        }
    }
    Some(out)
}

/// Ground truth of one synthetic target frame, row-major at the dataset's resolution.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthTruth {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// z-depth, metres (0 on the sky).
    pub depth: Vec<f32>,
    /// Forward flow to the next frame, pixels (NaN where undefined).
    pub flow: Vec<[f32; 2]>,
    /// C*_img (NaN where undefined).
    pub lighting_image: Vec<f32>,
    /// Moving-object mask.
    pub moving: Vec<bool>,
}

impl Dataset for SynthDataset {
    fn len(&self) -> usize {
        self.entries.len()
    }

    fn sample(&self, index: usize) -> Result<Sample, DataError> {
        let (entry, seq) = self.entry(index)?;
        let paths: Vec<PathBuf> =
            self.offsets.iter().map(|&o| Self::path(seq, "rgb", entry.timestamps[(o + 1) as usize], "png")).collect();
        super::sample_from_files(
            paths,
            |p| self.load(p),
            &seq.intrinsics,
            self.size,
            &self.offsets,
            entry.timestamps[1],
        )
    }

    fn image_files(&self) -> Vec<PathBuf> {
        super::unique_sorted(self.entries.iter().flat_map(|e| {
            let seq = &self.sequences[e.sequence];
            self.offsets.iter().map(move |&o| Self::path(seq, "rgb", e.timestamps[(o + 1) as usize], "png"))
        }))
    }

    fn depth_truth(&self, index: usize) -> Result<Option<Vec<f32>>, DataError> {
        Ok(Some(self.truth(index)?.depth))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use allday_synth::{Sequence, SynthConfig};

    #[test]
    fn reads_written_sequences_and_names_bad_lines() {
        let scratch = tempfile::Builder::new().prefix("allday-data-synth-").tempdir().unwrap();
        let root = scratch.path().to_path_buf();
        let config = SynthConfig { width: 64, height: 32, frames: 40, ..Default::default() };
        let seq = Sequence::new(&config).unwrap();
        allday_synth::write::write_sequence(&seq, &root.join("street-1"), |_, _| {}).unwrap();
        let ds = SynthDataset::open(&root, Split::Train, 1, &[0, -1, 1], 32, 32).unwrap();
        assert!(!ds.is_empty());
        let s = ds.sample(0).unwrap();
        assert_eq!((s.frames.len(), s.frames[0].width, s.frames[0].height), (3, 32, 32));
        assert_eq!(s.intrinsics, seq.intrinsics().resized(32, 32).unwrap());
        assert!(ds.sample(ds.len()).is_err());
        // A corrupt split line is named with its file and line.
        let split = root.join("street-1").join("splits").join("val.txt");
        std::fs::write(&split, "1 2 3\n4 five 6\n").unwrap();
        let err = SynthDataset::open(&root, Split::Val, 1, &[0, 1], 32, 32).unwrap_err().to_string();
        assert!(err.contains("val.txt:2") && err.contains("timestamp"), "{err}");
    }
}
