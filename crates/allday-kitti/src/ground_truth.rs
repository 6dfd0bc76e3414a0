//! Depth ground truth for KITTI raw frames, as Monodepth2's `export_gt_depth.py` makes it:
//! the Velodyne scan projected into the rectified colour image (its `eigen` split), or the
//! KITTI depth benchmark's annotated maps (its `eigen_benchmark` split, "improved" ground
//! truth).

use crate::calib::RectifiedCamera;
use crate::error::{KittiError, Result};
use nalgebra::{Matrix4, Vector4};
use std::collections::HashMap;
use std::path::Path;

/// A row-major depth map in metres, 0 where there is no value.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width * height` values.
    pub data: Vec<f32>,
}

/// Projects a Velodyne scan into `camera`'s rectified image, step for step as Monodepth2's
/// `generate_depth_map(calib_dir, velo_filename, cam, vel_depth=True)`:
///
/// - points behind the scanner (x < 0) are dropped; the rest are carried by
///   `P_rect . R_rect_00 . velo_to_cam` and divided by their camera depth;
/// - the value kept is the point's Velodyne **x** (forward distance), not its camera z
///   (`vel_depth=True`, what the export writes for the Eigen split);
/// - pixel coordinates are rounded half to even (numpy's `round`) and then shifted by -1
///   ("the exact same value as KITTI matlab code"); points off the image are dropped;
/// - several points on one pixel: the smallest value, where "one pixel" is decided by
///   Monodepth2's linear index `row * (width - 1) + col - 1`, which also pairs the last
///   column of a row with the first of the next (the smallest value of such a pair goes
///   to the pixel of the pair's first point; both columns fall outside the Garg crop);
/// - negative values become 0.
///
/// The image size is `camera.size` (`S_rect_0N`).
pub fn velodyne_depth(camera: &RectifiedCamera, velo_to_cam: &Matrix4<f64>, points: &[[f32; 4]]) -> DepthImage {
    let (w, h) = camera.size;
    let p_velo_to_image = camera.p_rect * camera.r_rect_00 * velo_to_cam;
    let mut data = vec![0f64; w * h];
    // (first pixel, smallest value, count) per Monodepth2 index, in the points' order.
    let mut groups: HashMap<i64, (usize, f64, usize)> = HashMap::new();
    for p in points.iter().filter(|p| p[0] >= 0.0) {
        let v = p_velo_to_image * Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
        let (u, r) = ((v[0] / v[2]).round_ties_even() - 1.0, (v[1] / v[2]).round_ties_even() - 1.0);
        if !(u >= 0.0 && r >= 0.0 && u < w as f64 && r < h as f64) {
            continue;
        }
        let (col, row) = (u as usize, r as usize);
        let value = p[0] as f64;
        data[row * w + col] = value;
        let key = row as i64 * (w as i64 - 1) + col as i64 - 1;
        let g = groups.entry(key).or_insert((row * w + col, value, 0));
        g.1 = g.1.min(value);
        g.2 += 1;
    }
    for (pixel, min, count) in groups.into_values() {
        if count > 1 {
            data[pixel] = min;
        }
    }
    DepthImage { width: w, height: h, data: data.into_iter().map(|d| d.max(0.0) as f32).collect() }
}

/// Reads a KITTI depth PNG (16-bit grey, metres x 256, 0 = none): the depth benchmark's
/// annotated maps (`proj_depth/groundtruth/image_02/<frame>.png`).
pub fn read_depth_png(path: &Path) -> Result<DepthImage> {
    let img = image::open(path).map_err(|source| KittiError::Image { path: path.to_path_buf(), source })?;
    if !matches!(img.color(), image::ColorType::L16) {
        return Err(KittiError::format(path, None, format!("must be 16-bit grey (depth x 256), is {:?}", img.color())));
    }
    let img = img.into_luma16();
    let (width, height) = (img.width() as usize, img.height() as usize);
    Ok(DepthImage { width, height, data: img.pixels().map(|p| p.0[0] as f32 / 256.0).collect() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3x4;

    /// A 6x4 camera looking along Velodyne x (f = 2 px, centre (2, 1)), no rectification.
    fn camera() -> (RectifiedCamera, Matrix4<f64>) {
        let p_rect = Matrix3x4::new(2.0, 0.0, 2.0, 0.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        let cam = RectifiedCamera { p_rect, r_rect_00: Matrix4::identity(), size: (6, 4) };
        // Velodyne (x fwd, y left, z up) -> camera (x right, y down, z fwd).
        #[rustfmt::skip]
        let velo = Matrix4::new(
            0.0, -1.0, 0.0, 0.0,
            0.0, 0.0, -1.0, 0.0,
            1.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 1.0,
        );
        (cam, velo)
    }

    /// The Velodyne point at forward distance `x` whose unrounded projection is (u, v).
    fn point_at(u: f64, v: f64, x: f32) -> [f32; 4] {
        // u = 2 * (-y) / x + 2, v = 2 * (-z) / x + 1
        [x, (-(u - 2.0) * x as f64 / 2.0) as f32, (-(v - 1.0) * x as f64 / 2.0) as f32, 0.3]
    }

    #[test]
    fn a_point_lands_one_pixel_up_and_left_of_its_projection_rounded_half_to_even() {
        let (cam, velo) = camera();
        // (3.5, 2.5) rounds to (4, 2) -> pixel (col 3, row 1); (2.5, 1.5) to (2, 2) -> (1, 1).
        let d = velodyne_depth(&cam, &velo, &[point_at(3.5, 2.5, 8.0), point_at(2.5, 1.5, 4.0)]);
        let at = |c: usize, r: usize| d.data[r * 6 + c];
        assert_eq!((d.width, d.height), (6, 4));
        assert_eq!(at(3, 1), 8.0);
        assert_eq!(at(1, 1), 4.0);
        assert_eq!(d.data.iter().filter(|&&v| v > 0.0).count(), 2);
    }

    #[test]
    fn behind_off_image_and_duplicate_points_follow_monodepth2() {
        let (cam, velo) = camera();
        let pts = [
            [-3.0, 0.0, 0.0, 0.0],   // behind the scanner
            point_at(0.2, 1.0, 5.0), // rounds to column 0 -> -1: off the image
            point_at(4.0, 2.0, 9.0), // pixel (3, 1)
            point_at(3.9, 2.1, 6.0), // the same pixel, nearer: kept
            point_at(4.1, 1.9, 7.0), // the same pixel, last written, not the smallest
        ];
        let d = velodyne_depth(&cam, &velo, &pts);
        assert_eq!(d.data[6 + 3], 6.0);
        assert_eq!(d.data.iter().filter(|&&v| v > 0.0).count(), 1);
    }

    #[test]
    fn monodepth2s_index_pairs_a_rows_last_column_with_the_next_rows_first() {
        let (cam, velo) = camera();
        // Pixel (col 5, row 0) and pixel (col 0, row 1) share the index 0 * 5 + 5 - 1 = 4 = 1 * 5 + 0 - 1.
        let pts = [point_at(6.0, 1.0, 9.0), point_at(1.0, 2.0, 3.0)];
        let d = velodyne_depth(&cam, &velo, &pts);
        assert_eq!(d.data[5], 3.0, "the pair's minimum goes to the first point's pixel");
        assert_eq!(d.data[6], 3.0, "the second keeps its own value");
    }

    #[test]
    fn a_depth_png_is_metres_times_256() {
        let scratch = tempfile::Builder::new().prefix("allday-kitti-png-").tempdir().unwrap();
        let dir = scratch.path().to_path_buf();
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("0000000005.png");
        let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(2, 1, vec![0u16, 2560]).unwrap();
        img.save(&path).unwrap();
        let d = read_depth_png(&path).unwrap();
        assert_eq!((d.width, d.height, d.data.clone()), (2, 1, vec![0.0, 10.0]));
        image::RgbImage::new(2, 1).save(&path).unwrap();
        let e = read_depth_png(&path).unwrap_err().to_string();
        assert!(e.contains("0000000005.png") && e.contains("16-bit"), "{e}");
    }
}
