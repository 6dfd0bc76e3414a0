//! Everything about a sequence that does not change with time: the street, the ego drive,
//! the traffic and the camera.

use crate::camera::robotcar_intrinsics;
use crate::config::SynthConfig;
use crate::error::Result;
use crate::street::Street;
use crate::traffic::{self, MovingCar};
use crate::trajectory::Trajectory;
use allday_base::Intrinsics;
use allday_base::SeededRng;

/// Route distance where the drive starts (so there is street behind the first frame).
const START_S: f64 = 40.0;
/// Street generated beyond the furthest point the ego car reaches, metres.
const LOOK_AHEAD: f64 = 220.0;

/// The static world of a sequence.
pub struct World {
    /// The configuration it was built from.
    pub config: SynthConfig,
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// The street.
    pub street: Street,
    /// The ego drive.
    pub trajectory: Trajectory,
    /// Other road users.
    pub traffic: Vec<MovingCar>,
    /// Sun azimuth, radians (the same for every condition of a street).
    pub sun_azimuth: f64,
}

impl World {
    /// Builds the world of a validated configuration. Street, drive and traffic depend only
    /// on the seed and the drive settings, not on the condition.
    pub fn new(config: &SynthConfig) -> Result<World> {
        config.validate()?;
        let intrinsics = robotcar_intrinsics(config.width, config.height)?;
        let root = SeededRng::new(config.seed);
        // One frame more than asked: the last frame's ground truth needs the next one.
        let duration = (config.frames + 1) as f64 / config.frame_rate + 1.0;
        let trajectory = Trajectory::generate(&mut root.fork(3), &config.speed, duration, START_S);
        let reach = trajectory.distance(duration);
        let street = Street::generate(config.seed, 0.0, reach + LOOK_AHEAD, config.traffic.parked_fraction);
        let traffic = traffic::generate(&root.fork(4), &config.traffic, START_S, duration, config.speed.max);
        let sun_azimuth = root.fork(5).next_f64() * std::f64::consts::TAU;
        Ok(World { config: config.clone(), intrinsics, street, trajectory, traffic, sun_azimuth })
    }

    /// Time of frame `index` since the first frame, seconds.
    pub fn frame_time(&self, index: usize) -> f64 {
        index as f64 / self.config.frame_rate
    }

    /// Timestamp of frame `index`, microseconds.
    pub fn timestamp_us(&self, index: usize) -> u64 {
        self.config.start_timestamp_us + (self.frame_time(index) * 1e6).round() as u64
    }
}
