//! A user's own image sequences (docs/data-formats.md, "Your own sequences"): one folder
//! per sequence with `intrinsics.toml` and `images/` in temporal order by file name, and
//! optional `splits/{train,val,test}.txt` of `<previous> <centre> <next>` file stems.
//! Without split files, the first 90 % of each sequence's triplets train and the rest
//! validate. Every image must have the size `intrinsics.toml` states.

use super::{DataError, Dataset, Frame, Sample};
use crate::session::Split;
use allday_geometry::Intrinsics;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug)]
struct FolderSequence {
    images: Vec<PathBuf>,
    intrinsics: Intrinsics,
}

/// Samples over a folder of sequences.
#[derive(Clone, Debug)]
pub struct FolderDataset {
    sequences: Vec<FolderSequence>,
    /// (sequence, previous, centre, next) image indices.
    entries: Vec<(usize, usize, usize, usize)>,
    offsets: Vec<i32>,
    size: (usize, usize),
}

/// Reads an `intrinsics.toml` (fx, fy, cx, cy, width, height; no other key).
pub fn read_intrinsics_file(path: &Path) -> Result<Intrinsics, DataError> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::file(path, None, e))?;
    let table: toml::Table = text.parse().map_err(|e| DataError::file(path, None, e))?;
    let num = |key: &str| -> Result<f64, DataError> {
        table
            .get(key)
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
            .ok_or_else(|| DataError::file(path, None, format!("no number `{key}`")))
    };
    if let Some(k) = table.keys().find(|k| !["fx", "fy", "cx", "cy", "width", "height"].contains(&k.as_str())) {
        return Err(DataError::file(path, None, format!("unknown key `{k}` (expected fx, fy, cx, cy, width, height)")));
    }
    let (w, h) = (num("width")?, num("height")?);
    Intrinsics::new(num("fx")?, num("fy")?, num("cx")?, num("cy")?, w as usize, h as usize)
        .map_err(|e| DataError::file(path, None, e))
}

impl FolderDataset {
    /// Opens `root` (a sequence folder or a folder of them) for `split`, with sources at
    /// centre -/+ `stride` frames, resized to `width x height`.
    pub fn open(
        root: &Path,
        split: Split,
        stride: usize,
        offsets: &[i32],
        width: usize,
        height: usize,
    ) -> Result<Self, DataError> {
        super::check_offsets(offsets)?;
        if stride == 0 || width == 0 || height == 0 {
            return Err(DataError::Invalid { arg: "stride/width/height", reason: "must be positive".into() });
        }
        let dirs = super::sequence_dirs(root, "intrinsics.toml", "sequence folder")?;
        let (mut sequences, mut entries) = (Vec::new(), Vec::new());
        for (s, dir) in dirs.iter().enumerate() {
            let intrinsics = read_intrinsics_file(&dir.join("intrinsics.toml"))?;
            let images_dir = dir.join("images");
            let images =
                allday_denoise::image::image_paths(&images_dir).map_err(|e| DataError::file(&images_dir, None, e))?;
            let name = match split {
                Split::Train => "train.txt",
                Split::Val => "val.txt",
                Split::Test => "test.txt",
            };
            let split_file = dir.join("splits").join(name);
            if split_file.is_file() {
                let stems: Vec<String> = images
                    .iter()
                    .map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default())
                    .collect();
                let text = std::fs::read_to_string(&split_file).map_err(|e| DataError::file(&split_file, None, e))?;
                for (l, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
                    let idx: Vec<usize> = line
                        .split_whitespace()
                        .map(|stem| {
                            stems.iter().position(|s| s == stem).ok_or_else(|| {
                                DataError::file(&split_file, Some(l + 1), format!("no image `{stem}` in images/"))
                            })
                        })
                        .collect::<Result<_, _>>()?;
                    let [a, b, c] = idx[..] else {
                        return Err(DataError::file(&split_file, Some(l + 1), "expected <previous> <centre> <next>"));
                    };
                    entries.push((s, a, b, c));
                }
            } else {
                let all: Vec<usize> = (stride..images.len().saturating_sub(stride)).collect();
                let cut = all.len() * 9 / 10;
                let chosen = match split {
                    Split::Train => &all[..cut],
                    Split::Val => &all[cut..],
                    Split::Test => &all[..0],
                };
                entries.extend(chosen.iter().map(|&c| (s, c - stride, c, c + stride)));
            }
            sequences.push(FolderSequence { images, intrinsics });
        }
        Ok(FolderDataset { sequences, entries, offsets: offsets.to_vec(), size: (width, height) })
    }

    fn load(&self, path: &Path, camera: &Intrinsics) -> Result<Frame, DataError> {
        let dims = image::image_dimensions(path).map_err(|e| DataError::file(path, None, e))?;
        if dims != (camera.width as u32, camera.height as u32) {
            return Err(DataError::file(
                path,
                None,
                format!("image is {}x{}, intrinsics.toml says {}x{}", dims.0, dims.1, camera.width, camera.height),
            ));
        }
        super::load_frame(path, self.size)
    }
}

impl Dataset for FolderDataset {
    fn len(&self) -> usize {
        self.entries.len()
    }

    fn sample(&self, index: usize) -> Result<Sample, DataError> {
        let &(s, a, b, c) = self.entries.get(index).ok_or_else(|| DataError::Invalid {
            arg: "index",
            reason: format!("{index} is out of range for {} samples", self.entries.len()),
        })?;
        let seq = &self.sequences[s];
        let paths: Vec<PathBuf> =
            self.offsets.iter().map(|&o| seq.images[[a, b, c][(o + 1) as usize]].clone()).collect();
        super::sample_from_files(
            paths,
            |p| self.load(p, &seq.intrinsics),
            &seq.intrinsics,
            self.size,
            &self.offsets,
            b as u64,
        )
    }

    fn image_files(&self) -> Vec<PathBuf> {
        super::unique_sorted(self.entries.iter().flat_map(|&(s, a, b, c)| {
            self.offsets.iter().map(move |&o| self.sequences[s].images[[a, b, c][(o + 1) as usize]].clone())
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_folder_and_rejects_wrong_sizes() {
        let root = std::env::temp_dir().join(format!("allday-folder-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let seq = root.join("drive");
        std::fs::create_dir_all(seq.join("images")).unwrap();
        std::fs::write(
            seq.join("intrinsics.toml"),
            "fx = 40.0\nfy = 40.0\ncx = 31.5\ncy = 15.5\nwidth = 64\nheight = 32\n",
        )
        .unwrap();
        for i in 0..12 {
            let img =
                image::RgbImage::from_fn(64, 32, |x, y| image::Rgb([(x * 4) as u8, (y * 8) as u8, (i * 20) as u8]));
            img.save(seq.join("images").join(format!("{i:04}.png"))).unwrap();
        }
        let train = FolderDataset::open(&root, Split::Train, 1, &[0, -1, 1], 32, 32).unwrap();
        let val = FolderDataset::open(&root, Split::Val, 1, &[0, -1, 1], 32, 32).unwrap();
        assert_eq!((train.len(), val.len()), (9, 1));
        let s = train.sample(0).unwrap();
        assert_eq!(s.paths[0].file_name().unwrap(), "0001.png");
        assert_eq!(s.paths[1].file_name().unwrap(), "0000.png");
        assert_eq!((s.frames[0].width, s.intrinsics.fx), (32, 20.0));
        // A frame of another size is named.
        image::RgbImage::new(60, 32).save(seq.join("images").join("0001.png")).unwrap();
        let err = train.sample(0).unwrap_err().to_string();
        assert!(err.contains("0001.png") && err.contains("60x32"), "{err}");
        // Split files by stem, with bad lines named.
        std::fs::create_dir_all(seq.join("splits")).unwrap();
        std::fs::write(seq.join("splits").join("test.txt"), "0002 0003 0004\n0003 0004 nope\n").unwrap();
        let err = FolderDataset::open(&root, Split::Test, 1, &[0, -1, 1], 32, 32).unwrap_err().to_string();
        assert!(err.contains("test.txt:2") && err.contains("nope"), "{err}");
        std::fs::write(
            seq.join("intrinsics.toml"),
            "fx = 40.0\nfy = 40.0\ncx = 31.5\ncy = 15.5\nwidth = 64\nheight = 32\nk1 = 0.1\n",
        )
        .unwrap();
        let err = FolderDataset::open(&root, Split::Train, 1, &[0, -1, 1], 32, 32).unwrap_err().to_string();
        assert!(err.contains("intrinsics.toml") && err.contains("k1"), "{err}");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
