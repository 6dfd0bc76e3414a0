//! Ray casting and shading of one instant of a drive: the [`Scene`] at time `t` (ego pose,
//! moving cars, lights) and the per-pixel radiance B(p) with exact geometry.
//!
//! Shading is the supplementary's Phong model: B = k_d (ambient + sum_l E_l (N.L)) +
//! k_s sum_l E_l (R.V)^k_n + emission, with E_l the light's irradiance (1/d^2 falloff,
//! lamp distribution or headlight cone) and shadow rays for the sun and the lamps.

use crate::bvh::inverse_direction;
use crate::color::Rgb;
use crate::lights::{Illumination, car_headlights, ego_headlights, lamps_near};
use crate::materials::{Surface, SurfacePoint, surface};
use crate::shapes::{Aabb, Ray, Shape};
use crate::street::{CarPart, GROUND_ID, MOVING_ID_BASE, Material, Street, place_car};
use crate::world::World;
use allday_base::Intrinsics;
use nalgebra::{Isometry3, Point3, Vector3};

/// A moving car placed at one instant.
#[derive(Clone, Debug)]
pub struct PlacedCar {
    shapes: Vec<(Shape, CarPart)>,
    bounds: Aabb,
    /// Ground position of the car's centre.
    pub ground: Point3<f64>,
    /// Heading, radians.
    pub yaw: f64,
    colour: Rgb,
}

impl PlacedCar {
    /// Maps a world point on this car to the car's own frame.
    pub fn to_local(&self, p: &Point3<f64>) -> Vector3<f64> {
        let d = p - self.ground;
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        Vector3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z)
    }

    /// Maps a point of the car's frame to the world.
    pub fn to_world(&self, q: &Vector3<f64>) -> Point3<f64> {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        self.ground + Vector3::new(c * q.x - s * q.y, s * q.x + c * q.y, q.z)
    }
}

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HitKind {
    /// The ground plane z = 0.
    Ground,
    /// Static primitive `i` of the street.
    Static(usize),
    /// Part `part` of moving car `car`.
    Car {
        /// Index into the scene's cars (the same in every scene of a sequence).
        car: usize,
        /// Index of the part.
        part: usize,
    },
}

/// The nearest intersection of a ray with the scene.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Ray parameter (the z-depth for primary rays).
    pub t: f64,
    /// World position.
    pub point: Point3<f64>,
    /// Unit outward normal.
    pub normal: Vector3<f64>,
    /// What was hit.
    pub kind: HitKind,
    /// Face coordinates for texturing.
    pub u: f64,
    /// Second face coordinate.
    pub v: f64,
    /// Horizontal face.
    pub cap: bool,
}

impl Hit {
    /// The object id: 1 the ground, static objects from 2, moving cars from [`MOVING_ID_BASE`].
    pub fn object_id(&self, street: &Street) -> u32 {
        match self.kind {
            HitKind::Ground => GROUND_ID,
            HitKind::Static(i) => street.object_id(i),
            HitKind::Car { car, .. } => MOVING_ID_BASE + car as u32,
        }
    }

    /// Whether the hit is on a moving object.
    pub fn is_moving(&self) -> bool {
        matches!(self.kind, HitKind::Car { .. })
    }
}

/// The world at one instant.
pub struct Scene<'a> {
    /// The static world, trajectory and traffic.
    pub world: &'a World,
    /// Time since the first frame, seconds.
    pub time: f64,
    /// World-from-camera pose.
    pub camera: Isometry3<f64>,
    /// Moving cars (index = car number in the traffic).
    pub cars: Vec<PlacedCar>,
    /// The cars near enough to the camera to be seen or cast shadows on what is seen.
    near_cars: Vec<usize>,
    /// Lights.
    pub light: Illumination,
}

const SHADOW_EPS: f64 = 2e-4;
/// Cars further than this from the camera are not traced (they would cover under a pixel).
const NEAR_CARS_M: f64 = 250.0;

impl<'a> Scene<'a> {
    /// The scene at `time` seconds.
    pub fn at(world: &'a World, time: f64) -> Scene<'a> {
        let camera = world.trajectory.pose(&world.street.route, time);
        let condition = world.config.condition;
        let mut light = Illumination::sky(condition, world.sun_azimuth);
        let mut cars = Vec::with_capacity(world.traffic.len());
        for car in &world.traffic {
            let (ground, yaw) = car.pose(&world.street.route, time);
            let shapes: Vec<(Shape, CarPart)> = place_car(ground, yaw).collect();
            let bounds = shapes.iter().fold(Aabb::empty(), |b, (s, _)| b.union(&s.bounds()));
            if condition.lights_on() && (ground - camera.translation.vector).coords.norm() < 160.0 {
                light.emitters.extend(car_headlights(ground, yaw));
            }
            cars.push(PlacedCar { shapes, bounds, ground, yaw, colour: car.colour });
        }
        let eye = Point3::from(camera.translation.vector);
        let near_cars = (0..cars.len()).filter(|&i| (cars[i].ground - eye).norm() < NEAR_CARS_M).collect();
        if condition.lights_on() {
            light.emitters.extend(lamps_near(&world.street, &eye, 160.0));
            light.emitters.extend(ego_headlights(&camera));
        }
        Scene { world, time, camera, cars, near_cars, light }
    }

    /// The nearest hit with `t_min < t < t_max`.
    pub fn nearest(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<Hit> {
        let street = &self.world.street;
        let mut best: Option<Hit> = None;
        let mut limit = t_max;
        if ray.dir.z < 0.0 {
            let t = -ray.origin.z / ray.dir.z;
            if t > t_min && t < limit {
                let point = ray.origin + ray.dir * t;
                limit = t;
                best = Some(Hit {
                    t,
                    point,
                    normal: Vector3::z(),
                    kind: HitKind::Ground,
                    u: point.x,
                    v: point.y,
                    cap: true,
                });
            }
        }
        if let Some((i, h)) = street.bvh.nearest(&street.shapes, ray, t_min, limit) {
            limit = h.t;
            best = Some(Hit {
                t: h.t,
                point: ray.origin + ray.dir * h.t,
                normal: h.normal,
                kind: HitKind::Static(i),
                u: h.u,
                v: h.v,
                cap: h.cap,
            });
        }
        let inv = inverse_direction(&ray.dir);
        for &c in &self.near_cars {
            let car = &self.cars[c];
            if car.bounds.hit(&ray.origin, &inv, limit).is_none() {
                continue;
            }
            for (p, (shape, _)) in car.shapes.iter().enumerate() {
                if let Some(h) = shape.intersect(ray, t_min, limit) {
                    limit = h.t;
                    best = Some(Hit {
                        t: h.t,
                        point: ray.origin + ray.dir * h.t,
                        normal: h.normal,
                        kind: HitKind::Car { car: c, part: p },
                        u: h.u,
                        v: h.v,
                        cap: h.cap,
                    });
                }
            }
        }
        best
    }

    /// Whether anything blocks the ray within `(t_min, t_max)`.
    pub fn blocked(&self, ray: &Ray, t_min: f64, t_max: f64) -> bool {
        let street = &self.world.street;
        if ray.dir.z < 0.0 {
            let t = -ray.origin.z / ray.dir.z;
            if t > t_min && t < t_max {
                return true;
            }
        }
        if street.bvh.any(&street.shapes, ray, t_min, t_max) {
            return true;
        }
        let inv = inverse_direction(&ray.dir);
        self.near_cars.iter().map(|&c| &self.cars[c]).any(|car| {
            car.bounds.hit(&ray.origin, &inv, t_max).is_some()
                && car.shapes.iter().any(|(s, _)| s.intersect(ray, t_min, t_max).is_some())
        })
    }

    /// The material at a hit (`None` for the ground).
    pub fn material(&self, kind: HitKind) -> Option<Material> {
        match kind {
            HitKind::Ground => None,
            HitKind::Static(i) => Some(self.world.street.materials[i]),
            HitKind::Car { car, part } => {
                let c = &self.cars[car];
                Some(Material::Car {
                    part: c.shapes[part].1,
                    colour: c.colour,
                    lit: self.world.config.condition.lights_on(),
                })
            }
        }
    }

    /// The surface at a hit seen with pixel `footprint` metres.
    pub fn surface(&self, hit: &Hit, footprint: f64) -> Surface {
        let sp = SurfacePoint { p: hit.point, u: hit.u, v: hit.v, cap: hit.cap, footprint };
        surface(&self.world.street, self.world.config.condition, self.material(hit.kind), &sp)
    }

    /// Reflected radiance B(p) (without emission) of a surface point seen from `eye`.
    pub fn reflected(&self, point: &Point3<f64>, normal: &Vector3<f64>, s: &Surface, eye: &Point3<f64>) -> Rgb {
        let light = &self.light;
        let mut diffuse = light.ambient_on(normal);
        let mut specular = Rgb::BLACK;
        let ks = s.specular * self.world.config.specular as f32;
        let view = (eye - point).normalize();
        let origin = point + normal * SHADOW_EPS;
        let mut add = |to_light: Vector3<f64>, irradiance: Rgb| {
            let l = to_light.normalize();
            let cos = normal.dot(&l);
            if cos <= 0.0 {
                return;
            }
            diffuse += irradiance * cos as f32;
            if ks > 0.0 {
                let r = normal * (2.0 * cos) - l;
                let rv = r.dot(&view);
                if rv > 0.0 {
                    specular += irradiance * (ks * (rv as f32).powi(s.shininess as i32));
                }
            }
        };
        if let Some(sun) = &light.sun
            && normal.dot(&sun.towards) > 0.0
            && !self.blocked(&Ray { origin, dir: sun.towards }, 0.0, 1e4)
        {
            add(sun.towards, sun.irradiance);
        }
        // Lights adding under 2 % of the ambient term are not worth a shadow ray.
        let negligible = 0.02 * light.ambient.luminance();
        for e in &light.emitters {
            let (to_light, _, irradiance) = e.towards(point);
            if irradiance.0 == [0.0; 3] || normal.dot(&to_light) <= 0.0 {
                continue;
            }
            if e.casts_shadows()
                && irradiance.luminance() > negligible
                && self.blocked(&Ray { origin, dir: to_light }, 0.0, 1.0 - 1e-4)
            {
                continue;
            }
            add(to_light, irradiance);
        }
        s.albedo.tint(diffuse) + specular
    }

    /// The primary ray through pixel (x, y): `t` along it is the z-depth.
    pub fn pixel_ray(&self, k: &Intrinsics, x: f64, y: f64) -> Ray {
        let d = Vector3::new((x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0);
        Ray { origin: Point3::from(self.camera.translation.vector), dir: self.camera.rotation * d }
    }
}

/// What one pixel sees at one instant.
#[derive(Clone, Copy, Debug)]
pub struct PixelSample {
    /// The surface hit, `None` for the sky.
    pub hit: Option<Hit>,
    /// Its appearance.
    pub surface: Surface,
    /// Radiance B (reflected + emitted) towards the camera.
    pub radiance: Rgb,
}

/// Casts the primary ray of pixel (x, y) and shades the hit.
pub fn sample_pixel(scene: &Scene, k: &Intrinsics, x: usize, y: usize) -> PixelSample {
    let ray = scene.pixel_ray(k, x as f64, y as f64);
    match scene.nearest(&ray, 1e-6, 1e5) {
        None => PixelSample { hit: None, surface: Surface::default(), radiance: scene.light.sky_radiance(&ray.dir) },
        Some(hit) => {
            let unit = ray.dir.normalize();
            let grazing = hit.normal.dot(&unit).abs().max(0.1);
            let footprint = hit.t / k.fx.min(k.fy) / grazing;
            let s = scene.surface(&hit, footprint);
            let radiance = scene.reflected(&hit.point, &hit.normal, &s, &ray.origin) + s.emission;
            PixelSample { hit: Some(hit), surface: s, radiance }
        }
    }
}
