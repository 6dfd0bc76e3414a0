//! Light sources per condition: sun and sky by day (a low, dim sun at dusk), and after dark
//! the street lamps, the ego car's headlights (which move with the camera), and other cars'
//! headlights. Radiance units are arbitrary but consistent: auto-exposure maps them to the
//! sensor.

use crate::color::Rgb;
use crate::config::Condition;
use crate::street::{Lamp, Street};
use nalgebra::{Isometry3, Point3, Vector3};

/// Headlight intensity (radiant intensity units: irradiance at 1 m on the axis).
const HEADLIGHT_INTENSITY: f32 = 4.0;
/// Street lamp intensity straight down.
const LAMP_INTENSITY: f32 = 0.4;
/// Lamps and headlights are windowed to zero at these distances (metres), so only nearby
/// lights need evaluating; the window is smooth, so nothing pops.
const LAMP_RANGE: f64 = 45.0;
const HEADLIGHT_RANGE: f64 = 90.0;

/// One light source.
#[derive(Clone, Copy, Debug)]
pub enum Emitter {
    /// A street lamp: a point source brighter downwards; casts shadows.
    Lamp {
        /// Position.
        position: Point3<f64>,
        /// Intensity straight down.
        intensity: Rgb,
    },
    /// A headlight: a spot with a smooth cone; casts no shadows (it sits by the camera or on a car).
    Spot {
        /// Position.
        position: Point3<f64>,
        /// Unit axis.
        axis: Vector3<f64>,
        /// On-axis intensity.
        intensity: Rgb,
    },
}

/// The sun: a directional light with shadows.
#[derive(Clone, Copy, Debug)]
pub struct Sun {
    /// Unit vector towards the sun.
    pub towards: Vector3<f64>,
    /// Irradiance on a surface facing it.
    pub irradiance: Rgb,
}

/// Everything that lights a scene at one instant.
#[derive(Clone, Debug)]
pub struct Illumination {
    /// The sun, by day and at dusk.
    pub sun: Option<Sun>,
    /// Sky radiance at the zenith.
    pub sky_zenith: Rgb,
    /// Sky radiance at the horizon.
    pub sky_horizon: Rgb,
    /// Ambient (sky) irradiance on an upward-facing surface.
    pub ambient: Rgb,
    /// Lamps and headlights.
    pub emitters: Vec<Emitter>,
}

fn smooth_window(d2: f64, range: f64) -> f32 {
    let x = d2 / (range * range);
    if x >= 1.0 { 0.0 } else { ((1.0 - x * x) * (1.0 - x * x)) as f32 }
}

impl Emitter {
    /// Unnormalised direction to the light, squared distance, and the irradiance a surface
    /// facing the light receives at `p` (before the cosine and shadowing).
    #[inline]
    pub fn towards(&self, p: &Point3<f64>) -> (Vector3<f64>, f64, Rgb) {
        match *self {
            Emitter::Lamp { position, intensity } => {
                let d = position - p;
                let d2 = d.norm_squared().max(1e-4);
                if d2 >= LAMP_RANGE * LAMP_RANGE {
                    return (d, d2, Rgb::BLACK);
                }
                let down = (d.z / d2.sqrt()).max(0.0) as f32;
                let shape = 0.04 + 0.96 * (down * down) * (down * down);
                (d, d2, intensity * (shape * smooth_window(d2, LAMP_RANGE) / d2 as f32))
            }
            Emitter::Spot { position, axis, intensity } => {
                let d = position - p;
                let d2 = d.norm_squared().max(1e-4);
                if d2 >= HEADLIGHT_RANGE * HEADLIGHT_RANGE || d.dot(&axis) >= 0.0 {
                    return (d, d2, Rgb::BLACK);
                }
                let to_point = -d / d2.sqrt();
                // A dipped beam: wide horizontally (full within 12 degrees of the axis, gone
                // by 35), cut off sharply just above the horizontal, spill elsewhere.
                let horizontal = nalgebra::Vector2::new(to_point.x, to_point.y);
                let axis_h = nalgebra::Vector2::new(axis.x, axis.y);
                let cos_h = (horizontal.dot(&axis_h) / (horizontal.norm() * axis_h.norm()).max(1e-12)) as f32;
                let (inner, outer) = (0.978f32, 0.819f32);
                let t = ((cos_h - outer) / (inner - outer)).clamp(0.0, 1.0);
                let across = t * t * (3.0 - 2.0 * t);
                let elevation = to_point.z as f32; // sine of the angle above the horizontal
                let up = (1.0 - (elevation + 0.005) / 0.03).clamp(0.0, 1.0);
                let down = (1.0 + (elevation + 0.35) / 0.2).clamp(0.3, 1.0);
                let beam = 0.02 + 0.98 * across * up * down;
                let beam = if cos_h > 0.0 { beam } else { 0.0 };
                (d, d2, intensity * (beam * smooth_window(d2, HEADLIGHT_RANGE) / d2 as f32))
            }
        }
    }

    /// Whether the light casts shadows (lamps do, headlights do not).
    pub fn casts_shadows(&self) -> bool {
        matches!(self, Emitter::Lamp { .. })
    }
}

/// Headlight mounting points and axis in a car's frame (x forward, y left, z up).
pub fn car_headlights(ground: Point3<f64>, yaw: f64) -> [Emitter; 2] {
    let (c, s) = (yaw.cos(), yaw.sin());
    let pitch = 2.0f64.to_radians();
    let axis = Vector3::new(c * pitch.cos(), s * pitch.cos(), -pitch.sin());
    [0.62, -0.62].map(|y| {
        let local = Vector3::new(2.2, y, 0.72);
        let position = ground + Vector3::new(c * local.x - s * local.y, s * local.x + c * local.y, local.z);
        Emitter::Spot { position, axis, intensity: Rgb::grey(HEADLIGHT_INTENSITY) }
    })
}

/// The ego car's headlights for a camera pose (camera frame: x right, y down, z forward):
/// 1 m below and 1.8 m ahead of the camera, 0.75 m either side, aimed 2.5 degrees down.
pub fn ego_headlights(world_from_camera: &Isometry3<f64>) -> [Emitter; 2] {
    let pitch = 2.5f64.to_radians();
    let axis = world_from_camera.rotation * Vector3::new(0.0, pitch.sin(), pitch.cos());
    [0.75, -0.75].map(|x| Emitter::Spot {
        position: world_from_camera * Point3::new(x, 1.0, 1.8),
        axis,
        intensity: Rgb([HEADLIGHT_INTENSITY, HEADLIGHT_INTENSITY * 0.97, HEADLIGHT_INTENSITY * 0.9]),
    })
}

/// Street lamps within range of a camera position, as emitters.
pub fn lamps_near<'a>(street: &'a Street, camera: &Point3<f64>, reach: f64) -> impl Iterator<Item = Emitter> + 'a {
    let colour = street.lamp_colour;
    let camera = *camera;
    street
        .lamps
        .iter()
        .filter(move |l: &&Lamp| (l.position - camera).norm() < reach)
        .map(move |l| Emitter::Lamp { position: l.position, intensity: colour * LAMP_INTENSITY })
}

impl Illumination {
    /// Sun and sky of `condition`; `sun_azimuth` (radians) is chosen per street.
    pub fn sky(condition: Condition, sun_azimuth: f64) -> Illumination {
        let sun_at = |elevation: f64, irradiance: Rgb| Sun {
            towards: Vector3::new(
                elevation.cos() * sun_azimuth.cos(),
                elevation.cos() * sun_azimuth.sin(),
                elevation.sin(),
            ),
            irradiance,
        };
        match condition {
            Condition::Day => Illumination {
                sun: Some(sun_at(38f64.to_radians(), Rgb([3.0, 2.9, 2.7]))),
                sky_zenith: Rgb([0.35, 0.5, 0.85]),
                sky_horizon: Rgb([0.8, 0.85, 0.9]),
                ambient: Rgb([0.75, 0.82, 0.95]),
                emitters: Vec::new(),
            },
            Condition::Dusk => Illumination {
                sun: Some(sun_at(4f64.to_radians(), Rgb([0.45, 0.25, 0.1]))),
                sky_zenith: Rgb([0.03, 0.04, 0.09]),
                sky_horizon: Rgb([0.25, 0.14, 0.08]),
                ambient: Rgb([0.06, 0.06, 0.09]),
                emitters: Vec::new(),
            },
            Condition::Night => Illumination {
                sun: None,
                sky_zenith: Rgb([0.0001, 0.00015, 0.0003]),
                sky_horizon: Rgb([0.001, 0.0007, 0.0005]),
                ambient: Rgb([0.00015, 0.00015, 0.0002]),
                emitters: Vec::new(),
            },
        }
    }

    /// Sky radiance in direction `dir` (any length).
    pub fn sky_radiance(&self, dir: &Vector3<f64>) -> Rgb {
        let up = (dir.z / dir.norm()).clamp(0.0, 1.0) as f32;
        self.sky_horizon.lerp(self.sky_zenith, up.sqrt())
    }

    /// Ambient irradiance on a surface with unit normal `n` (more from above than below).
    pub fn ambient_on(&self, n: &Vector3<f64>) -> Rgb {
        self.ambient * (0.6 + 0.4 * n.z as f32)
    }
}
