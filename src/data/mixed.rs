//! Several datasets as one, each keeping its own camera: the prepared traversals side by
//! side under one `data.path` (RobotCar's day and night, the paper's "Ours (d&n)" row).
//! For training every part weighs the same — each epoch cycles the smaller parts up to the
//! largest one's length, interleaved — so a short night traversal is not drowned by a long
//! day one; for evaluation the parts are simply concatenated (no sample twice) and scored
//! one by one under their names ([`MixedDataset::parts`]).

use super::{DataError, Dataset, Sample};
use std::path::PathBuf;

/// Named parts, indexed as one dataset.
pub struct MixedDataset {
    parts: Vec<(String, Box<dyn Dataset>)>,
    /// (part, index in the part) per sample.
    index: Vec<(usize, usize)>,
}

impl MixedDataset {
    /// The parts as one dataset; with `even`, each part contributes as many samples as the
    /// largest (cycled), interleaved part by part. An empty part is an error naming it.
    pub fn new(parts: Vec<(String, Box<dyn Dataset>)>, even: bool) -> Result<Self, DataError> {
        if parts.is_empty() {
            return Err(DataError::Invalid { arg: "data.path", reason: "no dataset to mix".into() });
        }
        if let Some((name, _)) = parts.iter().find(|(_, d)| d.is_empty()) {
            return Err(DataError::Invalid { arg: "data.path", reason: format!("the part `{name}` has no sample") });
        }
        let index = if even {
            let longest = parts.iter().map(|(_, d)| d.len()).max().unwrap_or(0);
            (0..longest).flat_map(|k| parts.iter().enumerate().map(move |(p, (_, d))| (p, k % d.len()))).collect()
        } else {
            parts.iter().enumerate().flat_map(|(p, (_, d))| (0..d.len()).map(move |i| (p, i))).collect()
        };
        Ok(MixedDataset { parts, index })
    }

    /// The parts with their names, in order.
    pub fn parts(&self) -> impl Iterator<Item = (&str, &dyn Dataset)> {
        self.parts.iter().map(|(n, d)| (n.as_str(), d.as_ref()))
    }

    fn locate(&self, index: usize) -> Result<(usize, usize), DataError> {
        self.index.get(index).copied().ok_or_else(|| DataError::Invalid {
            arg: "index",
            reason: format!("{index} is out of range for {} samples", self.index.len()),
        })
    }
}

impl Dataset for MixedDataset {
    fn len(&self) -> usize {
        self.index.len()
    }

    fn sample(&self, index: usize) -> Result<Sample, DataError> {
        let (p, i) = self.locate(index)?;
        self.parts[p].1.sample(i)
    }

    fn image_files(&self) -> Vec<PathBuf> {
        super::unique_sorted(self.parts.iter().flat_map(|(_, d)| d.image_files()))
    }

    fn depth_truth(&self, index: usize) -> Result<Option<Vec<f32>>, DataError> {
        let (p, i) = self.locate(index)?;
        self.parts[p].1.depth_truth(i)
    }

    fn condition(&self, index: usize) -> Option<&str> {
        self.index.get(index).map(|&(p, _)| self.parts[p].0.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use allday_geometry::Intrinsics;

    /// `n` samples whose timestamps are `base + i`, with a camera of focal length `f`.
    struct Numbered {
        n: usize,
        base: u64,
        f: f64,
    }

    impl Dataset for Numbered {
        fn len(&self) -> usize {
            self.n
        }
        fn sample(&self, index: usize) -> Result<Sample, DataError> {
            Ok(Sample {
                frames: Vec::new(),
                offsets: vec![0],
                intrinsics: Intrinsics::new(self.f, self.f, 1.0, 1.0, 4, 4).unwrap(),
                timestamp_us: self.base + index as u64,
                loss_frames: None,
                paths: Vec::new(),
            })
        }
    }

    fn parts() -> Vec<(String, Box<dyn Dataset>)> {
        vec![
            ("day".into(), Box::new(Numbered { n: 5, base: 100, f: 10.0 })),
            ("night".into(), Box::new(Numbered { n: 2, base: 200, f: 20.0 })),
        ]
    }

    #[test]
    fn training_weighs_every_part_the_same_and_keeps_its_camera() {
        let mixed = MixedDataset::new(parts(), true).unwrap();
        assert_eq!(mixed.len(), 10);
        let stamps: Vec<u64> = (0..10).map(|i| mixed.sample(i).unwrap().timestamp_us).collect();
        assert_eq!(stamps, [100, 200, 101, 201, 102, 200, 103, 201, 104, 200]);
        assert_eq!(mixed.sample(1).unwrap().intrinsics.fx, 20.0);
        assert_eq!((mixed.condition(0), mixed.condition(1), mixed.condition(10)), (Some("day"), Some("night"), None));
        assert_eq!(mixed.sample(0).unwrap().intrinsics.fx, 10.0);
        assert!(mixed.sample(10).is_err());
    }

    #[test]
    fn evaluation_concatenates_and_an_empty_part_is_an_error() {
        let mixed = MixedDataset::new(parts(), false).unwrap();
        let stamps: Vec<u64> = (0..mixed.len()).map(|i| mixed.sample(i).unwrap().timestamp_us).collect();
        assert_eq!(stamps, [100, 101, 102, 103, 104, 200, 201]);
        assert_eq!(
            mixed.parts().map(|(n, d)| (n.to_string(), d.len())).collect::<Vec<_>>(),
            [("day".to_string(), 5), ("night".to_string(), 2)]
        );
        let mut p = parts();
        p.push(("dusk".into(), Box::new(Numbered { n: 0, base: 0, f: 1.0 })));
        let e = MixedDataset::new(p, true).err().unwrap().to_string();
        assert!(e.contains("`dusk` has no sample"), "{e}");
    }
}
