//! The SDK's camera models and extrinsics, shipped inside this crate (FORMAT.md §4.2, §5).
//!
//! The files under `data/models` and `data/extrinsics` are byte-for-byte copies of the
//! Oxford RobotCar SDK's (commit 16ce332, CC BY-NC-SA 4.0, University of Oxford; see
//! `data/LICENSE-robotcar-sdk`). Parsers for user-supplied copies are here too.

use crate::error::{Result, RobotcarError};
use crate::transform::{XyzRpy, matrix_from_xyzrpy, rigid_inverse};
use nalgebra::Matrix4;
use std::path::Path;

macro_rules! data_files {
    ($dir:literal: $($name:literal),* $(,)?) => {
        &[$(($name, include_str!(concat!("../data/", $dir, "/", $name, ".txt")))),*]
    };
}

const MODELS: &[(&str, &str)] = data_files!("models":
    "stereo_narrow_left", "stereo_narrow_right", "stereo_wide_left", "stereo_wide_right",
    "mono_left", "mono_right", "mono_rear");

const EXTRINSICS: &[(&str, &str)] = data_files!("extrinsics":
    "stereo", "mono_left", "mono_right", "mono_rear", "lms_front", "lms_rear", "ldmrs", "ins",
    "radar", "velodyne_left", "velodyne_right");

/// Size and hashes of each model's distortion look-up table (shared/robotcar/README.md):
/// (model, width, height, sha256).
pub const LUT_HASHES: &[(&str, usize, usize, &str)] = &[
    ("stereo_narrow_left", 1280, 960, "262f411c312d4aa45caab9c1059c57eea53fc8dfbd75ceca906f1218b7be33e0"),
    ("stereo_narrow_right", 1280, 960, "3edbed4e977cbc3461e4d5ac76adae7689144cfaba429a478df7a36a0b07cee4"),
    ("stereo_wide_left", 1280, 960, "ab932f2c0d5e72583219a0753a3fb24f5ca374f567d7cbcd8aa98cbcb62a120c"),
    ("stereo_wide_right", 1280, 960, "397496d257d4440e135ec6fbcb1a5cf13c800afc0daaa70f7ac72b9db04a6aa0"),
    ("mono_left", 1024, 1024, "c58392cd60eb510d69476a3b8f075462fd824a0d8e872eedf912cbbca6457345"),
    ("mono_rear", 1024, 1024, "76b8a957d3ad68939772e0abc55c13a592bd9a574a4d3726e46745248ed1403d"),
    ("mono_right", 1024, 1024, "27a1e1cc56697b5460a9f2d11bd7830bc42a8a15a82de6b16419949955696b14"),
];

/// A camera of the rig: the image directory, its Bayer pattern, its model and extrinsics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Camera {
    /// `stereo/left`: the wide pair's left lens (model `stereo_wide_left`).
    StereoLeft,
    /// `stereo/centre`: the narrow pair's left lens (model `stereo_narrow_left`).
    StereoCentre,
    /// `stereo/right` (the SDK uses model `stereo_wide_right`).
    StereoRight,
    /// `mono_left` fisheye.
    MonoLeft,
    /// `mono_right` fisheye.
    MonoRight,
    /// `mono_rear` fisheye.
    MonoRear,
}

impl Camera {
    /// All cameras.
    pub const ALL: [Camera; 6] = [
        Camera::StereoLeft,
        Camera::StereoCentre,
        Camera::StereoRight,
        Camera::MonoLeft,
        Camera::MonoRight,
        Camera::MonoRear,
    ];

    /// Parses a directory name as the SDK does (`stereo/left`, `stereo/centre`, `stereo/right`,
    /// `mono_left`, `mono_right`, `mono_rear`); errors name the argument.
    pub fn from_name(name: &str) -> Result<Camera> {
        Camera::ALL.into_iter().find(|c| c.directory() == name.trim_end_matches('/')).ok_or_else(|| {
            let known: Vec<&str> = Camera::ALL.iter().map(|c| c.directory()).collect();
            RobotcarError::invalid("camera", format!("unknown camera `{name}`, expected one of {}", known.join(", ")))
        })
    }

    /// The image directory inside a traversal.
    pub fn directory(self) -> &'static str {
        match self {
            Camera::StereoLeft => "stereo/left",
            Camera::StereoCentre => "stereo/centre",
            Camera::StereoRight => "stereo/right",
            Camera::MonoLeft => "mono_left",
            Camera::MonoRight => "mono_right",
            Camera::MonoRear => "mono_rear",
        }
    }

    /// The `*.timestamps` file name (all stereo lenses share `stereo.timestamps`).
    pub fn timestamps_file(self) -> &'static str {
        match self {
            Camera::StereoLeft | Camera::StereoCentre | Camera::StereoRight => "stereo.timestamps",
            Camera::MonoLeft => "mono_left.timestamps",
            Camera::MonoRight => "mono_right.timestamps",
            Camera::MonoRear => "mono_rear.timestamps",
        }
    }

    /// The camera model the SDK picks for the directory (FORMAT.md §3.3).
    pub fn model_name(self) -> &'static str {
        match self {
            Camera::StereoLeft => "stereo_wide_left",
            Camera::StereoCentre => "stereo_narrow_left",
            Camera::StereoRight => "stereo_wide_right",
            Camera::MonoLeft => "mono_left",
            Camera::MonoRight => "mono_right",
            Camera::MonoRear => "mono_rear",
        }
    }

    /// The extrinsics file (vehicle -> camera).
    pub fn extrinsics_name(self) -> &'static str {
        match self {
            Camera::StereoLeft | Camera::StereoCentre | Camera::StereoRight => "stereo",
            Camera::MonoLeft => "mono_left",
            Camera::MonoRight => "mono_right",
            Camera::MonoRear => "mono_rear",
        }
    }

    /// The Bayer pattern of the raw images: GBRG for the stereo lenses, RGGB for the monos.
    pub fn bayer_pattern(self) -> crate::demosaic::BayerPattern {
        match self {
            Camera::StereoLeft | Camera::StereoCentre | Camera::StereoRight => crate::demosaic::BayerPattern::Gbrg,
            _ => crate::demosaic::BayerPattern::Rggb,
        }
    }

    /// The raw image size (width, height).
    pub fn image_size(self) -> (usize, usize) {
        match self {
            Camera::StereoLeft | Camera::StereoCentre | Camera::StereoRight => (1280, 960),
            _ => (1024, 1024),
        }
    }
}

/// A camera model: pinhole intrinsics of the undistorted image and `G_camera_image`, which
/// maps the image frame (x right, y down, z forward: OpenCV's) into the camera's x-forward frame.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraModel {
    /// The model's name (`stereo_wide_left`, ...).
    pub name: String,
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image frame -> camera base frame.
    pub g_camera_image: Matrix4<f64>,
}

impl CameraModel {
    /// The model shipped with this crate, by model name.
    pub fn builtin(name: &str) -> Result<CameraModel> {
        let (_, text) = MODELS.iter().find(|(n, _)| *n == name).ok_or_else(|| {
            let known: Vec<&str> = MODELS.iter().map(|(n, _)| *n).collect();
            RobotcarError::invalid(
                "model",
                format!("unknown camera model `{name}`, expected one of {}", known.join(", ")),
            )
        })?;
        CameraModel::parse(name, text, Path::new(&format!("data/models/{name}.txt")))
    }

    /// The model the SDK uses for `camera`.
    pub fn for_camera(camera: Camera) -> CameraModel {
        CameraModel::builtin(camera.model_name()).expect("shipped models parse (tested)")
    }

    /// Parses a model file: line 1 `fx fy cx cy`, lines 2-5 the 4x4 `G_camera_image`.
    pub fn parse(name: &str, text: &str, path: &Path) -> Result<CameraModel> {
        let lines: Vec<(usize, Vec<&str>)> = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.split_whitespace().collect::<Vec<_>>()))
            .filter(|(_, f)| !f.is_empty())
            .collect();
        if lines.len() != 5 {
            return Err(RobotcarError::parse(path, 0, format!("expected 5 non-empty lines, found {}", lines.len())));
        }
        let numbers = |(line, fields): &(usize, Vec<&str>), n: usize| -> Result<Vec<f64>> {
            if fields.len() != n {
                return Err(RobotcarError::parse(path, *line, format!("expected {n} numbers, found {}", fields.len())));
            }
            fields
                .iter()
                .map(|f| match f.parse::<f64>() {
                    Ok(v) if v.is_finite() => Ok(v),
                    _ => Err(RobotcarError::parse(path, *line, format!("`{f}` is not a finite number"))),
                })
                .collect()
        };
        let k = numbers(&lines[0], 4)?;
        if !(k[0] > 0.0 && k[1] > 0.0) {
            return Err(RobotcarError::parse(path, lines[0].0, "focal lengths must be positive"));
        }
        let mut g = Matrix4::zeros();
        for r in 0..4 {
            for (c, v) in numbers(&lines[r + 1], 4)?.into_iter().enumerate() {
                g[(r, c)] = v;
            }
        }
        crate::transform::isometry_from_matrix(&g, "G_camera_image")
            .map_err(|e| RobotcarError::parse(path, lines[1].0, e.to_string()))?;
        Ok(CameraModel { name: name.to_string(), fx: k[0], fy: k[1], cx: k[2], cy: k[3], g_camera_image: g })
    }

    /// `C = inv(G_camera_image)`: camera base frame -> image (OpenCV) frame.
    pub fn image_from_camera(&self) -> Matrix4<f64> {
        rigid_inverse(&self.g_camera_image)
    }

    /// The intrinsics for an undistorted image of `width x height`.
    pub fn intrinsics(&self, width: usize, height: usize) -> Result<allday_base::Intrinsics> {
        Ok(allday_base::Intrinsics::new(self.fx, self.fy, self.cx, self.cy, width, height)?)
    }
}

/// Parses an extrinsics file: one line `x y z roll pitch yaw` (a missing final newline is fine).
pub fn parse_extrinsics(text: &str, path: &Path) -> Result<XyzRpy> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let Some((i, line)) = lines.next() else {
        return Err(RobotcarError::parse(path, 1, "empty file, expected `x y z roll pitch yaw`"));
    };
    if let Some((j, _)) = lines.next() {
        return Err(RobotcarError::parse(path, j + 1, "expected a single line `x y z roll pitch yaw`"));
    }
    let fields: Vec<&str> = line.split_whitespace().collect();
    if fields.len() != 6 {
        return Err(RobotcarError::parse(
            path,
            i + 1,
            format!("expected 6 numbers (x y z roll pitch yaw), found {}", fields.len()),
        ));
    }
    let mut v = [0.0; 6];
    for (k, f) in fields.iter().enumerate() {
        v[k] = match f.parse::<f64>() {
            Ok(x) if x.is_finite() => x,
            _ => return Err(RobotcarError::parse(path, i + 1, format!("`{f}` is not a finite number"))),
        };
    }
    Ok(v)
}

/// The shipped extrinsics of `sensor` (`stereo`, `mono_left`, `lms_front`, `ins`, ...) as the
/// SDK's 4x4 matrix `E_sensor` (sensor -> vehicle for LiDARs and the INS, vehicle -> camera
/// for the cameras; FORMAT.md §5.1).
pub fn extrinsics(sensor: &str) -> Result<Matrix4<f64>> {
    let (_, text) = EXTRINSICS.iter().find(|(n, _)| *n == sensor).ok_or_else(|| {
        let known: Vec<&str> = EXTRINSICS.iter().map(|(n, _)| *n).collect();
        RobotcarError::invalid("sensor", format!("unknown sensor `{sensor}`, expected one of {}", known.join(", ")))
    })?;
    Ok(matrix_from_xyzrpy(&parse_extrinsics(text, Path::new(&format!("data/extrinsics/{sensor}.txt")))?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_file_parses() {
        for (name, _) in MODELS {
            let m = CameraModel::builtin(name).unwrap();
            assert!(m.fx >= 400.0);
        }
        for (name, _) in EXTRINSICS {
            extrinsics(name).unwrap();
        }
        for camera in Camera::ALL {
            assert_eq!(Camera::from_name(camera.directory()).unwrap(), camera);
            let _ = CameraModel::for_camera(camera);
        }
    }

    #[test]
    fn bad_files_name_their_line() {
        let p = Path::new("m.txt");
        let e = CameraModel::parse("m", "1 2 3\n", p).unwrap_err().to_string();
        assert!(e.contains("expected 5 non-empty lines"), "{e}");
        let e = CameraModel::parse("m", "1 1 3 4\n1 0 0 0\n0 1 0 0\n0 0 1 x\n0 0 0 1\n", p).unwrap_err().to_string();
        assert_eq!(e, "m.txt:4: `x` is not a finite number");
        let e = parse_extrinsics("1 2 3 4 5", p).unwrap_err().to_string();
        assert_eq!(e, "m.txt:1: expected 6 numbers (x y z roll pitch yaw), found 5");
        let e = Camera::from_name("stereo/middle").unwrap_err().to_string();
        assert!(e.contains("unknown camera `stereo/middle`"), "{e}");
    }
}
