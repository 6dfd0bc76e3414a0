//! KITTI's calibration files (`calib_cam_to_cam.txt`, `calib_velo_to_cam.txt`): one
//! `key: numbers` per line. A line whose values are not all numbers (`calib_time`) is kept
//! out, as the devkit's and Monodepth2's readers keep it.

use crate::error::{KittiError, Result};
use nalgebra::{Matrix3, Matrix3x4, Matrix4, Vector3};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The numeric entries of one calibration file.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibFile {
    path: PathBuf,
    /// key -> (1-based line, values).
    values: BTreeMap<String, (usize, Vec<f64>)>,
}

impl CalibFile {
    /// Reads and parses `path`.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| KittiError::io(path, e))?;
        Self::parse(&text, path)
    }

    /// Parses `text`; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let mut values = BTreeMap::new();
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let Some((key, rest)) = line.split_once(':') else {
                return Err(KittiError::format(path, Some(i + 1), "expected `key: values`"));
            };
            let numbers: std::result::Result<Vec<f64>, _> = rest.split_whitespace().map(str::parse::<f64>).collect();
            if let Ok(numbers) = numbers {
                values.insert(key.trim().to_string(), (i + 1, numbers));
            }
        }
        Ok(CalibFile { path: path.to_path_buf(), values })
    }

    /// The file it was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The `len` numbers of `key`; missing or of another length is an error naming both.
    pub fn get(&self, key: &str, len: usize) -> Result<&[f64]> {
        match self.values.get(key) {
            Some((_, v)) if v.len() == len => Ok(v),
            Some((line, v)) => Err(KittiError::format(
                &self.path,
                Some(*line),
                format!("`{key}` has {} numbers, expected {len}", v.len()),
            )),
            None => Err(KittiError::format(&self.path, None, format!("no numeric entry `{key}`"))),
        }
    }
}

/// Which colour camera of the stereo pair: KITTI's `image_02` (left) or `image_03` (right);
/// Monodepth2's split lists write `l` and `r`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Camera {
    /// `image_02`, `P_rect_02`.
    Left,
    /// `image_03`, `P_rect_03`.
    Right,
}

impl Camera {
    /// KITTI's camera number (2 or 3).
    pub fn number(self) -> u8 {
        match self {
            Camera::Left => 2,
            Camera::Right => 3,
        }
    }

    /// The image folder name, `image_02` or `image_03`.
    pub fn folder(self) -> &'static str {
        match self {
            Camera::Left => "image_02",
            Camera::Right => "image_03",
        }
    }
}

/// One rectified colour camera of `calib_cam_to_cam.txt`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RectifiedCamera {
    /// `P_rect_0N`: rectified camera 0 coordinates to this camera's pixels (0-based,
    /// pixel centres at integers).
    pub p_rect: Matrix3x4<f64>,
    /// `R_rect_00`: camera 0 to rectified camera 0, as a 4x4 transform.
    pub r_rect_00: Matrix4<f64>,
    /// `S_rect_0N`: the rectified image's width and height.
    pub size: (usize, usize),
}

impl RectifiedCamera {
    /// `camera`'s entries of a `calib_cam_to_cam.txt`.
    pub fn from_cam_to_cam(file: &CalibFile, camera: Camera) -> Result<Self> {
        let n = camera.number();
        let p = file.get(&format!("P_rect_0{n}"), 12)?;
        let r = file.get("R_rect_00", 9)?;
        let s = file.get(&format!("S_rect_0{n}"), 2)?;
        if !(s[0] >= 1.0 && s[1] >= 1.0 && s[0].fract() == 0.0 && s[1].fract() == 0.0) {
            return Err(KittiError::format(
                file.path(),
                None,
                format!("`S_rect_0{n}` must be two positive whole numbers, got {s:?}"),
            ));
        }
        let mut r_rect_00 = Matrix4::identity();
        r_rect_00.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::from_row_slice(r));
        Ok(RectifiedCamera { p_rect: Matrix3x4::from_row_slice(p), r_rect_00, size: (s[0] as usize, s[1] as usize) })
    }

    /// (fx, fy, cx, cy) of the rectified image, from `P_rect`.
    pub fn intrinsics(&self) -> (f64, f64, f64, f64) {
        let p = &self.p_rect;
        (p[(0, 0)], p[(1, 1)], p[(0, 2)], p[(1, 2)])
    }
}

/// `calib_velo_to_cam.txt`: Velodyne coordinates (x forward, y left, z up) to camera 0.
pub fn velo_to_cam(file: &CalibFile) -> Result<Matrix4<f64>> {
    let r = Matrix3::from_row_slice(file.get("R", 9)?);
    let t = Vector3::from_row_slice(file.get("T", 3)?);
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAM_TO_CAM: &str = "calib_time: 09-Jan-2012 13:57:47\n\
        S_rect_02: 1.242000e+03 3.750000e+02\n\
        R_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01\n\
        P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03\n";

    #[test]
    fn a_cam_to_cam_file_gives_the_left_camera_and_skips_the_time() {
        let f = CalibFile::parse(CAM_TO_CAM, Path::new("calib_cam_to_cam.txt")).unwrap();
        assert!(f.get("calib_time", 0).is_err());
        let cam = RectifiedCamera::from_cam_to_cam(&f, Camera::Left).unwrap();
        assert_eq!(cam.size, (1242, 375));
        assert_eq!(cam.intrinsics(), (721.5377, 721.5377, 609.5593, 172.854));
        assert_eq!(cam.p_rect[(0, 3)], 44.85728);
        assert_eq!(cam.r_rect_00[(0, 1)], 9.837760e-03);
        assert_eq!(cam.r_rect_00[(3, 3)], 1.0);
    }

    #[test]
    fn a_missing_or_short_entry_names_the_key_and_the_file() {
        let f = CalibFile::parse(CAM_TO_CAM, Path::new("x/calib_cam_to_cam.txt")).unwrap();
        let e = RectifiedCamera::from_cam_to_cam(&f, Camera::Right).unwrap_err().to_string();
        assert!(e.contains("x/calib_cam_to_cam.txt") && e.contains("P_rect_03"), "{e}");
        let short = CalibFile::parse("R: 1 0 0\nT: 0 0 0\n", Path::new("v.txt")).unwrap();
        let e = velo_to_cam(&short).unwrap_err().to_string();
        assert!(e.contains("v.txt:1") && e.contains("3 numbers, expected 9"), "{e}");
        assert!(CalibFile::parse("no colon here\n", Path::new("c.txt")).unwrap_err().to_string().contains("c.txt:1"));
    }
}
