//! A traversal folder read in place (FORMAT.md §1): timestamps, images, scans and pose files.

use crate::calibration::Camera;
use crate::error::{Result, RobotcarError, read_text};
use crate::image::BayerImage;
use crate::lidar::{LmsScan, PoseSource};
use crate::poses::{GpsFix, InsLog, VisualOdometry, read_gps};
use crate::text::{TimestampEntry, parse_timestamps};
use std::path::{Path, PathBuf};

/// Which file supplies the poses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum PoseFile {
    /// `vo/vo.csv` (in every download).
    #[default]
    Vo,
    /// `gps/ins.csv`.
    Ins,
    /// `rtk.csv` (the separate RTK ground-truth release, placed in the traversal folder).
    Rtk,
}

impl PoseFile {
    /// Parses `vo`, `ins` or `rtk`.
    pub fn from_name(name: &str) -> Result<PoseFile> {
        match name {
            "vo" => Ok(PoseFile::Vo),
            "ins" => Ok(PoseFile::Ins),
            "rtk" => Ok(PoseFile::Rtk),
            _ => Err(RobotcarError::invalid("poses", format!("unknown pose source `{name}`, expected vo, ins or rtk"))),
        }
    }

    /// The file's path inside a traversal.
    pub fn relative_path(self) -> &'static str {
        match self {
            PoseFile::Vo => "vo/vo.csv",
            PoseFile::Ins => "gps/ins.csv",
            PoseFile::Rtk => "rtk.csv",
        }
    }
}

/// One traversal's folder, with every download chunk extracted into it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Traversal {
    /// The folder (named after the start time, e.g. `2014-12-16-18-44-24`).
    pub root: PathBuf,
}

impl Traversal {
    /// Opens a traversal folder (it must exist).
    pub fn open(root: &Path) -> Result<Traversal> {
        if !root.is_dir() {
            return Err(RobotcarError::io(
                root,
                std::io::Error::new(std::io::ErrorKind::NotFound, "not a traversal folder"),
            ));
        }
        Ok(Traversal { root: root.to_path_buf() })
    }

    /// The folder's name (the traversal's start time).
    pub fn name(&self) -> String {
        self.root.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
    }

    /// A camera's frames (`stereo.timestamps`, `mono_*.timestamps`).
    pub fn camera_timestamps(&self, camera: Camera) -> Result<Vec<TimestampEntry>> {
        let path = self.root.join(camera.timestamps_file());
        parse_timestamps(&read_text(&path)?, &path)
    }

    /// A LiDAR's scans (`lms_front.timestamps`, ...).
    pub fn lidar_timestamps(&self, lidar: &str) -> Result<Vec<TimestampEntry>> {
        let path = self.root.join(format!("{lidar}.timestamps"));
        parse_timestamps(&read_text(&path)?, &path)
    }

    /// Where a frame's raw image is.
    pub fn image_path(&self, camera: Camera, timestamp: i64) -> PathBuf {
        self.root.join(camera.directory()).join(format!("{timestamp}.png"))
    }

    /// Where a scan is.
    pub fn scan_path(&self, lidar: &str, timestamp: i64) -> PathBuf {
        self.root.join(lidar).join(format!("{timestamp}.bin"))
    }

    /// A frame's raw mosaic, or `None` when its chunk was not downloaded (its size is checked
    /// against the distortion table when it is undistorted).
    pub fn read_image(&self, camera: Camera, timestamp: i64) -> Result<Option<BayerImage>> {
        let path = self.image_path(camera, timestamp);
        if !path.exists() {
            return Ok(None);
        }
        BayerImage::read_png(&path).map(Some)
    }

    /// A scan, or `None` when its file is missing.
    pub fn read_scan(&self, lidar: &str, timestamp: i64) -> Result<Option<LmsScan>> {
        let path = self.scan_path(lidar, timestamp);
        if !path.exists() {
            return Ok(None);
        }
        LmsScan::read(&path).map(Some)
    }

    /// `vo/vo.csv`.
    pub fn vo(&self) -> Result<VisualOdometry> {
        VisualOdometry::read(&self.root.join(PoseFile::Vo.relative_path()))
    }

    /// `gps/gps.csv`.
    pub fn gps(&self) -> Result<Vec<GpsFix>> {
        read_gps(&self.root.join("gps/gps.csv"))
    }

    /// `gps/ins.csv`, or `None` when the traversal has none.
    pub fn ins(&self) -> Result<Option<InsLog>> {
        let path = self.root.join(PoseFile::Ins.relative_path());
        if path.exists() { InsLog::read_ins(&path).map(Some) } else { Ok(None) }
    }

    /// The pose source read from `file`.
    pub fn pose_source(&self, file: PoseFile) -> Result<PoseSource> {
        let path = self.root.join(file.relative_path());
        Ok(match file {
            PoseFile::Vo => PoseSource::Vo(VisualOdometry::read(&path)?),
            PoseFile::Ins => PoseSource::Ins(InsLog::read_ins(&path)?),
            PoseFile::Rtk => PoseSource::Ins(InsLog::read_rtk(&path)?),
        })
    }
}
