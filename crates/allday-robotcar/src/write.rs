//! Writing a recording in the RobotCar on-disk layout, so that a synthetic drive (or any
//! other source) can go through the same reader, preparation and ground truth as the real
//! dataset.
//!
//! The recording's world frame is local east-north-up metres anchored at a UTM origin: GPS
//! fixes become `northing = origin_northing + y`, `easting = origin_easting + x`,
//! `down = -(origin_altitude + z)`.

use crate::calibration::Camera;
use crate::error::{Result, RobotcarError};
use crate::lidar::LmsScan;
use crate::poses::{GPS_HEADER, VO_HEADER};
use crate::transform::xyzrpy_from_matrix;
use nalgebra::{Isometry3, Point3};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// One camera frame: its time, the vehicle pose, and the 8-bit RGB image.
#[derive(Clone, Debug)]
pub struct RecordedFrame {
    /// µs.
    pub timestamp: i64,
    /// World <- vehicle (x forward, y right, z down).
    pub world_from_vehicle: Isometry3<f64>,
    /// `3 * width * height` RGB bytes.
    pub rgb: Vec<u8>,
}

/// A drive to write.
#[derive(Clone, Debug)]
pub struct RecordingLayout {
    /// The camera directory the frames are written to (as GBRG mosaics for stereo cameras).
    pub camera: Camera,
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Frames in time order.
    pub frames: Vec<RecordedFrame>,
    /// GPS fixes in the world frame.
    pub gps: Vec<(i64, Point3<f64>)>,
    /// INS-rate vehicle poses (world <- vehicle), written as `gps/ins.csv` when not empty.
    pub ins: Vec<(i64, Isometry3<f64>)>,
    /// `lms_front` scans.
    pub scans: Vec<(i64, LmsScan)>,
    /// UTM northing, easting and altitude of the world origin.
    pub utm_origin: [f64; 3],
}

fn create(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).map_err(|e| RobotcarError::io(path, e))
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| RobotcarError::io(path, e))
}

impl RecordingLayout {
    fn check(&self) -> Result<()> {
        if self.frames.len() < 2 {
            return Err(RobotcarError::invalid("frames", "need at least two frames"));
        }
        for (i, f) in self.frames.iter().enumerate() {
            if f.rgb.len() != 3 * self.width * self.height {
                return Err(RobotcarError::invalid(
                    "frames",
                    format!("frame {i} has {} bytes for {}x{} RGB", f.rgb.len(), self.width, self.height),
                ));
            }
            if i > 0 && f.timestamp <= self.frames[i - 1].timestamp {
                return Err(RobotcarError::invalid(
                    "frames",
                    format!("frame {i}'s timestamp is not after the previous one"),
                ));
            }
        }
        Ok(())
    }

    /// `gps/ins.csv`: the INS frame (`E_ins`: INS -> vehicle) in local north-east-down,
    /// `T(northing, easting, down, roll, pitch, yaw) = M · world_from_vehicle · E_ins`, where
    /// `M` maps the east-north-up world to NED at the UTM origin.
    fn ins_csv(&self) -> Result<String> {
        let [n0, e0, a0] = self.utm_origin;
        let enu_to_ned =
            nalgebra::Matrix4::new(0.0, 1.0, 0.0, n0, 1.0, 0.0, 0.0, e0, 0.0, 0.0, -1.0, -a0, 0.0, 0.0, 0.0, 1.0);
        let e_ins = crate::calibration::extrinsics("ins")?;
        let mut out = crate::poses::INS_HEADER.join(",") + "\n";
        for (t, world_from_vehicle) in &self.ins {
            let pose = enu_to_ned * world_from_vehicle.to_homogeneous() * e_ins;
            let [n, e, d, roll, pitch, yaw] = xyzrpy_from_matrix(&pose)?;
            let (lat, lon) = (51.76 + (n - n0) / 111_200.0, -1.26 + (e - e0) / 68_900.0);
            let _ = writeln!(
                out,
                "{t},INS_SOLUTION_GOOD,{lat:.6},{lon:.6},{:.6},{n:.6},{e:.6},{d:.6},30U,0,0,0,{roll:.9},{pitch:.9},{yaw:.9}",
                -d
            );
        }
        Ok(out)
    }

    /// Writes `<root>/<camera dir>/<t>.png` (Bayer mosaics), `<camera>.timestamps`,
    /// `vo/vo.csv` (each frame relative to the previous one), `gps/gps.csv`, `gps/ins.csv`
    /// (when INS poses are given),
    /// `lms_front.timestamps` and `lms_front/<t>.bin`. Every file is in chunk 1.
    pub fn write(&self, root: &Path) -> Result<()> {
        self.check()?;
        let pattern = self.camera.bayer_pattern();
        let image_dir = root.join(self.camera.directory());
        create(&image_dir)?;
        self.frames.par_iter().try_for_each(|f| {
            let w = self.width;
            pattern
                .mosaic(w, self.height, |x, y| {
                    let i = 3 * (y * w + x);
                    [f.rgb[i], f.rgb[i + 1], f.rgb[i + 2]]
                })
                .write_png(&image_dir.join(format!("{}.png", f.timestamp)))
        })?;
        let timestamps: String = self.frames.iter().map(|f| format!("{} 1\n", f.timestamp)).collect();
        write_text(&root.join(self.camera.timestamps_file()), &timestamps)?;

        create(&root.join("vo"))?;
        let mut vo = VO_HEADER.join(",") + "\n";
        for w in self.frames.windows(2) {
            let motion = (w[0].world_from_vehicle.inverse() * w[1].world_from_vehicle).to_homogeneous();
            let [x, y, z, roll, pitch, yaw] = xyzrpy_from_matrix(&motion)?;
            let _ = writeln!(
                vo,
                "{},{},{x:.9e},{y:.9e},{z:.9e},{roll:.9e},{pitch:.9e},{yaw:.9e}",
                w[1].timestamp, w[0].timestamp
            );
        }
        write_text(&root.join("vo/vo.csv"), &vo)?;

        create(&root.join("gps"))?;
        let [n0, e0, a0] = self.utm_origin;
        let mut gps = GPS_HEADER.join(",") + "\n";
        for (t, p) in &self.gps {
            let (northing, easting, altitude) = (n0 + p.y, e0 + p.x, a0 + p.z);
            // Latitude / longitude are approximate (about 111.2 km per degree of latitude at Oxford).
            let (lat, lon) = (51.76 + p.y / 111_200.0, -1.26 + p.x / 68_900.0);
            let _ = writeln!(
                gps,
                "{t},8,{lat:.6},{lon:.6},{altitude:.6},1.0,1.0,2.0,{northing:.6},{easting:.6},{:.6},30U",
                -altitude
            );
        }
        write_text(&root.join("gps/gps.csv"), &gps)?;
        if !self.ins.is_empty() {
            write_text(&root.join("gps/ins.csv"), &self.ins_csv()?)?;
        }

        let scan_dir = root.join("lms_front");
        create(&scan_dir)?;
        self.scans.par_iter().try_for_each(|(t, scan)| {
            let path = scan_dir.join(format!("{t}.bin"));
            std::fs::write(&path, scan.to_bytes()).map_err(|e| RobotcarError::io(&path, e))
        })?;
        let scans: String = self.scans.iter().map(|(t, _)| format!("{t} 1\n")).collect();
        write_text(&root.join("lms_front.timestamps"), &scans)
    }
}
