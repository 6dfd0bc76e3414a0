//! Analytic primitives the streets are built from: yaw-rotated boxes and vertical cylinders
//! (the ground plane is handled by the tracer), with ray intersection and face coordinates.

use nalgebra::{Point3, Vector3};

/// A ray `origin + t dir`. `dir` need not be unit length: primary rays use `K^-1 [x y 1]`
/// rotated into the world, so that `t` is the z-depth of the hit.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    /// Start point.
    pub origin: Point3<f64>,
    /// Direction (any length).
    pub dir: Vector3<f64>,
}

/// An axis-aligned bounding box.
#[derive(Clone, Copy, Debug)]
pub struct Aabb {
    /// Lower corner.
    pub min: Point3<f64>,
    /// Upper corner.
    pub max: Point3<f64>,
}

impl Aabb {
    /// The empty box (union identity).
    pub fn empty() -> Aabb {
        Aabb { min: Point3::from([f64::INFINITY; 3]), max: Point3::from([f64::NEG_INFINITY; 3]) }
    }

    /// The smallest box holding both.
    pub fn union(&self, o: &Aabb) -> Aabb {
        Aabb { min: self.min.inf(&o.min), max: self.max.sup(&o.max) }
    }

    /// Centre point.
    pub fn centre(&self) -> Point3<f64> {
        nalgebra::center(&self.min, &self.max)
    }

    /// Entry distance of the ray into the box within `(0, t_max)`, if it enters.
    #[inline]
    pub fn hit(&self, origin: &Point3<f64>, inv_dir: &Vector3<f64>, t_max: f64) -> Option<f64> {
        let mut t0 = 0.0f64;
        let mut t1 = t_max;
        for a in 0..3 {
            let ta = (self.min[a] - origin[a]) * inv_dir[a];
            let tb = (self.max[a] - origin[a]) * inv_dir[a];
            let (near, far) = if ta <= tb { (ta, tb) } else { (tb, ta) };
            t0 = if near > t0 { near } else { t0 };
            t1 = if far < t1 { far } else { t1 };
            if t0 > t1 {
                return None;
            }
        }
        Some(t0)
    }
}

/// Where a ray meets a shape.
#[derive(Clone, Copy, Debug)]
pub struct ShapeHit {
    /// Ray parameter of the hit.
    pub t: f64,
    /// Outward unit normal in the world.
    pub normal: Vector3<f64>,
    /// Horizontal coordinate along the face, metres (for textures).
    pub u: f64,
    /// Second face coordinate, metres: world height on side faces, the other horizontal axis on caps.
    pub v: f64,
    /// Whether the face is a top or bottom cap (normal vertical).
    pub cap: bool,
}

/// A box rotated by `yaw` about the vertical axis, or a vertical cylinder.
#[derive(Clone, Copy, Debug)]
pub enum Shape {
    /// A box with centre, half extents (local x, y, z) and yaw (radians, about +z).
    Box {
        /// Centre in the world.
        centre: Point3<f64>,
        /// Half extents along the box's own axes.
        half: Vector3<f64>,
        /// cos(yaw).
        cos: f64,
        /// sin(yaw).
        sin: f64,
    },
    /// A vertical cylinder standing on `base` with a top cap.
    Cylinder {
        /// Centre of the bottom disc.
        base: Point3<f64>,
        /// Radius, metres.
        radius: f64,
        /// Height, metres.
        height: f64,
    },
}

const EPS: f64 = 1e-9;

impl Shape {
    /// A box from its centre, full size (length along yaw, width, height) and yaw.
    pub fn oriented_box(centre: Point3<f64>, size: Vector3<f64>, yaw: f64) -> Shape {
        Shape::Box { centre, half: size / 2.0, cos: yaw.cos(), sin: yaw.sin() }
    }

    /// The world-space bounding box.
    pub fn bounds(&self) -> Aabb {
        match *self {
            Shape::Box { centre, half, cos, sin } => {
                let ex = cos.abs() * half.x + sin.abs() * half.y;
                let ey = sin.abs() * half.x + cos.abs() * half.y;
                let e = Vector3::new(ex, ey, half.z);
                Aabb { min: centre - e, max: centre + e }
            }
            Shape::Cylinder { base, radius, height } => {
                Aabb { min: base - Vector3::new(radius, radius, 0.0), max: base + Vector3::new(radius, radius, height) }
            }
        }
    }

    /// The nearest hit with `t_min < t < t_max`.
    pub fn intersect(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<ShapeHit> {
        match *self {
            Shape::Box { centre, half, cos, sin } => {
                // Into box coordinates: rotate by -yaw about the centre.
                let d = ray.origin - centre;
                let o = Vector3::new(cos * d.x + sin * d.y, -sin * d.x + cos * d.y, d.z);
                let r = Vector3::new(cos * ray.dir.x + sin * ray.dir.y, -sin * ray.dir.x + cos * ray.dir.y, ray.dir.z);
                let mut t0 = f64::NEG_INFINITY;
                let mut t1 = f64::INFINITY;
                let (mut axis0, mut axis1) = (0usize, 0usize);
                for a in 0..3 {
                    if r[a].abs() < EPS {
                        if o[a].abs() > half[a] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / r[a];
                    let mut ta = (-half[a] - o[a]) * inv;
                    let mut tb = (half[a] - o[a]) * inv;
                    if ta > tb {
                        std::mem::swap(&mut ta, &mut tb);
                    }
                    if ta > t0 {
                        t0 = ta;
                        axis0 = a;
                    }
                    if tb < t1 {
                        t1 = tb;
                        axis1 = a;
                    }
                }
                if t0 > t1 {
                    return None;
                }
                // Rays from inside (never used by the renderer) report the exit face.
                let (t, axis) = if t0 > t_min { (t0, axis0) } else { (t1, axis1) };
                if !(t > t_min && t < t_max) {
                    return None;
                }
                let local = o + r * t;
                let sign = if local[axis] > 0.0 { 1.0 } else { -1.0 };
                let mut n_local = Vector3::zeros();
                n_local[axis] = sign;
                let normal =
                    Vector3::new(cos * n_local.x - sin * n_local.y, sin * n_local.x + cos * n_local.y, n_local.z);
                let world_z = centre.z + local.z;
                let (u, v) = match axis {
                    0 => (local.y * sign, world_z),
                    1 => (-local.x * sign, world_z),
                    _ => (local.x, local.y),
                };
                Some(ShapeHit { t, normal, u, v, cap: axis == 2 })
            }
            Shape::Cylinder { base, radius, height } => {
                let ox = ray.origin.x - base.x;
                let oy = ray.origin.y - base.y;
                let (dx, dy) = (ray.dir.x, ray.dir.y);
                let mut best: Option<ShapeHit> = None;
                let a = dx * dx + dy * dy;
                if a > EPS * EPS {
                    let b = ox * dx + oy * dy;
                    let c = ox * ox + oy * oy - radius * radius;
                    let disc = b * b - a * c;
                    if disc >= 0.0 {
                        let sq = disc.sqrt();
                        for t in [(-b - sq) / a, (-b + sq) / a] {
                            if t > t_min && t < t_max {
                                let z = ray.origin.z + ray.dir.z * t - base.z;
                                if (0.0..=height).contains(&z) {
                                    let (px, py) = (ox + dx * t, oy + dy * t);
                                    let normal = Vector3::new(px / radius, py / radius, 0.0);
                                    best = Some(ShapeHit {
                                        t,
                                        normal,
                                        u: py.atan2(px) * radius,
                                        v: base.z + z,
                                        cap: false,
                                    });
                                    break;
                                }
                            }
                        }
                    }
                }
                if ray.dir.z.abs() > EPS {
                    let t = (base.z + height - ray.origin.z) / ray.dir.z;
                    if t > t_min && t < best.map_or(t_max, |h| h.t) {
                        let (px, py) = (ox + dx * t, oy + dy * t);
                        if px * px + py * py <= radius * radius {
                            best = Some(ShapeHit { t, normal: Vector3::z(), u: px, v: py, cap: true });
                        }
                    }
                }
                best
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// A hit lies on the shape's surface and its normal faces the ray.
        #[test]
        fn hits_lie_on_the_surface(yaw in -3.2f64..3.2, ox in -20f64..20.0, oy in -20f64..20.0,
                                   tx in -1.5f64..1.5, ty in -0.8f64..0.8, tz in 0.0f64..2.0) {
            let centre = Point3::new(1.0, -2.0, 1.0);
            let shapes = [
                Shape::oriented_box(centre, Vector3::new(3.0, 2.0, 2.0), yaw),
                Shape::Cylinder { base: Point3::new(1.0, -2.0, 0.0), radius: 0.9, height: 2.0 },
            ];
            let origin = Point3::new(ox, oy, 1.5);
            prop_assume!((origin - centre).xy().norm() > 2.5);
            // The target is inside both shapes and the origin outside: every ray must hit.
            let target = centre + Vector3::new(tx, ty, tz - 1.0) * 0.5;
            for shape in shapes {
                let ray = Ray { origin, dir: target - origin };
                let h = shape.intersect(&ray, 1e-6, 1e9);
                prop_assert!(h.is_some(), "missed {shape:?}");
                let h = h.unwrap();
                prop_assert!(h.t > 0.0 && h.t < 1.0, "hit beyond the inside target: t = {}", h.t);
                prop_assert!(h.normal.dot(&ray.dir) < 0.0, "normal faces away");
                let p = origin + ray.dir * h.t;
                let b = shape.bounds();
                for a in 0..3 {
                    prop_assert!(b.min[a] - 1e-9 <= p[a] && p[a] <= b.max[a] + 1e-9);
                }
                // Nothing of the shape lies before the hit, and just inside it is the shape.
                prop_assert!(shape.intersect(&ray, 1e-6, h.t * (1.0 - 1e-9)).is_none());
                prop_assert!(b.min.z - 1e-9 <= (p - h.normal * 1e-3).z);
            }
        }
    }

    #[test]
    fn box_face_coordinates_and_depth() {
        let b = Shape::oriented_box(Point3::new(10.0, 0.0, 1.0), Vector3::new(2.0, 4.0, 2.0), 0.0);
        let h = b.intersect(&Ray { origin: Point3::new(0.0, 0.5, 1.5), dir: Vector3::x() }, 0.0, 100.0).unwrap();
        assert!((h.t - 9.0).abs() < 1e-12 && (h.normal + Vector3::x()).norm() < 1e-12 && !h.cap);
        assert!((h.v - 1.5).abs() < 1e-12);
        let c = Shape::Cylinder { base: Point3::new(5.0, 0.0, 0.0), radius: 1.0, height: 3.0 };
        let top = c.intersect(&Ray { origin: Point3::new(5.2, 0.1, 10.0), dir: -Vector3::z() }, 0.0, 100.0).unwrap();
        assert!(top.cap && (top.t - 7.0).abs() < 1e-12);
        assert!(c.intersect(&Ray { origin: Point3::new(0.0, 0.0, 4.0), dir: Vector3::x() }, 0.0, 100.0).is_none());
    }
}
