//! Seeded procedural streets: road, kerbs and pavements, buildings with set-backs, street
//! lamps, trees, poles and parked cars, laid out along a [`Route`] in metres (world frame:
//! x, y on the ground, z up).
//!
//! Lateral layout (l to the left of the centreline): two 3.5 m lanes (`|l| < 3.5`), a 2 m
//! parking strip, a 0.12 m kerb at `|l| = 5.5`, a pavement of 2.5-4 m, then facades.
//! Traffic keeps to the left, as in Oxford.

use crate::bvh::Bvh;
use crate::color::Rgb;
use crate::route::Route;
use crate::shapes::Shape;
use allday_base::SeededRng;
use nalgebra::{Point3, Vector3};

/// Half the carriageway width, metres (the road is 7 m wide).
pub const ROAD_HALF_WIDTH: f64 = 3.5;
/// Lateral offset of the kerb line, metres.
pub const KERB_OFFSET: f64 = 5.5;
/// Kerb (pavement) height, metres.
pub const KERB_HEIGHT: f64 = 0.12;
/// Lateral offset of a lane's centre, metres.
pub const LANE_OFFSET: f64 = 1.75;
/// Object ids at or above this value are moving cars.
pub const MOVING_ID_BASE: u32 = 1 << 24;
/// The ground's object id (0 is the sky).
pub const GROUND_ID: u32 = 1;

/// Wall finish of a building.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Finish {
    /// Brick courses (with mortar) tinted by `tint`.
    Brick,
    /// Painted render with soft mottling.
    Plaster,
}

/// How one building looks.
#[derive(Clone, Copy, Debug)]
pub struct BuildingStyle {
    /// Wall finish.
    pub finish: Finish,
    /// Wall colour (albedo).
    pub tint: Rgb,
    /// Horizontal window spacing, metres.
    pub window_period: f64,
    /// Storey height, metres.
    pub storey: f64,
    /// Fraction of windows lit after dark.
    pub lit_fraction: f32,
    /// Seed of its texture and lit windows.
    pub seed: u32,
}

/// Parts of a car, for materials and lights.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CarPart {
    /// Painted lower body.
    Body,
    /// Glass cabin.
    Cabin,
    /// Tyre.
    Wheel,
    /// Front lamp.
    Headlight,
    /// Rear lamp.
    TailLight,
}

/// The surface a primitive is made of.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    /// Pavement slabs on top, kerb stone on the sides.
    Pavement,
    /// A facade of the building style with this index.
    Facade(u16),
    /// Flat roofs.
    Roof,
    /// Painted metal (poles, lamp arms).
    Metal,
    /// The emissive head of a street lamp.
    LampHead,
    /// Tree bark.
    Bark,
    /// Tree canopy.
    Foliage,
    /// A part of a car whose paint is `colour`; `lit` for cars with their lights on.
    Car {
        /// Which part.
        part: CarPart,
        /// Paint colour.
        colour: Rgb,
        /// Lights on (moving cars after dark).
        lit: bool,
    },
}

/// A street lamp's light: a point source just under its head.
#[derive(Clone, Copy, Debug)]
pub struct Lamp {
    /// Light position, world metres.
    pub position: Point3<f64>,
    /// Distance along the route.
    pub s: f64,
}

/// A generated street: static geometry with its BVH, materials, lamps and building styles.
#[derive(Clone, Debug)]
pub struct Street {
    /// The road's centreline.
    pub route: Route,
    /// Static primitives.
    pub shapes: Vec<Shape>,
    /// The material of each primitive.
    pub materials: Vec<Material>,
    /// The object each primitive belongs to (a building, a lamp, a car, one side's pavement).
    pub objects: Vec<u32>,
    /// Hierarchy over `shapes`.
    pub bvh: Bvh,
    /// Building styles referenced by [`Material::Facade`].
    pub buildings: Vec<BuildingStyle>,
    /// Street lamps, ordered by `s`.
    pub lamps: Vec<Lamp>,
    /// Colour of the street lamps (sodium or LED), chosen per street.
    pub lamp_colour: Rgb,
    /// Seed of the street's textures.
    pub texture_seed: u32,
}

/// The boxes of a car in its own frame (x forward, y left, z up, origin on the ground at its centre).
pub fn car_parts() -> [(Vector3<f64>, Vector3<f64>, CarPart); 10] {
    let v = Vector3::new;
    [
        (v(0.0, 0.0, 0.62), v(4.3, 1.8, 0.62), CarPart::Body),
        (v(-0.25, 0.0, 1.19), v(2.3, 1.62, 0.52), CarPart::Cabin),
        (v(1.35, 0.78, 0.32), v(0.64, 0.22, 0.64), CarPart::Wheel),
        (v(1.35, -0.78, 0.32), v(0.64, 0.22, 0.64), CarPart::Wheel),
        (v(-1.35, 0.78, 0.32), v(0.64, 0.22, 0.64), CarPart::Wheel),
        (v(-1.35, -0.78, 0.32), v(0.64, 0.22, 0.64), CarPart::Wheel),
        (v(2.16, 0.62, 0.72), v(0.04, 0.32, 0.14), CarPart::Headlight),
        (v(2.16, -0.62, 0.72), v(0.04, 0.32, 0.14), CarPart::Headlight),
        (v(-2.16, 0.62, 0.78), v(0.04, 0.28, 0.12), CarPart::TailLight),
        (v(-2.16, -0.62, 0.78), v(0.04, 0.28, 0.12), CarPart::TailLight),
    ]
}

/// Car body colours to pick from.
pub const CAR_COLOURS: [Rgb; 8] = [
    Rgb([0.55, 0.05, 0.04]),
    Rgb([0.05, 0.12, 0.35]),
    Rgb([0.6, 0.6, 0.62]),
    Rgb([0.04, 0.04, 0.045]),
    Rgb([0.75, 0.75, 0.72]),
    Rgb([0.1, 0.3, 0.12]),
    Rgb([0.5, 0.4, 0.1]),
    Rgb([0.25, 0.25, 0.27]),
];

/// The world boxes of a car standing at `ground` with heading `yaw`.
pub fn place_car(ground: Point3<f64>, yaw: f64) -> impl Iterator<Item = (Shape, CarPart)> {
    let (c, s) = (yaw.cos(), yaw.sin());
    car_parts().into_iter().map(move |(centre, size, part)| {
        let world = ground + Vector3::new(c * centre.x - s * centre.y, s * centre.x + c * centre.y, centre.z);
        (Shape::oriented_box(world, size, yaw), part)
    })
}

struct Builder<'a> {
    route: &'a Route,
    shapes: Vec<Shape>,
    materials: Vec<Material>,
    objects: Vec<u32>,
    object: u32,
}

impl Builder<'_> {
    /// Starts a new object: the primitives added next belong to it.
    fn next_object(&mut self) {
        self.object += 1;
    }

    fn add(&mut self, shape: Shape, material: Material) {
        self.shapes.push(shape);
        self.materials.push(material);
        self.objects.push(self.object);
    }

    /// A box centred at route position (s, l), `base` metres above the ground.
    fn route_box(&mut self, s: f64, l: f64, base: f64, size: Vector3<f64>, material: Material) {
        let p = self.route.offset(s, l);
        let yaw = self.route.heading(s);
        self.add(Shape::oriented_box(Point3::new(p.x, p.y, base + size.z / 2.0), size, yaw), material);
    }

    fn cylinder(&mut self, s: f64, l: f64, base: f64, radius: f64, height: f64, material: Material) {
        let p = self.route.offset(s, l);
        self.add(Shape::Cylinder { base: Point3::new(p.x, p.y, base), radius, height }, material);
    }
}

impl Street {
    /// Generates the street of `seed` covering route distances `[s_from, s_to]`.
    pub fn generate(seed: u64, s_from: f64, s_to: f64, parked_fraction: f64) -> Street {
        let root = SeededRng::new(seed);
        let route = Route::generate(&mut root.fork(1), s_to.max(1.0));
        Self::along(route, &root, s_from, s_to, parked_fraction)
    }

    /// Generates the street of `seed` along a given route. Every kind of element on each
    /// side draws from its own random stream, so a longer street only adds to a shorter one.
    pub fn along(route: Route, root: &SeededRng, s_from: f64, s_to: f64, parked_fraction: f64) -> Street {
        let stream = |n: u64| {
            let mut rng = root.fork(n);
            move |lo: f64, hi: f64| lo + (hi - lo) * rng.next_f64()
        };
        let mut u = stream(2);
        let mut b = Builder {
            route: &route,
            shapes: Vec::new(),
            materials: Vec::new(),
            objects: Vec::new(),
            object: GROUND_ID,
        };
        let mut buildings = Vec::new();
        let mut lamps = Vec::new();
        let lamp_colour = if u(0.0, 1.0) < 0.6 { Rgb([1.0, 0.62, 0.28]) } else { Rgb([0.92, 0.95, 1.0]) };
        let texture_seed = (u(0.0, 1.0) * u32::MAX as f64) as u32;
        for (side_index, side) in [1.0f64, -1.0].into_iter().enumerate() {
            let streams = 10 + 10 * side_index as u64;
            let mut u = stream(streams);
            let pavement = u(2.5, 4.0);
            b.next_object();
            // Kerb + pavement in 3 m chunks (slightly overlapping so curves have no gaps).
            let mut s = s_from;
            while s < s_to {
                b.route_box(
                    s + 1.5,
                    side * (KERB_OFFSET + pavement / 2.0),
                    0.0,
                    Vector3::new(3.06, pavement, KERB_HEIGHT),
                    Material::Pavement,
                );
                s += 3.0;
            }
            // Buildings with set-backs, gaps and varied heights.
            let front = KERB_OFFSET + pavement;
            let mut u = stream(streams + 1);
            let mut s = s_from + u(0.0, 10.0);
            while s < s_to {
                if u(0.0, 1.0) < 0.15 {
                    s += u(3.0, 10.0);
                    continue;
                }
                let curvature = (route.heading(s + 1.0) - route.heading(s)).abs();
                let max_width = if curvature > 1e-6 { (8.0 * 0.3 / curvature).sqrt().min(22.0) } else { 22.0 };
                let width = u(6.0, 22.0).min(max_width);
                let setback = if u(0.0, 1.0) < 0.5 { 0.0 } else { u(0.5, 3.5) };
                let storey = u(2.8, 3.4);
                let storeys = (u(2.0, 6.99)) as usize;
                let height = storeys as f64 * storey + u(0.3, 1.2);
                let depth = 10.0;
                let finish = if u(0.0, 1.0) < 0.55 { Finish::Brick } else { Finish::Plaster };
                let tint = match finish {
                    Finish::Brick => Rgb([u(0.35, 0.55) as f32, u(0.16, 0.25) as f32, u(0.1, 0.16) as f32]),
                    Finish::Plaster => {
                        let base = u(0.45, 0.75) as f32;
                        Rgb([base * u(0.85, 1.05) as f32, base * u(0.85, 1.0) as f32, base * u(0.7, 0.95) as f32])
                    }
                };
                let style = BuildingStyle {
                    finish,
                    tint,
                    window_period: u(2.6, 3.6),
                    storey,
                    lit_fraction: u(0.15, 0.5) as f32,
                    seed: (u(0.0, 1.0) * u32::MAX as f64) as u32,
                };
                buildings.push(style);
                b.next_object();
                let index = (buildings.len() - 1) as u16;
                b.route_box(
                    s + width / 2.0,
                    side * (front + setback + depth / 2.0),
                    0.0,
                    Vector3::new(width, depth, height),
                    Material::Facade(index),
                );
                s += width + if u(0.0, 1.0) < 0.7 { 0.0 } else { u(1.0, 4.0) };
            }
            // Street lamps every 20-35 m, on this side.
            let mut u = stream(streams + 2);
            let mut s = s_from + u(0.0, 30.0);
            let mut lamp_s = Vec::new();
            while s < s_to {
                b.next_object();
                let l_pole = side * (KERB_OFFSET + 0.45);
                b.cylinder(s, l_pole, KERB_HEIGHT, 0.09, 6.5, Material::Metal);
                b.route_box(s, side * (KERB_OFFSET + 0.45 - 0.8), 6.35, Vector3::new(0.1, 1.7, 0.1), Material::Metal);
                let l_head = side * (KERB_OFFSET + 0.45 - 1.55);
                b.route_box(s, l_head, 6.22, Vector3::new(0.6, 0.3, 0.14), Material::LampHead);
                let p = route.offset(s, l_head);
                lamps.push(Lamp { position: Point3::new(p.x, p.y, 6.17), s });
                lamp_s.push(s);
                s += u(20.0, 35.0);
            }
            // Trees and sign poles on the pavement, clear of the lamps.
            let mut u = stream(streams + 3);
            let mut s = s_from + u(0.0, 15.0);
            while s < s_to {
                if lamp_s.iter().all(|&ls| (ls - s).abs() > 3.5) {
                    b.next_object();
                    if u(0.0, 1.0) < 0.6 {
                        let l = side * (front - 0.9);
                        b.cylinder(s, l, KERB_HEIGHT, u(0.12, 0.2), 2.6, Material::Bark);
                        b.cylinder(s, l, 2.4, u(1.0, 1.8), u(2.5, 4.0), Material::Foliage);
                    } else {
                        let l = side * (KERB_OFFSET + 0.35);
                        b.cylinder(s, l, KERB_HEIGHT, 0.04, 2.4, Material::Metal);
                        b.route_box(s, l, 2.1, Vector3::new(0.05, 0.6, 0.6), Material::Metal);
                    }
                }
                s += u(8.0, 25.0);
            }
            // Parked cars in the parking strip, facing the direction of traffic on their side.
            let mut u = stream(streams + 4);
            let mut s = s_from + u(0.0, 6.0);
            while s < s_to {
                if u(0.0, 1.0) < parked_fraction {
                    b.next_object();
                    let p = route.offset(s, side * 4.55);
                    let yaw = route.heading(s) + if side > 0.0 { 0.0 } else { std::f64::consts::PI };
                    let colour = CAR_COLOURS[(u(0.0, 1.0) * CAR_COLOURS.len() as f64) as usize % CAR_COLOURS.len()];
                    for (shape, part) in place_car(Point3::new(p.x, p.y, 0.0), yaw) {
                        b.add(shape, Material::Car { part, colour, lit: false });
                    }
                }
                s += u(5.8, 7.0);
            }
        }
        lamps.sort_by(|a, b| a.s.total_cmp(&b.s));
        let Builder { shapes, materials, objects, .. } = b;
        let bvh = Bvh::build(&shapes);
        Street { route, shapes, materials, objects, bvh, buildings, lamps, lamp_colour, texture_seed }
    }

    /// The object id of static primitive `index` (ids start after [`GROUND_ID`]).
    pub fn object_id(&self, index: usize) -> u32 {
        self.objects.get(index).copied().unwrap_or(0)
    }
}
