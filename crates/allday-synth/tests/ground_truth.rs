//! The synthetic ground truth agrees with the rest of the workspace's geometry: warping
//! frame t+1 into frame t with the true depth and pose reproduces frame t by day, the
//! lighting change C* explains what it does not at night, and the true flow is the rigid
//! reprojection wherever nothing moves.

use allday_geometry::IntrinsicsTensors;
use allday_geometry::{Padding, backproject, project, reconstruct, se3};
use allday_synth::color::{inverse_response, response};
use allday_synth::config::{ExposureConfig, NoiseConfig, TrafficConfig};
use allday_synth::{Condition, Frame, Sequence, SynthConfig, status};
use candle_core::{Device, Tensor};

const W: usize = 160;
const H: usize = 96;

fn static_config(condition: Condition, exposure: f64) -> SynthConfig {
    SynthConfig {
        seed: 3,
        condition,
        width: W,
        height: H,
        frames: 8,
        exposure: ExposureConfig { auto: false, fixed: exposure, ..Default::default() },
        noise: NoiseConfig { enabled: false, ..Default::default() },
        vignetting: 0.0,
        traffic: TrafficConfig { oncoming_per_km: 0.0, ahead: 0, parked_fraction: 0.3 },
        ..Default::default()
    }
}

fn image_tensor(p: &allday_synth::Plane<[f32; 3]>) -> Tensor {
    let mut chw = vec![0f32; 3 * p.width * p.height];
    for (i, px) in p.data.iter().enumerate() {
        for c in 0..3 {
            chw[c * p.width * p.height + i] = px[c];
        }
    }
    Tensor::from_vec(chw, (1, 3, p.height, p.width), &Device::Cpu).unwrap()
}

fn to_chw(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

/// Frame t+1 warped into frame t with the true depth and relative pose, via the workspace's
/// `reconstruct` (back-projection, projection, `bilinear_sample`), as `[3][H*W]` plus the
/// pixels that count: valid truth (static, visible, in the image, not emissive) and in-bounds.
fn warp(seq: &Sequence, t: &Frame, next: &Frame) -> (Vec<f32>, Vec<bool>) {
    warp_with_depth(seq, t, next, &t.depth.data)
}

/// [`warp`] with `depth` (row-major, the frames' size) in place of the true depth.
fn warp_with_depth(seq: &Sequence, t: &Frame, next: &Frame, depth: &[f32]) -> (Vec<f32>, Vec<bool>) {
    let dev = Device::Cpu;
    let (w, h) = (t.depth.width, t.depth.height);
    let k = seq.intrinsics();
    let depth = Tensor::from_vec(depth.to_vec(), (1, 1, h, w), &dev).unwrap();
    let next_from_t = next.world_from_camera.inverse() * t.world_from_camera;
    let pose = se3::to_tensor(&[next_from_t], &dev).unwrap();
    let rec = reconstruct(
        &image_tensor(&next.clean),
        &depth,
        &k.to_tensor(1, &dev).unwrap(),
        &k.inverse_to_tensor(1, &dev).unwrap(),
        &pose,
        None,
        Padding::Border,
    )
    .unwrap();
    let mask = to_chw(&rec.mask);
    let valid = (0..w * h).map(|i| t.status.data[i] == 0 && mask[i] > 0.5).collect();
    (to_chw(&rec.image), valid)
}

fn mean_abs(a: impl Iterator<Item = f32>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in a {
        sum += v.abs() as f64;
        n += 1;
    }
    sum / n.max(1) as f64
}

fn frames(config: &SynthConfig, skip: usize) -> (Sequence, Frame, Frame) {
    let seq = Sequence::new(config).unwrap();
    let mut it = seq.frames().skip(skip);
    let (a, b) = (it.next().unwrap(), it.next().unwrap());
    (seq, a, b)
}

#[test]
fn warping_with_true_depth_and_pose_reproduces_the_day_frame() {
    let (seq, t, next) = frames(&static_config(Condition::Day, 0.5), 5);
    assert!(t.speed > 2.0, "the ego car should be moving (speed {})", t.speed);
    let (warped, valid) = warp(&seq, &t, &next);
    let count = valid.iter().filter(|v| **v).count();
    assert!(count > W * H * 2 / 5, "only {count} valid pixels");
    let mae = mean_abs((0..3).flat_map(|c| {
        let (w, t, valid) = (&warped, &t, &valid);
        (0..W * H).filter(move |&i| valid[i]).map(move |i| w[c * W * H + i] - t.clean.data[i][c])
    }));
    eprintln!("day: warp MAE {mae:.5} over {count} pixels");
    assert!(mae < 0.01, "day warp MAE {mae}");
}

/// Measured at seed 3, 160x96, frame 5 (fixed exposure, no noise): all valid pixels
/// 0.0153 raw, 0.0036 after C*_lin (0.0040 with the single-channel C*_lin); on the road ahead
/// (bottom 40 %, where the headlights fall) 0.0240 raw, 0.0030 after C*_lin. By day the same
/// warp leaves 0.0035. Scaling by C*_img gives ~1e-6: C*_img was computed by
/// this crate from its own flow and sampler, so this checks that `reconstruct` lands on the
/// same coordinates.
#[test]
fn at_night_the_lighting_change_explains_the_warp_error() {
    let (seq, t, next) = frames(&static_config(Condition::Night, 60.0), 5);
    let (warped, valid) = warp(&seq, &t, &next);
    let error = |rows: std::ops::Range<usize>, corrected: &dyn Fn(usize, usize, f32) -> f32| {
        let (warped, valid, t) = (&warped, &valid, &t);
        mean_abs(
            (rows.start * W..rows.end * W)
                .filter(|&i| valid[i])
                .flat_map(|i| (0..3).map(move |c| corrected(i, c, warped[c * W * H + i]) - t.clean.data[i][c])),
        )
    };
    let raw = |_: usize, _: usize, v: f32| v;
    let by_image = |i: usize, c: usize, v: f32| v * t.lighting_image.data[i][c];
    // From the independently shaded linear ratio, applied in the linear domain through the response.
    let by_linear = |i: usize, c: usize, v: f32| response(inverse_response(v) * t.lighting_linear.data[i][c]);
    // The single-channel C* the network's C stands for.
    let by_scalar = |i: usize, _: usize, v: f32| response(inverse_response(v) * t.lighting_linear_scalar.data[i]);
    let road = H * 3 / 5..H;
    let (all_raw, all_lin) = (error(0..H, &raw), error(0..H, &by_linear));
    let (road_raw, road_lin) = (error(road.clone(), &raw), error(road.clone(), &by_linear));
    let all_img = error(0..H, &by_image);
    let all_scalar = error(0..H, &by_scalar);
    eprintln!(
        "night: all {all_raw:.5} -> C*_lin {all_lin:.5}, scalar C*_lin {all_scalar:.5} (C*_img {all_img:.2e}); road {road_raw:.5} -> {road_lin:.5}"
    );
    assert!(all_raw > 0.01, "night warp error {all_raw} should be large: the headlights move with the camera");
    assert!(road_raw > all_raw, "the error should concentrate on the lit road ({road_raw} vs {all_raw})");
    assert!(all_lin < 0.35 * all_raw && road_lin < 0.35 * road_raw, "C*_lin leaves {all_lin} / {road_lin}");
    assert!(all_scalar < 0.5 * all_raw, "the scalar C*_lin leaves {all_scalar}");
    assert!(all_img < 1e-4, "reconstruct and the true flow disagree: {all_img}");
}

#[test]
fn true_flow_is_the_rigid_reprojection_except_on_moving_cars() {
    let mut config = static_config(Condition::Dusk, 4.0);
    config.traffic = TrafficConfig { oncoming_per_km: 60.0, ahead: 2, parked_fraction: 0.2 };
    config.frames = 24;
    let seq = Sequence::new(&config).unwrap();
    let dev = Device::Cpu;
    let k = seq.intrinsics();
    let mut checked_moving = false;
    let all: Vec<Frame> = seq.frames().collect();
    for pair in all.windows(2) {
        let (t, next) = (&pair[0], &pair[1]);
        let depth = Tensor::from_vec(t.depth.data.clone(), (1, 1, H, W), &dev).unwrap();
        let cloud = backproject(&depth, &k.inverse_to_tensor(1, &dev).unwrap()).unwrap();
        let pose = se3::to_tensor(&[next.world_from_camera.inverse() * t.world_from_camera], &dev).unwrap();
        let coords = to_chw(&project(&cloud, &k.to_tensor(1, &dev).unwrap(), &pose).unwrap());
        let (mut static_err, mut n_static) = (0f64, 0usize);
        let (mut moving_err, mut n_moving) = (0f64, 0usize);
        for i in 0..W * H {
            if t.depth.data[i] <= 0.0 || t.flow.data[i][0].is_nan() {
                continue;
            }
            let (x, y) = ((i % W) as f32, (i / W) as f32);
            // `project` returns [B,H,W,2] pixel coordinates.
            let rigid = [coords[2 * i] - x, coords[2 * i + 1] - y];
            let d = ((t.flow.data[i][0] - rigid[0]).powi(2) + (t.flow.data[i][1] - rigid[1]).powi(2)).sqrt() as f64;
            if t.moving.data[i] {
                moving_err += d;
                n_moving += 1;
            } else {
                static_err = static_err.max(d);
                n_static += 1;
            }
        }
        assert!(n_static > W * H / 2);
        assert!(static_err < 2e-2, "frame {}: static flow differs from rigid by {static_err} px", t.index);
        if n_moving > 30 {
            let mean = moving_err / n_moving as f64;
            assert!(mean > 0.3, "frame {}: moving cars' flow is rigid ({mean} px over {n_moving})", t.index);
            checked_moving = true;
        }
        assert!(t.moving.data.iter().zip(&t.status.data).all(|(m, s)| !m || s & status::MOVING != 0));
    }
    assert!(checked_moving, "no frame had a moving car in view");
}

/// Issue 22: at 128x64 the asphalt's grain is band-limited away, and a road placed at 100 m
/// warped almost as well as the true one (L1 on road pixels 0.0086 vs 0.0065, ratio 1.32),
/// so the photometric loss could not see the road. The coarse road wear must keep that
/// ratio at 1.5 or more (clean day frames of the quick-start's street, stride 1, road
/// pixels in the bottom quarter's central half).
#[test]
fn at_128x64_the_day_road_is_visible_to_the_photometric_loss() {
    let (w, h) = (128, 64);
    let config =
        SynthConfig { seed: 7, condition: Condition::Day, width: w, height: h, frames: 40, ..Default::default() };
    let seq = Sequence::new(&config).unwrap();
    let frames: Vec<Frame> = seq.frames().skip(10).take(25).collect();
    let road = |f: &Frame, i: usize| {
        let (x, y) = (i % w, i / w);
        y >= h * 3 / 4 && (w / 4..w * 3 / 4).contains(&x) && f.object_id.data[i] == allday_synth::street::GROUND_ID
    };
    let (mut truth, mut far, mut pairs) = (0.0, 0.0, 0);
    for pair in frames.windows(2).step_by(3) {
        let (t, next) = (&pair[0], &pair[1]);
        if t.speed < 2.0 {
            continue;
        }
        let l1 = |depth: &[f32]| {
            let (warped, valid) = warp_with_depth(&seq, t, next, depth);
            let n = w * h;
            mean_abs((0..n).filter(|&i| valid[i] && road(t, i)).flat_map(|i| {
                let warped = &warped;
                (0..3).map(move |c| warped[c * n + i] - t.clean.data[i][c])
            }))
        };
        let far_road: Vec<f32> =
            t.depth.data.iter().enumerate().map(|(i, &d)| if road(t, i) { 100.0 } else { d }).collect();
        truth += l1(&t.depth.data);
        far += l1(&far_road);
        pairs += 1;
    }
    assert!(pairs >= 4, "only {pairs} moving pairs");
    let ratio = far / truth;
    eprintln!(
        "road L1 at 128x64 over {pairs} pairs: true depth {:.4}, road at 100 m {:.4}, ratio {ratio:.2}",
        truth / pairs as f64,
        far / pairs as f64
    );
    assert!(ratio >= 1.5, "the road at 100 m warps nearly as well as the truth: ratio {ratio:.2}");
}
