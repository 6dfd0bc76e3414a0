//! Surface appearance: albedo, emission and a small specular term for every material, from
//! procedural textures anchored to the world (so a surface point looks the same in every
//! frame) and band-limited to the pixel footprint.

use crate::color::Rgb;
use crate::config::Condition;
use crate::pattern::{band, fbm, hash, keep, pulse};
use crate::street::{CarPart, Finish, KERB_OFFSET, LANE_OFFSET, Material, ROAD_HALF_WIDTH, Street};
use nalgebra::Point3;

/// How a surface point reflects and emits light.
#[derive(Clone, Copy, Debug, Default)]
pub struct Surface {
    /// Diffuse reflectance k_d.
    pub albedo: Rgb,
    /// Emitted radiance (lamp heads, lit windows, car lights).
    pub emission: Rgb,
    /// Specular coefficient k_s.
    pub specular: f32,
    /// Specular exponent k_n (used as an integer).
    pub shininess: f32,
}

impl Surface {
    fn diffuse(albedo: Rgb) -> Surface {
        Surface { albedo, emission: Rgb::BLACK, specular: 0.0, shininess: 1.0 }
    }

    /// Whether the point emits light (its lighting change is undefined).
    pub fn is_emissive(&self) -> bool {
        self.emission.luminance() > 1e-7
    }
}

/// Where on a surface a ray landed, in the coordinates textures use.
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoint {
    /// World position.
    pub p: Point3<f64>,
    /// Face coordinate along the face, metres.
    pub u: f64,
    /// Second face coordinate (world height on side faces), metres.
    pub v: f64,
    /// Whether the face is horizontal (a top cap).
    pub cap: bool,
    /// Pixel footprint on the surface, metres.
    pub footprint: f64,
}

fn grey_noise(base: f32, amount: f32, n: f32) -> Rgb {
    Rgb::grey((base * (1.0 + amount * n)).max(0.0))
}

/// The appearance of the ground (road, parking strip, verges) at route coordinates (s, l).
fn ground(street: &Street, sp: &SurfacePoint) -> Surface {
    let seed = street.texture_seed;
    let (s, l) = street.route.locate(&sp.p.xy());
    let (x, y, w) = (sp.p.x, sp.p.y, sp.footprint);
    let al = l.abs();
    if al > KERB_OFFSET {
        // Verge behind the pavement (between buildings): gravel and grass.
        let n = fbm(x, y, seed ^ 0x51, 0.4, 7, w);
        let grass = Rgb([0.12, 0.2, 0.07]).lerp(Rgb([0.25, 0.23, 0.2]), (0.5 + n).clamp(0.0, 1.0));
        return Surface::diffuse(grass * (1.0 + 0.3 * fbm(x, y, seed ^ 0x52, 4.0, 4, w)));
    }
    let patches = fbm(x, y, seed ^ 0x11, 0.15, 4, w);
    let grain = fbm(x, y, seed ^ 0x12, 3.0, 5, w);
    let base = if al > ROAD_HALF_WIDTH { 0.15 } else { 0.12 };
    let asphalt = grey_noise(base, 0.55, patches + 0.8 * grain) * road_wear(s, l, x, y, seed, w);
    // Markings: dashed centre line (3 m every 9 m) and solid edge lines.
    let centre = band(l, -0.06, 0.06, w) * pulse(s, 9.0, 3.0, w);
    let edge = band(al, ROAD_HALF_WIDTH - 0.2, ROAD_HALF_WIDTH - 0.08, w);
    let paint = (centre + edge).min(1.0);
    let worn = 0.6 + 0.1 * fbm(x, y, seed ^ 0x13, 1.0, 4, w);
    let albedo = asphalt.lerp(Rgb::grey(worn), paint);
    Surface { albedo, emission: Rgb::BLACK, specular: 0.02, shininess: 8.0 }
}

/// Coarse wear of the carriageway and parking strips, as a factor on the asphalt's albedo:
/// patched repairs, tyre tracks, stains and manhole covers. They are metres wide, so they
/// keep their contrast at low resolution, where the asphalt's grain is band-limited away
/// and the road was nearly invisible to the photometric loss (issue 22: at 128x64 a road
/// placed at 100 m warped almost as well as the true one).
fn road_wear(s: f64, l: f64, x: f64, y: f64, seed: u32, w: f64) -> f32 {
    // Repairs: in 45 % of the 6 m x 3.5 m cells, a 1.5-4.5 m x 1-2.5 m rectangle of
    // fresher (darker) or older (lighter) asphalt.
    let (cs, cl) = ((s / 6.0).floor(), (l / 3.5).floor());
    let mut repairs = 0.0f32;
    for (ds, dl) in [(0.0, 0.0), (-1.0, 0.0), (0.0, -1.0), (-1.0, -1.0)] {
        let (i, j) = ((cs + ds) as i64, (cl + dl) as i64);
        let h = |k: u32| hash(i, j, seed ^ 0x71 ^ k.wrapping_mul(0x9E37));
        if h(0) > 0.45 {
            continue;
        }
        let (len, wid) = (1.5 + 3.0 * h(1) as f64, 1.0 + 1.5 * h(2) as f64);
        let s0 = (cs + ds) * 6.0 + h(3) as f64 * 6.0;
        let l0 = (cl + dl) * 3.5 + h(4) as f64 * 3.5;
        let cover = band(s, s0, s0 + len, w) * band(l, l0, l0 + wid, w);
        let shade = if h(5) < 0.5 { -0.45 } else { 0.55 };
        repairs += cover * shade;
    }
    // Tyre tracks: two darker bands per lane, 0.4 m wide, their darkness varying over ~10 m.
    let mut tracks = 0.0f32;
    for lane in [-LANE_OFFSET, LANE_OFFSET] {
        for wheel in [-0.8, 0.8] {
            let c = lane + wheel;
            tracks += band(l, c - 0.2, c + 0.2, w);
        }
    }
    let track_strength = 0.3 * (0.6 + 0.4 * fbm(s, l, seed ^ 0x72, 0.1, 2, w));
    // Stains: metre-scale blotches.
    let stains = 0.6 * fbm(x, y, seed ^ 0x73, 0.5, 4, w);
    // Manhole covers: 0.8 m squares in the ego lane every 23 m.
    let manhole = pulse(s + 5.0, 23.0, 0.8, w) * band(l, LANE_OFFSET - 0.9, LANE_OFFSET - 0.1, w);
    ((1.0 + repairs) * (1.0 - track_strength * tracks.min(1.0)) * (1.0 + stains) * (1.0 - 0.5 * manhole)).max(0.05)
}

fn pavement(street: &Street, sp: &SurfacePoint) -> Surface {
    let seed = street.texture_seed;
    let w = sp.footprint;
    if sp.cap {
        let (s, l) = street.route.locate(&sp.p.xy());
        let joints = 1.0 - (1.0 - pulse(s, 0.6, 0.02, w)) * (1.0 - pulse(l.abs(), 0.6, 0.02, w));
        let slab_shade = if keep(1.0 / 0.6, w) > 0.0 {
            (hash((s / 0.6).floor() as i64, (l.abs() / 0.6).floor() as i64, seed) - 0.5) * 0.12 * keep(1.0 / 0.6, w)
        } else {
            0.0
        };
        let n = fbm(sp.p.x, sp.p.y, seed ^ 0x21, 0.3, 7, w);
        let slab = grey_noise(0.34, 0.5, n + slab_shade);
        Surface::diffuse(slab.lerp(Rgb::grey(0.2), joints))
    } else {
        Surface::diffuse(grey_noise(0.45, 0.2, fbm(sp.u, sp.v, seed ^ 0x22, 2.0, 5, w)))
    }
}

fn facade(street: &Street, index: u16, condition: Condition, sp: &SurfacePoint) -> Surface {
    let Some(style) = street.buildings.get(index as usize) else {
        return Surface::diffuse(Rgb::grey(0.3));
    };
    let w = sp.footprint;
    let seed = style.seed;
    if sp.cap {
        return Surface::diffuse(grey_noise(0.22, 0.3, fbm(sp.u, sp.v, seed, 0.5, 5, w)));
    }
    let (u, v) = (sp.u, sp.v);
    let large = fbm(u, v, seed ^ 0x31, 0.25, 4, w);
    let wall = match style.finish {
        Finish::Brick => {
            let course = 0.075;
            let row = (v / course).floor() as i64;
            let stagger = if row.rem_euclid(2) == 1 { 0.1125 } else { 0.0 };
            let mortar_h = pulse(v, course, 0.012, w);
            let mortar_v = pulse(u + stagger, 0.225, 0.012, w);
            let mortar = 1.0 - (1.0 - mortar_h) * (1.0 - mortar_v);
            let k = keep(1.0 / 0.225, w);
            let brick =
                if k > 0.0 { (hash(((u + stagger) / 0.225).floor() as i64, row, seed) - 0.5) * 0.35 * k } else { 0.0 };
            let brick_colour = style.tint * (1.0 + 0.45 * large + 0.25 * fbm(u, v, seed ^ 0x36, 2.0, 5, w) + brick);
            brick_colour.lerp(Rgb([0.55, 0.53, 0.5]), mortar)
        }
        Finish::Plaster => {
            let mottle = fbm(u, v, seed ^ 0x32, 1.0, 6, w);
            let grime = 0.8 + 0.2 * (v / 1.2).clamp(0.0, 1.0) as f32;
            style.tint * ((1.0 + 0.35 * large + 0.3 * mottle) * grime)
        }
    };
    // A string course at every floor line and a plinth.
    let course = pulse(v - 0.05, style.storey, 0.15, w).max(band(v, -1.0, 0.45, w));
    let wall = wall.lerp(style.tint * 0.6 + Rgb::grey(0.12), course * 0.7);
    // Windows: shop fronts on the ground floor, a regular grid above.
    let p = style.window_period;
    let (window, iu, iv) = if v < style.storey {
        let cover = pulse(u - 0.3, p * 2.0, p * 1.4, w) * band(v, 0.55, style.storey - 0.45, w);
        (cover, ((u - 0.3) / (p * 2.0)).floor() as i64, 0)
    } else {
        let cover = pulse(u - 0.2, p, 1.25, w) * pulse(v - 0.85, style.storey, 1.5, w);
        (cover, ((u - 0.2) / p).floor() as i64, (v / style.storey).floor() as i64)
    };
    let reflection = 0.04 + 0.03 * fbm(u, v, seed ^ 0x33, 0.7, 3, w);
    let glass = Rgb([reflection, reflection * 1.1, reflection * 1.3]);
    let albedo = wall.lerp(glass, window);
    let lit_fraction = match condition {
        Condition::Day => 0.0,
        Condition::Dusk => style.lit_fraction * 0.5,
        Condition::Night => style.lit_fraction,
    };
    let lit = hash(iu, iv, seed ^ 0x34);
    let emission = if window > 0.0 && lit < lit_fraction {
        Rgb([1.0, 0.78, 0.5]) * (0.002 * window * (0.5 + hash(iu, iv, seed ^ 0x35)))
    } else {
        Rgb::BLACK
    };
    Surface { albedo, emission, specular: 0.15 * window, shininess: 40.0 }
}

fn car(part: CarPart, colour: Rgb, lit: bool, street: &Street, sp: &SurfacePoint) -> Surface {
    let on = |e: Rgb| if lit { e } else { Rgb::BLACK };
    match part {
        CarPart::Body => Surface { albedo: colour, emission: Rgb::BLACK, specular: 0.3, shininess: 40.0 },
        CarPart::Cabin => {
            let dirt = fbm(sp.u, sp.v, street.texture_seed ^ 0x41, 2.0, 3, sp.footprint);
            Surface { albedo: grey_noise(0.05, 0.3, dirt), emission: Rgb::BLACK, specular: 0.4, shininess: 60.0 }
        }
        CarPart::Wheel => Surface::diffuse(Rgb::grey(0.03)),
        CarPart::Headlight => {
            Surface { albedo: Rgb::grey(0.6), emission: on(Rgb([0.8, 0.8, 0.75])), specular: 0.3, shininess: 40.0 }
        }
        CarPart::TailLight => Surface {
            albedo: Rgb([0.45, 0.04, 0.03]),
            emission: on(Rgb([0.08, 0.005, 0.003])),
            specular: 0.3,
            shininess: 40.0,
        },
    }
}

/// The surface at `sp`: `material` is `None` for the ground plane.
pub fn surface(street: &Street, condition: Condition, material: Option<Material>, sp: &SurfacePoint) -> Surface {
    let seed = street.texture_seed;
    let w = sp.footprint;
    match material {
        None => ground(street, sp),
        Some(Material::Pavement) => pavement(street, sp),
        Some(Material::Facade(i)) => facade(street, i, condition, sp),
        Some(Material::Roof) => Surface::diffuse(Rgb::grey(0.2)),
        Some(Material::Metal) => Surface {
            albedo: grey_noise(0.3, 0.2, fbm(sp.u, sp.v, seed ^ 0x61, 1.0, 3, w)),
            emission: Rgb::BLACK,
            specular: 0.25,
            shininess: 20.0,
        },
        Some(Material::LampHead) => Surface {
            albedo: Rgb::grey(0.2),
            emission: if condition.lights_on() { street.lamp_colour * 0.6 } else { Rgb::BLACK },
            specular: 0.0,
            shininess: 1.0,
        },
        Some(Material::Bark) => {
            Surface::diffuse(Rgb([0.22, 0.15, 0.09]) * (1.0 + 0.4 * fbm(sp.u, sp.v, seed ^ 0x62, 3.0, 4, w)))
        }
        Some(Material::Foliage) => {
            let n = fbm(sp.u, sp.v, seed ^ 0x63, 0.8, 6, w);
            Surface::diffuse(Rgb([0.1, 0.19, 0.06]) * (1.0 + 0.9 * n))
        }
        Some(Material::Car { part, colour, lit }) => car(part, colour, lit, street, sp),
    }
}
