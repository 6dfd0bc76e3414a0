//! The ego car's drive: a seeded speed profile (cruising between `speed.min` and
//! `speed.max`, with occasional full stops and bounded acceleration), lane keeping with a
//! gentle weave, and road pitch — all functions of travelled distance, so a stopped car is
//! exactly still.

use crate::config::SpeedConfig;
use crate::route::Route;
use crate::street::LANE_OFFSET;
use allday_base::SeededRng;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::TAU;

/// Height of the camera above the road, metres.
pub const CAMERA_HEIGHT: f64 = 1.6;
const ACCELERATION: f64 = 1.5;
const DECELERATION: f64 = 2.5;

/// Distance travelled as a function of time, sampled finely and interpolated linearly.
#[derive(Clone, Debug)]
pub struct Trajectory {
    dt: f64,
    distance: Vec<f64>,
    phases: [f64; 4],
    /// Route distance at t = 0.
    pub s0: f64,
}

/// The world-from-camera pose of a camera at `position` with heading `yaw` (radians from +x)
/// and `pitch` (positive looks down). Camera axes: x right, y down, z forward.
pub fn camera_pose(position: Point3<f64>, yaw: f64, pitch: f64) -> Isometry3<f64> {
    let forward = Vector3::new(yaw.cos() * pitch.cos(), yaw.sin() * pitch.cos(), -pitch.sin());
    let right = Vector3::new(yaw.sin(), -yaw.cos(), 0.0);
    let down = forward.cross(&right);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
    Isometry3::from_parts(Translation3::from(position.coords), UnitQuaternion::from_rotation_matrix(&r))
}

impl Trajectory {
    /// A drive of `duration` seconds starting at route distance `s0`.
    pub fn generate(rng: &mut SeededRng, speed: &SpeedConfig, duration: f64, s0: f64) -> Trajectory {
        let dt = 1.0 / 256.0;
        let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.next_f64();
        // Drawn first, so that a longer drive starts exactly like a shorter one.
        let phases = [u(0.0, TAU), u(0.0, TAU), u(0.0, TAU), u(0.0, TAU)];
        let steps = (duration / dt).ceil() as usize + 2;
        let mut distance = Vec::with_capacity(steps);
        let mut v = u(speed.min, speed.max);
        let mut target = v;
        let mut phase_end = u(4.0, 12.0);
        let mut stopping = false;
        let mut phase_start_s = 0.0;
        let mut s = 0.0;
        for i in 0..steps {
            let t = i as f64 * dt;
            distance.push(s);
            if t >= phase_end && !(stopping && v > 0.0) {
                let covered = s - phase_start_s;
                phase_start_s = s;
                if !stopping && u(0.0, 1.0) < (speed.stops_per_km * covered / 1000.0).min(0.9) {
                    stopping = true;
                    target = 0.0;
                    phase_end = t + u(2.0, 5.0) + v / DECELERATION;
                } else {
                    stopping = false;
                    target = u(speed.min, speed.max);
                    phase_end = t + u(4.0, 12.0);
                }
            }
            v += (target - v).clamp(-DECELERATION * dt, ACCELERATION * dt);
            s += v * dt;
        }
        Trajectory { dt, distance, phases, s0 }
    }

    /// Route distance at time `t` seconds (clamped to the simulated span).
    pub fn distance(&self, t: f64) -> f64 {
        let x = (t / self.dt).max(0.0);
        let i = (x.floor() as usize).min(self.distance.len() - 2);
        let f = (x - i as f64).min(1.0);
        self.s0 + self.distance[i] + (self.distance[i + 1] - self.distance[i]) * f
    }

    /// Speed at time `t`, m/s.
    pub fn speed(&self, t: f64) -> f64 {
        let (a, b) = ((t - 0.5 * self.dt).max(0.0), t + 0.5 * self.dt);
        (self.distance(b) - self.distance(a)) / (b - a)
    }

    /// The world-from-camera pose at time `t`.
    pub fn pose(&self, route: &Route, t: f64) -> Isometry3<f64> {
        let s = self.distance(t);
        let [a, b, c, d] = self.phases;
        let weave = 0.12 * (TAU * s / 45.0 + a).sin();
        let weave_slope = 0.12 * TAU / 45.0 * (TAU * s / 45.0 + a).cos();
        let lateral = LANE_OFFSET + weave;
        let p = route.offset(s, lateral);
        let yaw = route.heading(s) + weave_slope.atan();
        let pitch = 0.004 * (TAU * s / 11.0 + b).sin() + 0.0015 * (TAU * s / 3.7 + c).sin();
        let height = CAMERA_HEIGHT + 0.01 * (TAU * s / 5.3 + d).sin();
        camera_pose(Point3::new(p.x, p.y, height), yaw, pitch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speeds_stay_in_range_and_stops_happen() {
        let cfg = SpeedConfig { min: 4.0, max: 10.0, stops_per_km: 6.0 };
        let traj = Trajectory::generate(&mut SeededRng::new(5), &cfg, 600.0, 0.0);
        let speeds: Vec<f64> = (0..6000).map(|i| traj.speed(i as f64 * 0.1)).collect();
        assert!(speeds.iter().all(|&v| (-1e-9..=10.0 + 1e-6).contains(&v)));
        assert!(speeds.iter().any(|&v| v < 1e-9), "no stop in 10 minutes at 6 stops/km");
        assert!(speeds.iter().any(|&v| v > 8.0));
        // Distance never decreases.
        assert!((1..6000).all(|i| traj.distance(i as f64 * 0.1) >= traj.distance((i - 1) as f64 * 0.1)));
    }

    #[test]
    fn camera_axes_follow_the_opencv_convention() {
        let pose = camera_pose(Point3::new(0.0, 0.0, 1.6), 0.0, 0.0);
        // Camera z (forward) is world +x, camera y (down) is world -z, camera x (right) is world -y.
        assert!((pose * Vector3::z() - Vector3::x()).norm() < 1e-12);
        assert!((pose * Vector3::y() + Vector3::z()).norm() < 1e-12);
        assert!((pose * Vector3::x() + Vector3::y()).norm() < 1e-12);
    }
}
