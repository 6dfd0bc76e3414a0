//! Where KITTI raw keeps things (the layout of its download, read in place):
//! `<root>/<date>/calib_cam_to_cam.txt`, `<root>/<date>/calib_velo_to_cam.txt`,
//! `<root>/<date>/<drive>/image_0{2,3}/data/<frame>.{png,jpg}`,
//! `<root>/<date>/<drive>/velodyne_points/data/<frame>.bin`, and the depth benchmark's
//! annotated maps merged into it as Monodepth2 expects them,
//! `<root>/<date>/<drive>/proj_depth/groundtruth/image_0{2,3}/<frame>.png`.

use crate::calib::{CalibFile, RectifiedCamera, velo_to_cam};
use crate::error::{KittiError, Result};
use crate::split::SplitEntry;
use nalgebra::Matrix4;
use std::path::{Path, PathBuf};

/// A KITTI raw root folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawRoot {
    root: PathBuf,
}

fn padded(frame: u32) -> String {
    format!("{frame:010}")
}

impl RawRoot {
    /// The root at `root` (it must be a folder).
    pub fn new(root: &Path) -> Result<Self> {
        if !root.is_dir() {
            return Err(KittiError::io(root, std::io::Error::new(std::io::ErrorKind::NotFound, "not a folder")));
        }
        Ok(RawRoot { root: root.to_path_buf() })
    }

    /// The root folder.
    pub fn path(&self) -> &Path {
        &self.root
    }

    /// The image of `entry`'s camera at frame `entry.frame + offset`: the PNG if there is
    /// one, else the JPEG (Monodepth2's users often convert the download to JPEG).
    pub fn image(&self, entry: &SplitEntry, offset: i32) -> Result<PathBuf> {
        let frame = entry.frame as i64 + offset as i64;
        let dir = self.root.join(&entry.folder).join(entry.camera.folder()).join("data");
        let missing = |p: PathBuf| {
            KittiError::io(&p, std::io::Error::new(std::io::ErrorKind::NotFound, "no such image (nor a .jpg)"))
        };
        let Ok(frame) = u32::try_from(frame) else { return Err(missing(dir.join("-1.png"))) };
        let png = dir.join(format!("{}.png", padded(frame)));
        if png.is_file() {
            return Ok(png);
        }
        let jpg = png.with_extension("jpg");
        if jpg.is_file() { Ok(jpg) } else { Err(missing(png)) }
    }

    /// The Velodyne scan of `entry`'s frame.
    pub fn velodyne(&self, entry: &SplitEntry) -> PathBuf {
        self.root.join(&entry.folder).join("velodyne_points").join("data").join(format!("{}.bin", padded(entry.frame)))
    }

    /// The depth benchmark's annotated map of `entry`'s frame (the "improved" ground truth).
    pub fn improved_depth(&self, entry: &SplitEntry) -> PathBuf {
        self.root
            .join(&entry.folder)
            .join("proj_depth")
            .join("groundtruth")
            .join(entry.camera.folder())
            .join(format!("{}.png", padded(entry.frame)))
    }

    /// The calibration of `entry`'s date: its camera and the Velodyne-to-camera-0 transform.
    pub fn calibration(&self, entry: &SplitEntry) -> Result<(RectifiedCamera, Matrix4<f64>)> {
        let dir = self.root.join(entry.date());
        let cam = CalibFile::read(&dir.join("calib_cam_to_cam.txt"))?;
        let velo = CalibFile::read(&dir.join("calib_velo_to_cam.txt"))?;
        Ok((RectifiedCamera::from_cam_to_cam(&cam, entry.camera)?, velo_to_cam(&velo)?))
    }

    /// The rectified camera of `entry`'s date and camera.
    pub fn camera(&self, entry: &SplitEntry) -> Result<RectifiedCamera> {
        let path = self.root.join(entry.date()).join("calib_cam_to_cam.txt");
        RectifiedCamera::from_cam_to_cam(&CalibFile::read(&path)?, entry.camera)
    }
}

/// Writes the calibration files of one date folder: both colour cameras as `camera`
/// (`P_rect_03` with the stereo baseline `baseline_m` folded into its fourth column, as
/// KITTI writes it) and `velo_to_cam`. For tests and for converting one's own drives.
pub fn write_calibration(
    date_dir: &Path,
    camera: &RectifiedCamera,
    baseline_m: f64,
    velo_to_cam: &Matrix4<f64>,
) -> Result<()> {
    std::fs::create_dir_all(date_dir).map_err(|e| KittiError::io(date_dir, e))?;
    let row = |v: &[f64]| v.iter().map(|x| format!("{x:e}")).collect::<Vec<_>>().join(" ");
    let p =
        |m: &nalgebra::Matrix3x4<f64>| row(&(0..3).flat_map(|r| (0..4).map(move |c| m[(r, c)])).collect::<Vec<_>>());
    let mut right = camera.p_rect;
    right[(0, 3)] = -camera.p_rect[(0, 0)] * baseline_m;
    let r_rect: Vec<f64> = (0..3).flat_map(|r| (0..3).map(move |c| camera.r_rect_00[(r, c)])).collect();
    let (w, h) = (camera.size.0 as f64, camera.size.1 as f64);
    let cam_to_cam = format!(
        "calib_time: written by allday-kitti\nR_rect_00: {}\nS_rect_02: {}\nP_rect_02: {}\nS_rect_03: {}\nP_rect_03: {}\n",
        row(&r_rect),
        row(&[w, h]),
        p(&camera.p_rect),
        row(&[w, h]),
        p(&right)
    );
    let r: Vec<f64> = (0..3).flat_map(|i| (0..3).map(move |j| velo_to_cam[(i, j)])).collect();
    let t: Vec<f64> = (0..3).map(|i| velo_to_cam[(i, 3)]).collect();
    let velo = format!("calib_time: written by allday-kitti\nR: {}\nT: {}\n", row(&r), row(&t));
    for (name, text) in [("calib_cam_to_cam.txt", cam_to_cam), ("calib_velo_to_cam.txt", velo)] {
        let path = date_dir.join(name);
        std::fs::write(&path, text).map_err(|e| KittiError::io(&path, e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::Camera;
    use nalgebra::Matrix3x4;

    #[test]
    fn written_calibration_reads_back_and_images_resolve_png_then_jpeg() {
        let scratch = tempfile::Builder::new().prefix("allday-kitti-layout-").tempdir().unwrap();
        let root = scratch.path().to_path_buf();
        let entry =
            SplitEntry { folder: "2011_01_01/2011_01_01_drive_0001_sync".into(), frame: 7, camera: Camera::Left };
        let cam = RectifiedCamera {
            p_rect: Matrix3x4::new(700.0, 0.0, 600.5, 0.0, 0.0, 710.0, 180.25, 0.0, 0.0, 0.0, 1.0, 0.0),
            r_rect_00: Matrix4::identity(),
            size: (1242, 375),
        };
        let mut velo = Matrix4::identity();
        velo[(0, 3)] = -0.27;
        write_calibration(&root.join("2011_01_01"), &cam, 0.54, &velo).unwrap();
        let raw = RawRoot::new(&root).unwrap();
        let (back, v) = raw.calibration(&entry).unwrap();
        assert_eq!(back, cam);
        assert_eq!(v, velo);
        let right = raw.camera(&SplitEntry { camera: Camera::Right, ..entry.clone() }).unwrap();
        assert_eq!(right.p_rect[(0, 3)], -700.0 * 0.54);

        let data = root.join(&entry.folder).join("image_02").join("data");
        std::fs::create_dir_all(&data).unwrap();
        let e = raw.image(&entry, 0).unwrap_err().to_string();
        assert!(e.contains("0000000007.png"), "{e}");
        std::fs::write(data.join("0000000008.jpg"), b"x").unwrap();
        assert_eq!(raw.image(&entry, 1).unwrap(), data.join("0000000008.jpg"));
        std::fs::write(data.join("0000000008.png"), b"x").unwrap();
        assert_eq!(raw.image(&entry, 1).unwrap(), data.join("0000000008.png"));
        assert!(raw.image(&SplitEntry { frame: 0, ..entry.clone() }, -1).is_err());
        assert!(raw.velodyne(&entry).ends_with("velodyne_points/data/0000000007.bin"));
        assert!(raw.improved_depth(&entry).ends_with("proj_depth/groundtruth/image_02/0000000007.png"));
    }
}
