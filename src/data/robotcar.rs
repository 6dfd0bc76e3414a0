//! Prepared Oxford RobotCar data (`allday robotcar prepare`, docs/robotcar.md): the images
//! of one traversal in a prepared folder, split as the paper splits them, with LiDAR ground
//! truth for the test frames where `allday robotcar ground-truth` wrote it.
//!
//! Layout of `data.path`: `prepare.toml` (written by `prepare`: traversal, camera,
//! intrinsics), `index.csv`, `<camera>/<timestamp>.png`; optional `splits/train.txt`,
//! `splits/val.txt` (triplets `previous centre next`) and `splits/test.txt` (one
//! timestamp per line) replace the paper's shipped lists; `ground_truth/depth/<t>.npy`
//! (from `ground-truth --out <data.path>/ground_truth`) is the test frames' depth.
//! Without a validation list, the last 5 % of the training triplets (in time) validate and
//! leave training. Test samples are the test frame with its neighbouring prepared frames.

use super::{DataError, Dataset, Sample};
use crate::session::Split;
use allday_geometry::Intrinsics;
use allday_robotcar::splits::{paper_test_frames, paper_train_triplets, parse_triplets};
use std::path::{Path, PathBuf};

/// Samples of a prepared RobotCar folder.
#[derive(Clone, Debug)]
pub struct RobotcarDataset {
    root: PathBuf,
    image_dir: PathBuf,
    /// Prepared frame times, sorted.
    frames: Vec<i64>,
    /// (previous, centre, next) indices into `frames`.
    entries: Vec<(usize, usize, usize)>,
    offsets: Vec<i32>,
    intrinsics: Intrinsics,
    size: (usize, usize),
    /// Triplets of the split whose frames were not all prepared.
    pub skipped: usize,
}

fn file_error(path: &Path, line: Option<usize>, e: impl std::fmt::Display) -> DataError {
    DataError::file(path, line, e)
}

/// Reads `prepare.toml`: (traversal, camera directory, intrinsics of the written images).
fn read_settings(path: &Path) -> Result<(String, String, Intrinsics), DataError> {
    let text = std::fs::read_to_string(path).map_err(|e| file_error(path, None, e))?;
    let t: toml::Table = text.parse().map_err(|e| file_error(path, None, e))?;
    let s = |k: &str| {
        t.get(k)
            .and_then(|v| v.as_str())
            .map(str::to_string)
            .ok_or_else(|| file_error(path, None, format!("no text `{k}`")))
    };
    let f = |k: &str| {
        t.get(k)
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
            .ok_or_else(|| file_error(path, None, format!("no number `{k}`")))
    };
    let k = Intrinsics::new(f("fx")?, f("fy")?, f("cx")?, f("cy")?, f("width")? as usize, f("height")? as usize)
        .map_err(|e| file_error(path, None, e))?;
    Ok((s("traversal")?, s("camera")?, k))
}

fn read_triplets(path: &Path) -> Result<Vec<[i64; 3]>, DataError> {
    let text = std::fs::read_to_string(path).map_err(|e| file_error(path, None, e))?;
    parse_triplets(&text, path).map_err(|e| file_error(path, None, e))
}

impl RobotcarDataset {
    /// Opens `split` of the prepared folder `root`, sources at centre -/+ `stride` (training
    /// only: the shipped training lists exist at strides 1 and 2), resized to `width x height`.
    pub fn open(
        root: &Path,
        split: Split,
        stride: usize,
        offsets: &[i32],
        width: usize,
        height: usize,
    ) -> Result<Self, DataError> {
        super::check_offsets(offsets)?;
        let (traversal, camera, intrinsics) = read_settings(&root.join("prepare.toml"))?;
        let image_dir = root.join(&camera);
        let index = root.join("index.csv");
        let text = std::fs::read_to_string(&index).map_err(|e| file_error(&index, None, e))?;
        let mut frames = Vec::new();
        for (i, line) in text.lines().enumerate().skip(1).filter(|(_, l)| !l.trim().is_empty()) {
            let t = line.split(',').next().and_then(|f| f.parse::<i64>().ok());
            frames.push(t.ok_or_else(|| file_error(&index, Some(i + 1), "expected `timestamp,chunk,image`"))?);
        }
        frames.sort_unstable();
        let splits = root.join("splits");
        let train = || -> Result<Vec<[i64; 3]>, DataError> {
            let own = splits.join("train.txt");
            if own.is_file() {
                read_triplets(&own)
            } else {
                paper_train_triplets(&traversal, stride)
                    .map_err(|e| file_error(&own, None, format!("no such file, and {e}")))
            }
        };
        let triplets: Vec<[i64; 3]> = match split {
            Split::Train | Split::Val if !splits.join("val.txt").is_file() => {
                let mut all = train()?;
                all.sort_unstable_by_key(|t| t[1]);
                let cut = all.len() - all.len() / 20;
                if split == Split::Train { all[..cut].to_vec() } else { all[cut..].to_vec() }
            }
            Split::Train => train()?,
            Split::Val => read_triplets(&splits.join("val.txt"))?,
            Split::Test => {
                let own = splits.join("test.txt");
                let centres: Vec<i64> = if own.is_file() {
                    let text = std::fs::read_to_string(&own).map_err(|e| file_error(&own, None, e))?;
                    let mut out = Vec::new();
                    for (i, l) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
                        let field = l.split_whitespace().next().unwrap_or_default();
                        out.push(
                            field
                                .parse()
                                .map_err(|_| file_error(&own, Some(i + 1), format!("`{field}` is not a timestamp")))?,
                        );
                    }
                    out
                } else {
                    paper_test_frames(&traversal)
                        .map_err(|e| file_error(&own, None, format!("no such file, and {e}")))?
                        .iter()
                        .map(|e| e.timestamp)
                        .collect()
                };
                // The test frame with its prepared neighbours ([c, c, c]: none, counted as skipped).
                centres
                    .iter()
                    .map(|&c| match frames.binary_search(&c) {
                        Ok(i) if i > 0 && i + 1 < frames.len() => [frames[i - 1], c, frames[i + 1]],
                        _ => [c, c, c],
                    })
                    .collect()
            }
        };
        let position = |t: i64| frames.binary_search(&t).ok();
        let mut entries = Vec::new();
        let mut skipped = 0;
        for t in &triplets {
            match (position(t[0]), position(t[1]), position(t[2])) {
                (Some(a), Some(b), Some(c)) if a < b && b < c => entries.push((a, b, c)),
                _ => skipped += 1,
            }
        }
        if entries.is_empty() {
            return Err(DataError::Invalid {
                arg: "data.path",
                reason: format!(
                    "{}: no {split:?} sample has all its frames prepared ({skipped} listed)",
                    root.display()
                ),
            });
        }
        Ok(RobotcarDataset {
            root: root.to_path_buf(),
            image_dir,
            frames,
            entries,
            offsets: offsets.to_vec(),
            intrinsics,
            size: (width, height),
            skipped,
        })
    }

    fn image(&self, index: usize) -> PathBuf {
        self.image_dir.join(format!("{}.png", self.frames[index]))
    }
}

impl Dataset for RobotcarDataset {
    fn len(&self) -> usize {
        self.entries.len()
    }

    fn sample(&self, index: usize) -> Result<Sample, DataError> {
        let &(a, b, c) = self.entries.get(index).ok_or_else(|| DataError::Invalid {
            arg: "index",
            reason: format!("{index} is out of range for {} samples", self.entries.len()),
        })?;
        let paths: Vec<PathBuf> = self.offsets.iter().map(|&o| self.image([a, b, c][(o + 1) as usize])).collect();
        let t = self.frames[b] as u64;
        super::sample_from_files(
            paths,
            |p| super::load_frame(p, self.size),
            &self.intrinsics,
            self.size,
            &self.offsets,
            t,
        )
    }

    fn image_files(&self) -> Vec<PathBuf> {
        super::unique_sorted(self.entries.iter().flat_map(|&(a, b, c)| [self.image(a), self.image(b), self.image(c)]))
    }

    fn depth_truth(&self, index: usize) -> Result<Option<Vec<f32>>, DataError> {
        let Some(&(_, b, _)) = self.entries.get(index) else { return Ok(None) };
        let path = self.root.join("ground_truth/depth").join(format!("{}.npy", self.frames[b]));
        if !path.is_file() {
            return Ok(None);
        }
        let (shape, data) = allday_geometry::npy::read_npy(&path).map_err(|e| file_error(&path, None, e))?;
        if shape != [self.size.1, self.size.0] {
            return Err(file_error(
                &path,
                None,
                format!("depth of shape {shape:?}, the network resolution is [{}, {}]", self.size.1, self.size.0),
            ));
        }
        Ok(Some(data))
    }
}
