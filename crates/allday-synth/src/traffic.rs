//! Moving cars: oncoming traffic in the other lane and cars ahead in the ego lane, each at
//! a constant speed along the route (exact poses at any time, hence exact object motion).

use crate::color::Rgb;
use crate::config::TrafficConfig;
use crate::route::Route;
use crate::street::{CAR_COLOURS, LANE_OFFSET};
use allday_base::SeededRng;
use nalgebra::Point3;

/// A car driving along the route at constant speed.
#[derive(Clone, Copy, Debug)]
pub struct MovingCar {
    /// Route distance at t = 0.
    pub s0: f64,
    /// Speed, m/s.
    pub speed: f64,
    /// +1 drives with increasing s (the ego direction), -1 against it.
    pub direction: f64,
    /// Lateral offset of its lane, metres (positive left).
    pub lateral: f64,
    /// Paint colour.
    pub colour: Rgb,
}

impl MovingCar {
    /// Ground position (centre of the car, z = 0) and yaw at time `t`.
    pub fn pose(&self, route: &Route, t: f64) -> (Point3<f64>, f64) {
        let s = self.s0 + self.direction * self.speed * t;
        let p = route.offset(s, self.lateral);
        let yaw = route.heading(s) + if self.direction < 0.0 { std::f64::consts::PI } else { 0.0 };
        (Point3::new(p.x, p.y, 0.0), yaw)
    }
}

/// Seeded traffic for a drive of `duration` seconds starting at `ego_s0`; cars ahead drive
/// faster than `max_ego_speed` so they never meet the ego car.
pub fn generate(
    root: &SeededRng,
    config: &TrafficConfig,
    ego_s0: f64,
    duration: f64,
    max_ego_speed: f64,
) -> Vec<MovingCar> {
    let stream = |n: u64| {
        let mut rng = root.fork(n);
        move |lo: f64, hi: f64| lo + (hi - lo) * rng.next_f64()
    };
    let mut u = stream(1);
    let mut cars = Vec::new();
    let colour = |u: &mut dyn FnMut(f64, f64) -> f64| CAR_COLOURS[(u(0.0, 8.0) as usize).min(7)];
    // Oncoming cars are met anywhere along the drive: one met at time t at the ego position
    // s_e(t) <= ego_s0 + 13 t started at s_e(t) + v t. They share one speed and keep at least
    // 10 m apart, so they never pass through each other. Positions are drawn in order, so a
    // longer drive only adds cars.
    if config.oncoming_per_km > 0.0 {
        let speed = u(7.0, 12.0);
        let reach = ego_s0 + (13.0 + speed) * duration + 150.0;
        let mean_gap = 1000.0 / config.oncoming_per_km;
        let mut s0 = ego_s0 - 50.0 + u(0.0, mean_gap);
        while s0 < reach {
            let colour = colour(&mut u);
            cars.push(MovingCar { s0, speed, direction: -1.0, lateral: -LANE_OFFSET, colour });
            s0 += 10.0 - (mean_gap - 10.0).max(0.0) * (1.0 - u(0.0, 1.0)).ln();
        }
    }
    let mut u = stream(2);
    let speed_ahead = max_ego_speed + u(1.5, 4.0);
    let mut gap = ego_s0 + u(18.0, 30.0);
    for _ in 0..config.ahead {
        let colour = colour(&mut u);
        cars.push(MovingCar { s0: gap, speed: speed_ahead, direction: 1.0, lateral: LANE_OFFSET, colour });
        gap += u(25.0, 60.0);
    }
    cars
}
