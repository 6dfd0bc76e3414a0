//! LiDAR depth ground truth: `lms_front` push-broom scans accumulated over a time window,
//! moved into the camera through the extrinsics chain, projected, and rasterised keeping the
//! nearest return per pixel (FORMAT.md §5.3, §7).
//!
//! With VO poses a point `x_L` of the scan at `t_i` lands in the image frame at `t_0` as
//! `C · E_cam · inv(V(t_0)) · V(t_i) · E_laser · x_L`; with INS or RTK poses as
//! `C · E_cam · E_ins · inv(I(t_0)) · I(t_i) · inv(E_ins) · E_laser · x_L`.

use crate::calibration::{Camera, CameraModel, extrinsics};
use crate::error::{Result, RobotcarError, read_file};
use crate::poses::{InsLog, PoseMode, VisualOdometry};
use crate::text::TimestampEntry;
use crate::transform::rigid_inverse;
use allday_base::Intrinsics;
use nalgebra::{Matrix4, Vector4};
use std::path::Path;

/// One `lms_front` / `lms_rear` scan: points in the scanner's plane and their reflectance.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LmsScan {
    /// (x, y) in metres in the scanner frame (z = 0).
    pub points: Vec<[f64; 2]>,
    /// Reflectance per point.
    pub reflectance: Vec<f64>,
}

impl LmsScan {
    /// Decodes a `.bin` scan: little-endian f64 triples (x, y, reflectance).
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<LmsScan> {
        if !bytes.len().is_multiple_of(24) {
            return Err(RobotcarError::parse(
                path,
                0,
                format!(
                    "{} bytes is not a whole number of (x, y, reflectance) f64 triples (24 bytes each)",
                    bytes.len()
                ),
            ));
        }
        let n = bytes.len() / 24;
        let mut scan = LmsScan { points: Vec::with_capacity(n), reflectance: Vec::with_capacity(n) };
        let (values, _) = bytes.as_chunks::<8>();
        for (k, triple) in values.chunks_exact(3).enumerate() {
            let [x, y, r] = [0, 1, 2].map(|i| f64::from_le_bytes(triple[i]));
            if !(x.is_finite() && y.is_finite() && r.is_finite()) {
                return Err(RobotcarError::parse(path, 0, format!("point {k} is not finite: ({x}, {y}, {r})")));
            }
            scan.points.push([x, y]);
            scan.reflectance.push(r);
        }
        Ok(scan)
    }

    /// Reads a `.bin` scan.
    pub fn read(path: &Path) -> Result<LmsScan> {
        LmsScan::from_bytes(&read_file(path)?, path)
    }

    /// The `.bin` encoding.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(24 * self.points.len());
        for (p, r) in self.points.iter().zip(&self.reflectance) {
            for v in [p[0], p[1], *r] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }
}

/// The poses that carry scans to the image time.
#[derive(Clone, Debug)]
pub enum PoseSource {
    /// Stereo visual odometry (poses of the vehicle frame).
    Vo(VisualOdometry),
    /// INS (`gps/ins.csv`) or RTK (`rtk.csv`) poses of the INS frame.
    Ins(InsLog),
}

impl PoseSource {
    /// `inv(P(origin)) · P(t)` per request.
    pub fn relative_poses(&self, requests: &[i64], origin: i64, mode: PoseMode) -> Result<Vec<Matrix4<f64>>> {
        match self {
            PoseSource::Vo(vo) => vo.relative_poses(requests, origin, mode),
            PoseSource::Ins(log) => log.relative_poses(requests, origin, mode),
        }
    }

    /// The times a `Corrected` pose can connect to `origin`: its gap-free VO segment, or the
    /// INS samples' span; `None` when `origin` itself has no pose.
    pub fn span(&self, origin: i64) -> Option<std::ops::RangeInclusive<i64>> {
        let span = match self {
            PoseSource::Vo(vo) => {
                let t = vo.trajectory();
                let seg = &t.segments[t.segment_of(origin)?];
                *seg.timestamps.first()?..=*seg.timestamps.last()?
            }
            PoseSource::Ins(log) => log.samples.first()?.timestamp..=log.samples.last()?.timestamp,
        };
        span.contains(&origin).then_some(span)
    }

    /// The chain factors around the bracket: (image <- pose-source frame, pose-source frame
    /// <- laser), given `C · E_cam`.
    fn chain(&self, image_from_vehicle: &Matrix4<f64>, e_laser: &Matrix4<f64>) -> Result<(Matrix4<f64>, Matrix4<f64>)> {
        Ok(match self {
            PoseSource::Vo(_) => (*image_from_vehicle, *e_laser),
            PoseSource::Ins(_) => {
                let e_ins = extrinsics("ins")?;
                (image_from_vehicle * e_ins, rigid_inverse(&e_ins) * e_laser)
            }
        })
    }
}

/// Which projected points are kept and how they map to pixels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PixelRule {
    /// The SDK's `CameraModel.project` test (z >= 0, 0.5 <= u <= W, 0.5 <= v <= H) and the
    /// lineage scripts' pixel `round(u) - 1, round(v) - 1`.
    SdkCompat,
    /// z > 0, pixel centres at integers: u in [-0.5, W - 0.5), v in [-0.5, H - 0.5), pixel
    /// `floor(u + 0.5)`. The default.
    #[default]
    Corrected,
}

/// Settings of the ground-truth recipe.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundTruthConfig {
    /// Scans from `t - before_us` ...
    pub before_us: i64,
    /// ... to `t + after_us` (inclusive) are accumulated.
    pub after_us: i64,
    /// Pose interpolation and scan pairing.
    pub mode: PoseMode,
    /// Projection bounds and pixel rounding.
    pub pixels: PixelRule,
    /// Optional removal of returns seen through gaps in nearer surfaces (off by default:
    /// the SDK and the paper's lineage keep every nearest return).
    pub occlusion: Option<OcclusionFilter>,
}

/// Drops a return when a return within `radius` pixels (full resolution) is nearer by more
/// than `tolerance` (relative): accumulated scans see surfaces, such as a wall behind a tree,
/// that the camera does not, and their points show through the gaps between the nearer
/// surface's points. The radius scales with the image width (`radius * width / 1280`, at
/// least 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OcclusionFilter {
    /// Window half-size in pixels of a 1280-pixel-wide image.
    pub radius: usize,
    /// Relative depth margin.
    pub tolerance: f32,
}

impl Default for OcclusionFilter {
    fn default() -> Self {
        OcclusionFilter { radius: 8, tolerance: 0.1 }
    }
}

impl OcclusionFilter {
    /// Applies the filter to a depth map.
    pub fn apply(&self, depth: &mut SparseDepth) -> Result<()> {
        let (w, h) = (depth.width, depth.height);
        if depth.data.len() != w * h {
            return Err(RobotcarError::invalid("depth", format!("{} values for {w}x{h}", depth.data.len())));
        }
        let r = ((self.radius * w) as f64 / 1280.0).round().max(1.0) as usize;
        // Separable window minimum (0 = no return is ignored).
        let near = |a: f32, b: f32| {
            if a <= 0.0 {
                b
            } else if b <= 0.0 {
                a
            } else {
                a.min(b)
            }
        };
        let mut rows = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut m = 0.0;
                for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                    m = near(m, depth.data[y * w + xx]);
                }
                rows[y * w + x] = m;
            }
        }
        let original = depth.data.clone();
        for y in 0..h {
            for x in 0..w {
                let d = original[y * w + x];
                if d <= 0.0 {
                    continue;
                }
                let mut m = 0.0;
                for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                    m = near(m, rows[yy * w + x]);
                }
                if d > m * (1.0 + self.tolerance) {
                    depth.data[y * w + x] = 0.0;
                }
            }
        }
        Ok(())
    }
}

impl Default for GroundTruthConfig {
    /// The SDK script's +/-10 s window, corrected poses and pixels.
    fn default() -> Self {
        GroundTruthConfig {
            before_us: 10_000_000,
            after_us: 10_000_000,
            mode: PoseMode::Corrected,
            pixels: PixelRule::Corrected,
            occlusion: None,
        }
    }
}

impl GroundTruthConfig {
    /// Everything as the SDK's `project_laser_into_camera.py` does it (+/-10 s, zero-order
    /// hold, the scan/pose off-by-one, its bounds).
    pub fn sdk_compat() -> Self {
        GroundTruthConfig { mode: PoseMode::SdkCompat, pixels: PixelRule::SdkCompat, ..Default::default() }
    }
}

/// A sparse depth map: metric z per pixel, 0 where no LiDAR return landed.
#[derive(Clone, Debug, PartialEq)]
pub struct SparseDepth {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Depth per pixel, row by row, metres (0 = none).
    pub data: Vec<f32>,
}

impl SparseDepth {
    /// Pixels with a return.
    pub fn valid_pixels(&self) -> usize {
        self.data.iter().filter(|&&d| d > 0.0).count()
    }

    /// The pixel (column, row) a point lands on, and its depth, under `rule`.
    pub fn pixel_of(p: &[f64; 3], k: &Intrinsics, rule: PixelRule) -> Option<(usize, usize, f32)> {
        let (w, h) = (k.width as f64, k.height as f64);
        let z = p[2];
        let in_front = match rule {
            PixelRule::SdkCompat => z >= 0.0,
            PixelRule::Corrected => z > 0.0,
        };
        if !in_front {
            return None;
        }
        let u = k.fx * p[0] / z + k.cx;
        let v = k.fy * p[1] / z + k.cy;
        let (c, r) = match rule {
            PixelRule::SdkCompat => {
                if !(u >= 0.5 && u <= w && v >= 0.5 && v <= h) {
                    return None;
                }
                // numpy rounds half to even; the `- 1` makes the SDK's 1-based test a 0-based
                // index. u = 0.5 rounds to 0, index -1, which numpy would wrap to the last
                // column: such points are dropped here.
                let (c, r) = (u.round_ties_even() as usize, v.round_ties_even() as usize);
                if c == 0 || r == 0 {
                    return None;
                }
                (c - 1, r - 1)
            }
            PixelRule::Corrected => {
                if !(u >= -0.5 && u < w - 0.5 && v >= -0.5 && v < h - 0.5) {
                    return None;
                }
                ((u + 0.5).floor() as usize, (v + 0.5).floor() as usize)
            }
        };
        Some((c, r, z as f32))
    }

    /// Rasterises image-frame points with `intrinsics`, keeping the nearest per pixel.
    pub fn rasterise(points: &[[f64; 3]], k: &Intrinsics, rule: PixelRule) -> SparseDepth {
        let (w, h) = (k.width, k.height);
        let mut data = vec![f32::INFINITY; w * h];
        for p in points {
            if let Some((c, r, z)) = SparseDepth::pixel_of(p, k, rule) {
                let cell = &mut data[r * w + c];
                *cell = cell.min(z);
            }
        }
        for d in &mut data {
            if !d.is_finite() {
                *d = 0.0;
            }
        }
        SparseDepth { width: w, height: h, data }
    }

    /// Whether `p` lands on a pixel of this map (made with `k` and `rule`) that holds a return
    /// no nearer than `1 / (1 + tolerance)` of `p`'s depth (false when `k` is another size).
    pub fn keeps(&self, p: &[f64; 3], k: &Intrinsics, rule: PixelRule, tolerance: f32) -> bool {
        (k.width, k.height) == (self.width, self.height)
            && SparseDepth::pixel_of(p, k, rule).is_some_and(|(c, r, z)| {
                self.data.get(r * self.width + c).is_some_and(|&d| d > 0.0 && z <= d * (1.0 + tolerance))
            })
    }

    /// Writes the depths as `.npy` (f32 metres, shape [H, W], 0 = none).
    pub fn write_npy(&self, path: &Path) -> Result<()> {
        Ok(allday_base::npy::write_npy(path, &[self.height, self.width], &self.data)?)
    }

    /// Writes a 16-bit PNG in KITTI's convention: depth x 256 rounded, 0 = none, depths above
    /// 255.996 m saturate at 65535.
    pub fn write_png16(&self, path: &Path) -> Result<()> {
        let values: Vec<u16> = self
            .data
            .iter()
            .map(|&d| if d > 0.0 { (d as f64 * 256.0).round().clamp(1.0, 65535.0) as u16 } else { 0 })
            .collect();
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| RobotcarError::io(dir, e))?;
        }
        let img =
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(self.width as u32, self.height as u32, values)
                .ok_or_else(|| RobotcarError::invalid("depth", "buffer size does not match width x height"))?;
        img.save_with_format(path, image::ImageFormat::Png)
            .map_err(|e| RobotcarError::io(path, std::io::Error::other(e.to_string())))
    }

    /// Reads a 16-bit KITTI-convention PNG back into metres.
    pub fn read_png16(path: &Path) -> Result<SparseDepth> {
        let img = image::open(path).map_err(|e| RobotcarError::parse(path, 0, format!("not a readable PNG: {e}")))?;
        if img.color() != image::ColorType::L16 {
            return Err(RobotcarError::parse(path, 0, format!("expected a 16-bit grey PNG, found {:?}", img.color())));
        }
        let (w, h) = (img.width() as usize, img.height() as usize);
        let data = img.into_luma16().into_raw().into_iter().map(|v| v as f32 / 256.0).collect();
        Ok(SparseDepth { width: w, height: h, data })
    }

    /// An overlay for checking: the image darkened, each return drawn on its pixel coloured
    /// by depth on a log scale (turbo: 2 m red ... 60 m blue). `rgb` is 8-bit RGB of the same size.
    pub fn overlay(&self, rgb: &[u8]) -> Result<Vec<u8>> {
        if rgb.len() != 3 * self.width * self.height || self.data.len() != self.width * self.height {
            return Err(RobotcarError::invalid(
                "rgb",
                format!("{} values for a {}x{} depth map", rgb.len(), self.width, self.height),
            ));
        }
        let mut out: Vec<u8> = rgb.iter().map(|&v| v / 2).collect();
        for (i, &d) in self.data.iter().enumerate() {
            if d > 0.0 {
                let t = 1.0 - ((d as f64 / 2.0).ln() / 30f64.ln()).clamp(0.0, 1.0);
                let c = colorous::TURBO.eval_continuous(0.1 + 0.85 * t);
                out[3 * i..3 * i + 3].copy_from_slice(&[c.r, c.g, c.b]);
            }
        }
        Ok(out)
    }
}

/// What went into one frame's ground truth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AccumulationStats {
    /// Scans in the window.
    pub scans_in_window: usize,
    /// Scans whose files were read.
    pub scans_used: usize,
    /// Scans listed in the timestamps file but absent (chunk not downloaded).
    pub scans_missing: usize,
    /// Scans left out because no corrected pose connects them to the image time (a VO gap,
    /// or outside the INS samples).
    pub scans_unposed: usize,
    /// Points accumulated.
    pub points: usize,
}

/// Accumulates LiDAR scans into camera image-frame points for images of one camera.
#[derive(Clone, Debug)]
pub struct LidarAccumulator {
    scans: Vec<TimestampEntry>,
    image_from_source: Matrix4<f64>,
    source_from_laser: Matrix4<f64>,
    poses: PoseSource,
    config: GroundTruthConfig,
}

impl LidarAccumulator {
    /// An accumulator for `camera` (its shipped model and extrinsics), the LiDAR scan list
    /// `scans` (from `lms_front.timestamps`) and `poses`.
    pub fn new(
        camera: Camera,
        scans: Vec<TimestampEntry>,
        poses: PoseSource,
        config: GroundTruthConfig,
    ) -> Result<Self> {
        LidarAccumulator::with_model(
            &CameraModel::for_camera(camera),
            &extrinsics(camera.extrinsics_name())?,
            scans,
            poses,
            config,
        )
    }

    /// As [`LidarAccumulator::new`] with an explicit model and vehicle -> camera extrinsics.
    pub fn with_model(
        model: &CameraModel,
        e_cam: &Matrix4<f64>,
        scans: Vec<TimestampEntry>,
        poses: PoseSource,
        config: GroundTruthConfig,
    ) -> Result<Self> {
        if config.before_us < 0 || config.after_us < 0 {
            return Err(RobotcarError::invalid("window", "before and after must be non-negative"));
        }
        let image_from_vehicle = model.image_from_camera() * e_cam;
        let (image_from_source, source_from_laser) = poses.chain(&image_from_vehicle, &extrinsics("lms_front")?)?;
        Ok(LidarAccumulator { scans, image_from_source, source_from_laser, poses, config })
    }

    /// The recipe.
    pub fn config(&self) -> &GroundTruthConfig {
        &self.config
    }

    /// The scan times in the window around `t0` (inclusive, as `build_pointcloud`).
    pub fn window(&self, t0: i64) -> &[TimestampEntry] {
        let a = self.scans.partition_point(|s| s.timestamp < t0 - self.config.before_us);
        let b = self.scans.partition_point(|s| s.timestamp <= t0 + self.config.after_us);
        &self.scans[a..b]
    }

    /// Image-frame points (OpenCV axes, metres) of the scans around image time `t0`.
    /// `load(t)` returns the scan at `t`, or `None` when its file is missing.
    pub fn points<S: std::ops::Deref<Target = LmsScan>>(
        &self,
        t0: i64,
        load: impl Fn(i64) -> Result<Option<S>>,
    ) -> Result<(Vec<[f64; 3]>, AccumulationStats)> {
        let window = self.window(t0);
        let mut stats = AccumulationStats { scans_in_window: window.len(), ..Default::default() };
        if window.is_empty() {
            return Ok((Vec::new(), stats));
        }
        // (scan file time, pose request time) pairs.
        let pairs: Vec<(i64, i64)> = match self.config.mode {
            PoseMode::SdkCompat => {
                // build_pointcloud's in-place insert: file i is (origin, t_0, t_1, ...)[i], paired with pose t_i.
                std::iter::once(t0)
                    .chain(window.iter().map(|s| s.timestamp))
                    .zip(window.iter().map(|s| s.timestamp))
                    .collect()
            }
            PoseMode::Corrected => {
                let span = self.poses.span(t0);
                let pairs: Vec<(i64, i64)> = window
                    .iter()
                    .map(|s| (s.timestamp, s.timestamp))
                    .filter(|(t, _)| span.as_ref().is_some_and(|r| r.contains(t)))
                    .collect();
                stats.scans_unposed = window.len() - pairs.len();
                if pairs.is_empty() {
                    return Ok((Vec::new(), stats));
                }
                pairs
            }
        };
        let requests: Vec<i64> = pairs.iter().map(|p| p.1).collect();
        let relative = self.poses.relative_poses(&requests, t0, self.config.mode)?;
        let mut out = Vec::new();
        for (&(file_time, _), pose) in pairs.iter().zip(&relative) {
            let Some(scan) = load(file_time)? else {
                stats.scans_missing += 1;
                continue;
            };
            stats.scans_used += 1;
            let m = self.image_from_source * pose * self.source_from_laser;
            for p in &scan.points {
                let q = m * Vector4::new(p[0], p[1], 0.0, 1.0);
                out.push([q.x, q.y, q.z]);
            }
        }
        stats.points = out.len();
        Ok((out, stats))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::poses::VisualOdometry;

    fn vo_test_file() -> VisualOdometry {
        // FORMAT.md §6.7: rows (1000,900) ... (5000,4000), each x = 1, yaw = 0.1.
        let mut text = String::from("source_timestamp,destination_timestamp,x,y,z,roll,pitch,yaw\n");
        for k in 1..=5 {
            text += &format!("{},{},1,0,0,0,0,0.1\n", 1000 * k, 1000 * k - if k == 1 { 100 } else { 1000 });
        }
        VisualOdometry::parse(&text, Path::new("vo.csv")).unwrap()
    }

    #[test]
    fn sdk_compat_reproduces_the_build_pointcloud_test_vector() {
        // FORMAT.md §7.2: scans at 2000, 3000, 4000 each holding the point (1, 0), window [2000, 4000].
        let scans: Vec<TimestampEntry> =
            [2000, 3000, 4000].iter().map(|&t| TimestampEntry { timestamp: t, chunk: 1 }).collect();
        let config = GroundTruthConfig { before_us: 0, after_us: 2000, ..GroundTruthConfig::sdk_compat() };
        let model =
            CameraModel { name: "id".into(), fx: 1.0, fy: 1.0, cx: 0.0, cy: 0.0, g_camera_image: Matrix4::identity() };
        let acc =
            LidarAccumulator::with_model(&model, &Matrix4::identity(), scans, PoseSource::Vo(vo_test_file()), config)
                .unwrap();
        let load = |t: i64| {
            Ok(if [2000, 3000, 4000].contains(&t) {
                Some(Box::new(LmsScan { points: vec![[1.0, 0.0]], reflectance: vec![t as f64 / 100.0] }))
            } else {
                None
            })
        };
        let (points, stats) = acc.points(2000, load).unwrap();
        let expected = [[1.87218, 0.230834, 2.034655], [2.839782, 0.416587, 2.034655], [3.784006, 0.698011, 2.034655]];
        assert_eq!(points.len(), 3);
        for (p, e) in points.iter().zip(expected) {
            for k in 0..3 {
                assert!((p[k] - e[k]).abs() < 1e-6, "{p:?} vs {e:?}");
            }
        }
        assert_eq!(stats.scans_used, 3);
        // Corrected: each scan with its own pose; the scan at 2000 is at the origin itself.
        let corrected = GroundTruthConfig { mode: PoseMode::Corrected, ..config };
        let scans: Vec<TimestampEntry> =
            [2000, 3000, 4000].iter().map(|&t| TimestampEntry { timestamp: t, chunk: 1 }).collect();
        let acc = LidarAccumulator::with_model(
            &model,
            &Matrix4::identity(),
            scans,
            PoseSource::Vo(vo_test_file()),
            corrected,
        )
        .unwrap();
        let (points, _) = acc.points(2000, load).unwrap();
        assert!((points[0][0] - 1.87218).abs() < 1e-5 && (points[1][0] - 2.839782).abs() < 1e-5);
    }

    #[test]
    fn the_occlusion_filter_drops_returns_behind_nearer_ones() {
        let mut d = SparseDepth { width: 5, height: 1, data: vec![10.0, 0.0, 30.0, 0.0, 10.5] };
        OcclusionFilter { radius: 256, tolerance: 0.1 }.apply(&mut d).unwrap();
        // A radius of 256 at width 5 is 1 pixel: the 30 m return sees only gaps and survives ...
        assert_eq!(d.data, vec![10.0, 0.0, 30.0, 0.0, 10.5]);
        OcclusionFilter { radius: 512, tolerance: 0.1 }.apply(&mut d).unwrap();
        // ... within 2 pixels of 10 m it does not; 10.5 is within 10 % of 10.
        assert_eq!(d.data, vec![10.0, 0.0, 0.0, 0.0, 10.5]);
    }

    #[test]
    fn truncated_scans_are_named() {
        let e = LmsScan::from_bytes(&[0u8; 30], Path::new("lms_front/1.bin")).unwrap_err().to_string();
        assert_eq!(
            e,
            "lms_front/1.bin: 30 bytes is not a whole number of (x, y, reflectance) f64 triples (24 bytes each)"
        );
        let scan = LmsScan { points: vec![[1.5, -2.0]], reflectance: vec![7.0] };
        assert_eq!(LmsScan::from_bytes(&scan.to_bytes(), Path::new("x")).unwrap(), scan);
    }

    #[test]
    fn rasterisation_keeps_the_nearest_return_and_the_bounds() {
        let k = Intrinsics::new(10.0, 10.0, 1.5, 1.5, 4, 4).unwrap();
        let pts = [[0.0, 0.0, 5.0], [0.0, 0.0, 3.0], [0.0, 0.0, -1.0], [0.2, 0.0, 1.0]];
        let d = SparseDepth::rasterise(&pts, &k, PixelRule::Corrected);
        // (0,0,z) lands on u = v = 1.5 -> pixel (2, 2); the nearest of 5 and 3 wins.
        assert_eq!(d.data[2 * 4 + 2], 3.0);
        // u = 3.5 is outside [-0.5, 3.5).
        assert_eq!(d.valid_pixels(), 1);
        let sdk = SparseDepth::rasterise(&pts, &k, PixelRule::SdkCompat);
        // SDK: 1.5 rounds (half to even) to 2, minus 1 -> pixel (1, 1); u = 3.5 <= W kept -> round 4 - 1 = 3.
        assert_eq!(sdk.data[4 + 1], 3.0);
        assert_eq!(sdk.data[4 + 3], 1.0);
    }
}
