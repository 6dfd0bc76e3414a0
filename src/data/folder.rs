//! A user's own image sequences (docs/data-formats.md, "Your own sequences"): one folder
//! per sequence with `intrinsics.toml` and `images/` in temporal order by file name, and
//! optional `splits/{train,val,test}.txt` of `<previous> <centre> <next>` file stems.
//! Without split files, the first 90 % of each sequence's triplets train and the rest
//! validate. Every image must have the size `intrinsics.toml` states.

use super::Split;
use super::{DataError, Dataset, Frame, Sample};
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
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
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
        super::check_sampling(offsets, stride, width, height)?;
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
                let text = std::fs::read_to_string(&split_file).map_err(|e| DataError::io(&split_file, e))?;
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

    /// `<sequence>/depth/<stem>.npy` (`[H, W]` float32 or float64, metres) or
    /// `<stem>.png` (16-bit, metres x 256: KITTI's convention) beside `images/`, at the
    /// image's size, 0 = no truth; brought to the dataset's size by the median of the
    /// valid values under each output pixel (so sparse LiDAR depth keeps its points and is
    /// never interpolated across edges). None where the frame has no depth file.
    fn depth_truth(&self, index: usize) -> Result<Option<Vec<f32>>, DataError> {
        let Some(&(s, _, b, _)) = self.entries.get(index) else { return Ok(None) };
        let seq = &self.sequences[s];
        let image = &seq.images[b];
        let (Some(dir), Some(stem)) = (image.parent().and_then(Path::parent), image.file_stem()) else {
            return Ok(None);
        };
        let stem = stem.to_string_lossy();
        let (npy, png) = (dir.join("depth").join(format!("{stem}.npy")), dir.join("depth").join(format!("{stem}.png")));
        let (w, h) = (seq.intrinsics.width, seq.intrinsics.height);
        let (path, depth) = if npy.is_file() {
            let (shape, data) = allday_geometry::npy::read_npy(&npy).map_err(|e| DataError::file(&npy, None, e))?;
            if shape != [h, w] {
                return Err(DataError::file(&npy, None, format!("depth of shape {shape:?}, the image is [{h}, {w}]")));
            }
            (npy, data)
        } else if png.is_file() {
            let img = image::open(&png).map_err(|e| DataError::image(&png, e))?;
            if !matches!(img.color(), image::ColorType::L16) {
                return Err(DataError::file(
                    &png,
                    None,
                    format!("must be 16-bit grey (depth x 256), is {:?}", img.color()),
                ));
            }
            let img = img.into_luma16();
            if img.dimensions() != (w as u32, h as u32) {
                let (gw, gh) = img.dimensions();
                return Err(DataError::file(&png, None, format!("depth is {gw}x{gh}, the image {w}x{h}")));
            }
            (png, img.pixels().map(|p| p.0[0] as f32 / 256.0).collect())
        } else {
            return Ok(None);
        };
        if let Some(bad) = depth.iter().position(|d| !d.is_finite() || *d < 0.0) {
            return Err(DataError::file(
                &path,
                None,
                format!("depth at row {}, column {} is {} (must be finite, >= 0)", bad / w, bad % w, depth[bad]),
            ));
        }
        Ok(Some(median_downsample(&depth, w, h, self.size.0, self.size.1)))
    }
}

/// `depth` (`w x h`, 0 = none) at `ow x oh`: each output pixel takes the median of the
/// valid (> 0) input pixels whose centres fall in its footprint, 0 where there are none.
pub(crate) fn median_downsample(depth: &[f32], w: usize, h: usize, ow: usize, oh: usize) -> Vec<f32> {
    let mut cells: Vec<Vec<f32>> = vec![Vec::new(); ow * oh];
    for y in 0..h {
        let oy = ((y as f64 + 0.5) * oh as f64 / h as f64) as usize;
        for x in 0..w {
            let d = depth[y * w + x];
            if d > 0.0 {
                let ox = ((x as f64 + 0.5) * ow as f64 / w as f64) as usize;
                cells[oy.min(oh - 1) * ow + ox.min(ow - 1)].push(d);
            }
        }
    }
    cells
        .into_iter()
        .map(|mut c| {
            if c.is_empty() {
                return 0.0;
            }
            c.sort_by(f32::total_cmp);
            c[c.len() / 2]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_folder_and_rejects_wrong_sizes() {
        let scratch = tempfile::Builder::new().prefix("allday-folder-").tempdir().unwrap();
        let root = scratch.path().to_path_buf();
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
        // Ground truth for two frames: float64 .npy (numpy's default) and a 16-bit PNG.
        std::fs::create_dir_all(seq.join("depth")).unwrap();
        let npy: Vec<f32> = (0..64 * 32).map(|i| if i % 7 == 0 { 0.0 } else { 4.0 + (i % 64) as f32 / 16.0 }).collect();
        allday_geometry::npy::write_npy(&seq.join("depth/0001.npy"), &[32, 64], &npy).unwrap();
        let png =
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(64, 32, |x, _| image::Luma([(x * 256) as u16]));
        png.save(seq.join("depth/0002.png")).unwrap();
        let train = FolderDataset::open(&root, Split::Train, 1, &[0, -1, 1], 32, 32).unwrap();
        // Sample 0 is centred on 0001, sample 1 on 0002, sample 2 has no depth file.
        let d0 = train.depth_truth(0).unwrap().unwrap();
        assert_eq!(d0.len(), 32 * 32);
        // Output pixel (0, 0) covers input columns 0-1 of row 0: 0 (no truth) and 4 + 1/16.
        assert_eq!(d0[0], 4.0 + 1.0 / 16.0);
        let d1 = train.depth_truth(1).unwrap().unwrap();
        // Column 5 covers input columns 10 and 11 (10 and 11 m): the median of two is the upper.
        assert_eq!((d1[5], d1[32 + 5]), (11.0, 11.0));
        assert_eq!(train.depth_truth(2).unwrap(), None);
        std::fs::write(seq.join("depth/0003.png"), b"not a png").unwrap();
        let err = train.depth_truth(2).unwrap_err().to_string();
        assert!(err.contains("0003.png"), "{err}");
        std::fs::remove_file(seq.join("depth/0003.png")).unwrap();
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
    }
}
