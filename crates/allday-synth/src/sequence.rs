//! Rendering a sequence frame by frame, in order (auto-exposure depends on the previous
//! frame), with the ground truth that needs the next frame: forward flow and the lighting
//! change C*.

use crate::color::{Rgb, response};
use crate::config::SynthConfig;
use crate::error::Result;
use crate::render::{PixelSample, Scene, sample_pixel};
use crate::sensor::{Exposure, NoiseModel, add_bloom, converged_exposure, gaussian_blur, next_exposure, vignetting};
use crate::world::World;
use allday_base::Intrinsics;
use allday_base::SeededRng;
use nalgebra::{Isometry3, Point3};
use rayon::prelude::*;

/// A row-major image of `T` per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Plane<T> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Pixels, row by row.
    pub data: Vec<T>,
}

impl<T: Copy> Plane<T> {
    /// The pixel at column `x`, row `y`; panics outside the plane, as slice indexing does
    /// (use [`Plane::get`] for a checked read).
    pub fn at(&self, x: usize, y: usize) -> T {
        self.data[y * self.width + x]
    }

    /// The pixel at column `x`, row `y`, or `None` outside the plane.
    pub fn get(&self, x: usize, y: usize) -> Option<T> {
        (x < self.width && y < self.height).then(|| self.data.get(y * self.width + x).copied()).flatten()
    }
}

/// Bits of [`Frame::status`]: why a pixel's lighting change is undefined.
pub mod status {
    /// The ray hit no surface.
    pub const SKY: u8 = 1;
    /// The surface belongs to a moving car.
    pub const MOVING: u8 = 2;
    /// The surface emits light.
    pub const EMISSIVE: u8 = 4;
    /// The point leaves the next frame (or goes behind the camera).
    pub const LEAVES_IMAGE: u8 = 8;
    /// The point is hidden in the next frame.
    pub const OCCLUDED: u8 = 16;
    /// Saturated or too dark for a ratio.
    pub const OUT_OF_RANGE: u8 = 32;
    /// Within a pixel of an occlusion boundary or a crease, where the image mixes surfaces.
    pub const MIXED: u8 = 64;
}

/// One rendered frame with all its ground truth.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Frame number.
    pub index: usize,
    /// Timestamp, microseconds (the middle of the exposure).
    pub timestamp_us: u64,
    /// World-from-camera pose (camera axes x right, y down, z forward; world z up).
    pub world_from_camera: Isometry3<f64>,
    /// Ego speed, m/s.
    pub speed: f64,
    /// The exposure used.
    pub exposure: Exposure,
    /// The camera image with sensor noise, values in [0, 1].
    pub rgb: Plane<[f32; 3]>,
    /// The same image without noise.
    pub clean: Plane<[f32; 3]>,
    /// Clean linear signal e V(u) B (+ bloom) before the response curve (1 = saturation).
    pub signal: Plane<[f32; 3]>,
    /// z-depth in metres; 0 where there is no surface (sky).
    pub depth: Plane<f32>,
    /// World-space unit normal (zero for the sky).
    pub normal: Plane<[f32; 3]>,
    /// Diffuse albedo.
    pub albedo: Plane<[f32; 3]>,
    /// Object id: 0 sky, 1 ground, static primitives from 2, moving cars from `MOVING_ID_BASE`.
    pub object_id: Plane<u32>,
    /// True on moving objects.
    pub moving: Plane<bool>,
    /// Forward optical flow to the next frame, pixels (NaN where the point goes behind the camera).
    pub flow: Plane<[f32; 2]>,
    /// C*_img: clean value here over the clean value of the same surface point in the next frame (NaN where undefined).
    pub lighting_image: Plane<[f32; 3]>,
    /// C*_lin: linear radiance ratio B_t / B_t+1 times e_t / e_t+1 (NaN where undefined).
    pub lighting_linear: Plane<[f32; 3]>,
    /// Single-channel C*_img: the ratio of channel sums (the scalar C* of the paper's supplementary).
    pub lighting_image_scalar: Plane<f32>,
    /// Single-channel C*_lin: the ratio of channel sums of e B.
    pub lighting_linear_scalar: Plane<f32>,
    /// Bits of [`status`]; 0 where C* is defined.
    pub status: Plane<u8>,
}

/// A frame rendered up to the sensor; its ground truth waits for the next frame.
struct Rendered<'a> {
    index: usize,
    scene: Scene<'a>,
    samples: Vec<PixelSample>,
    radiance: Vec<Rgb>,
    exposure: Exposure,
    signal: Vec<Rgb>,
    clean: Vec<[f32; 3]>,
    noisy: Vec<[f32; 3]>,
}

/// A seeded synthetic sequence. Build it, then iterate [`Sequence::frames`].
pub struct Sequence {
    world: World,
}

impl Sequence {
    /// Validates the configuration and builds the street, drive and traffic.
    pub fn new(config: &SynthConfig) -> Result<Sequence> {
        Ok(Sequence { world: World::new(config)? })
    }

    /// The configuration.
    pub fn config(&self) -> &SynthConfig {
        &self.world.config
    }

    /// The camera intrinsics at the configured resolution.
    pub fn intrinsics(&self) -> Intrinsics {
        self.world.intrinsics
    }

    /// The static world (street, drive, traffic).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// World-from-camera pose of every frame (cheap: no rendering).
    pub fn camera_poses(&self) -> Vec<Isometry3<f64>> {
        (0..self.world.config.frames)
            .map(|i| self.world.trajectory.pose(&self.world.street.route, self.world.frame_time(i)))
            .collect()
    }

    /// Timestamps of every frame, microseconds.
    pub fn timestamps_us(&self) -> Vec<u64> {
        (0..self.world.config.frames).map(|i| self.world.timestamp_us(i)).collect()
    }

    /// The frames in order, rendered lazily.
    pub fn frames(&self) -> Frames<'_> {
        Frames { world: &self.world, next: 0, pending: None }
    }
}

/// Iterator over the frames of a [`Sequence`].
pub struct Frames<'a> {
    world: &'a World,
    next: usize,
    pending: Option<Rendered<'a>>,
}

impl Iterator for Frames<'_> {
    type Item = Frame;

    fn next(&mut self) -> Option<Frame> {
        if self.next >= self.world.config.frames {
            return None;
        }
        let current = match self.pending.take() {
            Some(r) => r,
            None => render(self.world, self.next, None),
        };
        let following = render(self.world, self.next + 1, Some(&current));
        let frame = ground_truth(self.world, &current, &following);
        self.pending = Some(following);
        self.next += 1;
        Some(frame)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = self.world.config.frames - self.next;
        (left, Some(left))
    }
}

fn render_radiance(scene: &Scene, k: &Intrinsics) -> Vec<PixelSample> {
    let w = k.width;
    let mut out =
        vec![PixelSample { hit: None, surface: Default::default(), radiance: Rgb::BLACK }; k.width * k.height];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, px) in row.iter_mut().enumerate() {
            *px = sample_pixel(scene, k, x, y);
        }
    });
    out
}

fn render<'a>(world: &'a World, index: usize, previous: Option<&Rendered>) -> Rendered<'a> {
    let config = &world.config;
    let k = &world.intrinsics;
    let time = world.frame_time(index);
    let scene = Scene::at(world, time);
    let samples = render_radiance(&scene, k);
    let centre: Vec<Rgb> = samples.iter().map(|s| s.radiance).collect();
    let value = match previous {
        None => converged_exposure(&config.exposure, &centre),
        Some(p) => next_exposure(&config.exposure, p.exposure.value, &p.radiance),
    };
    let exposure = Exposure::from_value(value);
    // Motion blur: an odd number of sub-frames centred on the timestamp, enough for the
    // camera to move about 2 cm between sub-frames.
    let speed = world.trajectory.speed(time);
    let mut subframes = 1usize;
    if config.motion_blur.enabled {
        let wanted = 1 + (speed * exposure.time / 0.02).floor() as usize;
        let cap = config.motion_blur.subframes;
        subframes = wanted.min(cap);
        if subframes.is_multiple_of(2) {
            subframes = if subframes < cap { subframes + 1 } else { subframes - 1 };
        }
    }
    let radiance = if subframes <= 1 {
        centre
    } else {
        let mut acc = vec![Rgb::BLACK; centre.len()];
        for j in 0..subframes {
            let offset = exposure.time * ((j as f64 + 0.5) / subframes as f64 - 0.5);
            let sub =
                if j == subframes / 2 { None } else { Some(render_radiance(&Scene::at(world, time + offset), k)) };
            for (i, a) in acc.iter_mut().enumerate() {
                *a += sub.as_ref().map_or(centre[i], |s| s[i].radiance);
            }
        }
        acc.into_iter().map(|a| a * (1.0 / subframes as f32)).collect()
    };
    let (w, h) = (k.width, k.height);
    let radiance = gaussian_blur(&radiance, w, h, config.optical_blur_px as f32);
    let mut signal: Vec<Rgb> = radiance
        .iter()
        .enumerate()
        .map(|(i, r)| *r * (exposure.value as f32 * vignetting(config.vignetting, w, h, i % w, i / w)))
        .collect();
    add_bloom(&mut signal, w, h, config.bloom as f32);
    let clean: Vec<[f32; 3]> = signal.iter().map(|s| s.0.map(response)).collect();
    let noisy = if config.noise.enabled {
        let model = NoiseModel::new(&config.noise, exposure.gain);
        let root = SeededRng::new(config.seed);
        let mut noisy = vec![[0f32; 3]; w * h];
        noisy.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            let mut rng = root.fork((1 << 40) | ((index as u64) << 16) | y as u64);
            for (x, px) in row.iter_mut().enumerate() {
                *px = signal[y * w + x].0.map(|s| response(model.sample(s, &mut rng)));
            }
        });
        noisy
    } else {
        clean.clone()
    };
    Rendered { index, scene, samples, radiance, exposure, signal, clean, noisy }
}

/// Bilinear sample of an RGB plane at (x, y) inside `[0, W-1] x [0, H-1]`.
fn bilinear(data: &[[f32; 3]], w: usize, h: usize, x: f64, y: f64) -> [f32; 3] {
    let x0 = (x.floor() as usize).min(w - 1);
    let y0 = (y.floor() as usize).min(h - 1);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    std::array::from_fn(|c| {
        let top = data[y0 * w + x0][c] * (1.0 - fx) + data[y0 * w + x1][c] * fx;
        let bottom = data[y1 * w + x0][c] * (1.0 - fx) + data[y1 * w + x1][c] * fx;
        top * (1.0 - fy) + bottom * fy
    })
}

struct PixelTruth {
    depth: f32,
    normal: [f32; 3],
    albedo: [f32; 3],
    id: u32,
    flow: [f32; 2],
    c_img: [f32; 3],
    c_lin: [f32; 3],
    c_img_scalar: f32,
    c_lin_scalar: f32,
    status: u8,
}

fn pixel_truth(
    world: &World,
    cur: &Rendered,
    next: &Rendered,
    next_from_world: &Isometry3<f64>,
    x: usize,
    y: usize,
) -> PixelTruth {
    let k = &world.intrinsics;
    let (w, h) = (k.width, k.height);
    let i = y * w + x;
    let sample = &cur.samples[i];
    let project = |q: nalgebra::Vector3<f64>| -> Option<(f64, f64)> {
        (q.z > 1e-9).then(|| (k.fx * q.x / q.z + k.cx, k.fy * q.y / q.z + k.cy))
    };
    let nan3 = [f32::NAN; 3];
    let Some(hit) = sample.hit else {
        // The sky is at infinity: its flow is the rotation's.
        let dir = cur.scene.pixel_ray(k, x as f64, y as f64).dir;
        let flow = project(next_from_world.rotation * dir)
            .map_or([f32::NAN; 2], |(u, v)| [(u - x as f64) as f32, (v - y as f64) as f32]);
        return PixelTruth {
            depth: 0.0,
            normal: [0.0; 3],
            albedo: [0.0; 3],
            id: 0,
            flow,
            c_img: nan3,
            c_lin: nan3,
            c_img_scalar: f32::NAN,
            c_lin_scalar: f32::NAN,
            status: status::SKY,
        };
    };
    let mut st = 0u8;
    let point_next: Point3<f64> = match hit.kind {
        crate::render::HitKind::Car { car, .. } => {
            st |= status::MOVING;
            next.scene.cars[car].to_world(&cur.scene.cars[car].to_local(&hit.point))
        }
        _ => hit.point,
    };
    if sample.surface.is_emissive() {
        st |= status::EMISSIVE;
    }
    let projected = project((next_from_world * point_next).coords);
    let flow = projected.map_or([f32::NAN; 2], |(u, v)| [(u - x as f64) as f32, (v - y as f64) as f32]);
    let inside = projected.filter(|&(u, v)| u >= 0.0 && v >= 0.0 && u <= (w - 1) as f64 && v <= (h - 1) as f64);
    if inside.is_none() {
        st |= status::LEAVES_IMAGE;
    }
    let eye_next = Point3::from(next.scene.camera.translation.vector);
    if st == 0 {
        // Visible in the next frame unless something lies between its camera and the point
        // (the target is nudged off the surface so the surface itself does not count).
        let target = point_next + hit.normal * (1e-3 + 1e-4 * (point_next - eye_next).norm());
        let ray = crate::shapes::Ray { origin: eye_next, dir: target - eye_next };
        if next.scene.blocked(&ray, 1e-9, 1.0) {
            st |= status::OCCLUDED;
        }
    }
    let (mut c_img, mut c_lin) = (nan3, nan3);
    let (mut c_img_scalar, mut c_lin_scalar) = (f32::NAN, f32::NAN);
    if st == 0
        && let Some((u, v)) = inside
    {
        let b_next = next.scene.reflected(&hit.point, &hit.normal, &sample.surface, &eye_next);
        let ratio_e = (cur.exposure.value / next.exposure.value) as f32;
        let here = cur.clean[i];
        let there = bilinear(&next.clean, w, h, u, v);
        let mut ok = true;
        for c in 0..3 {
            let (bt, bn) = (sample.radiance.0[c], b_next.0[c]);
            ok &= bn > 1e-12 && bt > 1e-12 && there[c] > 1e-3 && here[c] > 1e-3 && here[c] < 0.995 && there[c] < 0.995;
            c_lin[c] = ratio_e * bt / bn;
            c_img[c] = here[c] / there[c];
        }
        if ok {
            let sum = |v: [f32; 3]| v[0] + v[1] + v[2];
            c_img_scalar = sum(here) / sum(there);
            c_lin_scalar = ratio_e * sum(sample.radiance.0) / sum(b_next.0);
        } else {
            st |= status::OUT_OF_RANGE;
            (c_img, c_lin) = (nan3, nan3);
        }
    }
    PixelTruth {
        depth: hit.t as f32,
        normal: [hit.normal.x as f32, hit.normal.y as f32, hit.normal.z as f32],
        albedo: sample.surface.albedo.0,
        id: hit.object_id(&world.street),
        flow,
        c_img,
        c_lin,
        c_img_scalar,
        c_lin_scalar,
        status: st,
    }
}

/// Flags pixels within one pixel of a change of object or face: the lens blur and any
/// interpolation mix two surfaces there, so neither C* nor photometric consistency holds.
fn mark_mixed(truth: &mut [PixelTruth], w: usize, h: usize) {
    let same_surface = |a: &PixelTruth, b: &PixelTruth| {
        a.id == b.id && a.normal.iter().zip(&b.normal).map(|(x, y)| x * y).sum::<f32>() > 0.999
    };
    let edge: Vec<bool> = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let right = x + 1 < w && !same_surface(&truth[i], &truth[i + 1]);
            let down = y + 1 < h && !same_surface(&truth[i], &truth[i + w]);
            right || down
        })
        .collect();
    for (i, t) in truth.iter_mut().enumerate() {
        let (x, y) = (i % w, i / w);
        let near = (y.saturating_sub(1)..(y + 2).min(h))
            .any(|yy| (x.saturating_sub(1)..(x + 2).min(w)).any(|xx| edge[yy * w + xx]));
        if near && t.status & status::SKY == 0 {
            t.status |= status::MIXED;
            t.c_img = [f32::NAN; 3];
            t.c_lin = [f32::NAN; 3];
            t.c_img_scalar = f32::NAN;
            t.c_lin_scalar = f32::NAN;
        }
    }
}

fn plane<T>(k: &Intrinsics, data: Vec<T>) -> Plane<T> {
    Plane { width: k.width, height: k.height, data }
}

fn ground_truth(world: &World, cur: &Rendered, next: &Rendered) -> Frame {
    let k = &world.intrinsics;
    let (w, h) = (k.width, k.height);
    let mut truth: Vec<PixelTruth> = {
        let next_from_world = next.scene.camera.inverse();
        (0..w * h).into_par_iter().map(|i| pixel_truth(world, cur, next, &next_from_world, i % w, i / w)).collect()
    };
    mark_mixed(&mut truth, w, h);
    Frame {
        index: cur.index,
        timestamp_us: world.timestamp_us(cur.index),
        world_from_camera: cur.scene.camera,
        speed: world.trajectory.speed(cur.scene.time),
        exposure: cur.exposure,
        rgb: plane(k, cur.noisy.clone()),
        clean: plane(k, cur.clean.clone()),
        signal: plane(k, cur.signal.iter().map(|s| s.0).collect()),
        depth: plane(k, truth.iter().map(|t| t.depth).collect()),
        normal: plane(k, truth.iter().map(|t| t.normal).collect()),
        albedo: plane(k, truth.iter().map(|t| t.albedo).collect()),
        object_id: plane(k, truth.iter().map(|t| t.id).collect()),
        moving: plane(k, truth.iter().map(|t| t.status & status::MOVING != 0).collect()),
        flow: plane(k, truth.iter().map(|t| t.flow).collect()),
        lighting_image: plane(k, truth.iter().map(|t| t.c_img).collect()),
        lighting_linear: plane(k, truth.iter().map(|t| t.c_lin).collect()),
        lighting_image_scalar: plane(k, truth.iter().map(|t| t.c_img_scalar).collect()),
        lighting_linear_scalar: plane(k, truth.iter().map(|t| t.c_lin_scalar).collect()),
        status: plane(k, truth.iter().map(|t| t.status).collect()),
    }
}
