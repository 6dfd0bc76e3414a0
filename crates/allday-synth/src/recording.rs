//! A neutral recording of a drive for the RobotCar pipeline's tests: per frame the camera
//! image, timestamp (16 Hz) and pose; exact vehicle poses at 50 Hz (INS-like); noisy
//! GPS-like positions; and a simulated 2D push-broom LiDAR with the geometry of RobotCar's
//! front SICK LMS-151 (`lms_front`), as points in the scanner's own frame.
//!
//! Frames follow RobotCar's conventions: the vehicle frame is the stereo camera's (x
//! forward, y right, z down), so `camera_from_vehicle` is a pure axis permutation, and
//! `vehicle_from_lidar` is the SDK's extrinsic `lms_front` (x, y, z, roll, pitch, yaw with
//! R = Rz(yaw) Ry(pitch) Rx(roll)). Writing the RobotCar on-disk layout is `allday-robotcar`'s job.

use crate::error::Result;
use crate::render::Scene;
use crate::sequence::{Plane, Sequence};
use allday_base::Intrinsics;
use allday_base::SeededRng;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// RobotCar SDK `extrinsics/lms_front.txt`: x, y, z (m), roll, pitch, yaw (rad), scanner to vehicle.
pub const LMS_FRONT_EXTRINSICS: [f64; 6] = [1.7589, 0.2268, 1.0411, -0.0437, -1.4572, 0.0356];
/// Scans per second of the LMS-151.
pub const LIDAR_RATE_HZ: f64 = 50.0;
/// Beams per scan: 270 degrees at 0.5 degree steps.
pub const LIDAR_BEAMS: usize = 541;
/// Largest range returned, metres.
pub const LIDAR_MAX_RANGE: f64 = 50.0;
/// Rate of the INS-like exact poses.
pub const POSE_RATE_HZ: f64 = 50.0;
/// Rate of the GPS-like fixes.
pub const GPS_RATE_HZ: f64 = 5.0;
/// Standard deviation of the GPS-like fixes, metres (horizontal, vertical).
pub const GPS_SIGMA: (f64, f64) = (1.0, 2.0);

/// The SDK's pose from `x y z roll pitch yaw`: R = Rz(yaw) Ry(pitch) Rx(roll), then translation.
pub fn pose_from_xyzrpy(v: [f64; 6]) -> Isometry3<f64> {
    let [x, y, z, roll, pitch, yaw] = v;
    let r = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), pitch)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), roll);
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_rotation_matrix(&r))
}

/// Maps vehicle coordinates (x forward, y right, z down) to camera coordinates (x right, y down, z forward).
pub fn camera_from_vehicle() -> Isometry3<f64> {
    let m = Matrix3::new(0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0);
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)),
    )
}

/// One camera frame of the recording.
#[derive(Clone, Debug)]
pub struct RecordedFrame {
    /// Timestamp, microseconds.
    pub timestamp_us: u64,
    /// World-from-camera pose.
    pub world_from_camera: Isometry3<f64>,
    /// The camera image (with noise), values in [0, 1].
    pub image: Plane<[f32; 3]>,
}

/// An exact vehicle pose.
#[derive(Clone, Copy, Debug)]
pub struct PoseSample {
    /// Timestamp, microseconds.
    pub timestamp_us: u64,
    /// World-from-vehicle pose.
    pub world_from_vehicle: Isometry3<f64>,
}

/// A GPS-like position fix of the vehicle origin.
#[derive(Clone, Copy, Debug)]
pub struct GpsFix {
    /// Timestamp, microseconds.
    pub timestamp_us: u64,
    /// Noisy position in the world frame (x, y on the ground, z up), metres.
    pub position: Point3<f64>,
}

/// One 2D LiDAR scan.
#[derive(Clone, Debug)]
pub struct LidarScan {
    /// Timestamp, microseconds.
    pub timestamp_us: u64,
    /// Returns as (x, y) in the scanner's frame (its scan plane), metres.
    pub points: Vec<[f64; 2]>,
    /// Reflectance of each return: the surface's albedo luminance times the incidence cosine.
    pub reflectance: Vec<f64>,
}

/// The neutral recording of a sequence.
#[derive(Clone, Debug)]
pub struct Recording {
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// Camera frames at the sequence's frame rate.
    pub frames: Vec<RecordedFrame>,
    /// Exact vehicle poses at [`POSE_RATE_HZ`].
    pub vehicle_poses: Vec<PoseSample>,
    /// Noisy positions at [`GPS_RATE_HZ`].
    pub gps: Vec<GpsFix>,
    /// LiDAR scans at [`LIDAR_RATE_HZ`].
    pub lidar: Vec<LidarScan>,
    /// Scanner to vehicle.
    pub vehicle_from_lidar: Isometry3<f64>,
    /// Vehicle to camera.
    pub camera_from_vehicle: Isometry3<f64>,
}

fn sample_times(start_us: u64, duration_s: f64, rate: f64, offset_us: u64) -> impl Iterator<Item = (u64, f64)> {
    let n = (duration_s * rate).floor() as usize;
    (0..n).map(move |i| {
        let t = i as f64 / rate + offset_us as f64 * 1e-6;
        (start_us + (t * 1e6).round() as u64, t)
    })
}

/// One scan of the LMS at time `t` (seconds since the first frame).
pub fn scan(scene: &Scene, world_from_lidar: &Isometry3<f64>) -> (Vec<[f64; 2]>, Vec<f64>) {
    let origin = Point3::from(world_from_lidar.translation.vector);
    let mut points = Vec::new();
    let mut reflectance = Vec::new();
    for b in 0..LIDAR_BEAMS {
        let a = (-135.0 + 0.5 * b as f64).to_radians();
        let local = Vector3::new(a.cos(), a.sin(), 0.0);
        let dir = world_from_lidar.rotation * local;
        let ray = crate::shapes::Ray { origin, dir };
        if let Some(hit) = scene.nearest(&ray, 1e-4, LIDAR_MAX_RANGE) {
            points.push([hit.t * local.x, hit.t * local.y]);
            let s = scene.surface(&hit, 0.01);
            reflectance.push((s.albedo.luminance() as f64) * hit.normal.dot(&-dir).max(0.0));
        }
    }
    (points, reflectance)
}

impl Sequence {
    /// Renders the recording: every frame's image, plus poses, GPS and LiDAR over the same span.
    pub fn record(&self) -> Result<Recording> {
        let world = self.world();
        let config = self.config();
        let start = config.start_timestamp_us;
        let duration = config.frames as f64 / config.frame_rate;
        let camera_from_vehicle = camera_from_vehicle();
        let vehicle_from_lidar = pose_from_xyzrpy(LMS_FRONT_EXTRINSICS);
        let vehicle_at = |t: f64| world.trajectory.pose(&world.street.route, t) * camera_from_vehicle;
        let frames = self
            .frames()
            .map(|f| RecordedFrame {
                timestamp_us: f.timestamp_us,
                world_from_camera: f.world_from_camera,
                image: f.rgb,
            })
            .collect();
        let vehicle_poses = sample_times(start, duration, POSE_RATE_HZ, 0)
            .map(|(timestamp_us, t)| PoseSample { timestamp_us, world_from_vehicle: vehicle_at(t) })
            .collect();
        let mut rng = SeededRng::new(config.seed).fork(6);
        let gps = sample_times(start, duration, GPS_RATE_HZ, 17_000)
            .map(|(timestamp_us, t)| {
                let p = vehicle_at(t).translation.vector;
                let noise = Vector3::new(
                    GPS_SIGMA.0 * rng.next_normal(),
                    GPS_SIGMA.0 * rng.next_normal(),
                    GPS_SIGMA.1 * rng.next_normal(),
                );
                GpsFix { timestamp_us, position: Point3::from(p + noise) }
            })
            .collect();
        let lidar = sample_times(start, duration, LIDAR_RATE_HZ, 3_111)
            .map(|(timestamp_us, t)| {
                let scene = Scene::at(world, t);
                let (points, reflectance) = scan(&scene, &(vehicle_at(t) * vehicle_from_lidar));
                LidarScan { timestamp_us, points, reflectance }
            })
            .collect();
        Ok(Recording {
            intrinsics: self.intrinsics(),
            frames,
            vehicle_poses,
            gps,
            lidar,
            vehicle_from_lidar,
            camera_from_vehicle,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SynthConfig;

    #[test]
    fn lms_front_extrinsics_match_the_sdk_rotation() {
        // FORMAT.md §4 lists R of lms_front as computed by the SDK.
        let r = pose_from_xyzrpy(LMS_FRONT_EXTRINSICS).rotation.to_rotation_matrix();
        let sdk = Matrix3::new(
            0.1132803527,
            0.0078185274,
            -0.9935323006,
            0.0040344851,
            0.9999571737,
            0.0083290905,
            0.9935548725,
            -0.0049519136,
            0.1132439576,
        );
        assert!((r.matrix() - sdk).abs().max() < 1e-9, "{r}");
    }

    #[test]
    fn lidar_returns_lie_on_the_scene() {
        let config = SynthConfig { width: 32, height: 16, frames: 8, ..Default::default() };
        let seq = Sequence::new(&config).unwrap();
        let rec = seq.record().unwrap();
        assert_eq!(rec.frames.len(), 8);
        assert_eq!(rec.lidar.len(), (8.0 / 16.0 * 50.0) as usize);
        assert!(rec.gps.len() >= 2 && rec.vehicle_poses.len() == 25);
        let world = seq.world();
        let (mut on_ground, mut total) = (0, 0);
        for (scan, pose) in rec.lidar.iter().zip(&rec.vehicle_poses) {
            // Scans are 3.111 ms after the pose samples; recompute the scanner pose at scan time.
            let t = (scan.timestamp_us - config.start_timestamp_us) as f64 * 1e-6;
            let world_from_lidar =
                world.trajectory.pose(&world.street.route, t) * rec.camera_from_vehicle * rec.vehicle_from_lidar;
            let _ = pose;
            for p in &scan.points {
                let w = world_from_lidar * Point3::new(p[0], p[1], 0.0);
                total += 1;
                if w.z.abs() < 1e-6 {
                    on_ground += 1;
                }
                assert!(w.z > -1e-6, "a return below the road: {w}");
            }
        }
        // The scanner looks mostly down: many returns come from the road.
        assert!(on_ground * 4 > total, "{on_ground} of {total} returns on the ground");
    }
}
