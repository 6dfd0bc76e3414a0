//! Geometric invariants (proptest) and gradient checks of the geometry crate.

use allday_geometry::IntrinsicsTensors;
use allday_geometry::{
    Intrinsics, Padding, backproject, bilinear_sample, bilinear_sample_composed, in_bounds_mask, pixel_grid, project,
    se3, transformation_from_parameters, warp_coords, warp_coords_composed,
};
use allday_ops::RandomTensors;
use allday_ops::SeededRng;
use allday_testkit::{assert_close, check_gradient, values};
use candle_core::{DType, Device, Tensor, Var};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;

const DEV: Device = Device::Cpu;

fn camera() -> impl Strategy<Value = Intrinsics> {
    (20.0..400.0f64, 20.0..400.0f64, 3usize..16, 3usize..12, -0.3..0.3f64, -0.3..0.3f64).prop_map(
        |(fx, fy, w, h, ox, oy)| {
            let (cx, cy) = ((w as f64 - 1.0) * (0.5 + ox), (h as f64 - 1.0) * (0.5 + oy));
            Intrinsics::new(fx, fy, cx, cy, w, h).unwrap()
        },
    )
}

fn vec3(scale: f64) -> impl Strategy<Value = Vector3<f64>> {
    (-scale..scale, -scale..scale, -scale..scale).prop_map(|(a, b, c)| Vector3::new(a, b, c))
}

fn depth(b: usize, h: usize, w: usize, seed: u64) -> Tensor {
    SeededRng::new(seed).uniform((b, 1, h, w), 1.0, 20.0, DType::F32, &DEV).unwrap()
}

fn pose_tensor(aa: &Vector3<f64>, t: &Vector3<f64>, invert: bool) -> Tensor {
    let aa = Tensor::new(&[[aa.x as f32, aa.y as f32, aa.z as f32]], &DEV).unwrap();
    let t = Tensor::new(&[[t.x as f32, t.y as f32, t.z as f32]], &DEV).unwrap();
    transformation_from_parameters(&aa, &t, invert).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// The fused warp equals backproject + project: the coordinates and the gradients of
    /// the depth, the pose parameters, K and K^-1 (a random upstream gradient). In f64 all
    /// of them to 1e-6; in f32 the per-pixel ones (coordinates, depth gradient) to 1e-4 —
    /// the matrix gradients are sums over the image with heavy cancellation (coordinates
    /// of up to 400 px per unit), where the composed path's own f32 reduction is off by
    /// ~3e-4 relative (the f64 comparison and the finite differences below pin them).
    #[test]
    fn warp_fused_equals_composed(cam in camera(), aa in vec3(0.2), t in vec3(0.5), b in 1usize..3, seed in 0u64..1000) {
        let (h, w) = (cam.height, cam.width);
        for dtype in [DType::F64, DType::F32] {
            let var = |t: Tensor| Var::from_tensor(&t.to_dtype(dtype).unwrap()).unwrap();
            let d = var(depth(b, h, w, seed).affine(1.0, 5.0).unwrap());
            let (k, inv_k) = (var(cam.to_tensor(b, &DEV).unwrap()), var(cam.inverse_to_tensor(b, &DEV).unwrap()));
            let row = |v: &Vector3<f64>| Tensor::new(&[[v.x, v.y, v.z]], &DEV).unwrap().repeat((b, 1)).unwrap();
            let (aa_v, t_v) = (var(row(&aa)), var(row(&t)));
            let up = SeededRng::new(seed + 1).uniform((b, h, w, 2), -1.0, 1.0, dtype, &DEV).unwrap();
            let run = |fused: bool| {
                let pose = transformation_from_parameters(aa_v.as_tensor(), t_v.as_tensor(), false).unwrap();
                let f = if fused { warp_coords } else { warp_coords_composed };
                let uv = f(d.as_tensor(), inv_k.as_tensor(), k.as_tensor(), &pose).unwrap();
                let g = (&uv * &up).unwrap().sum_all().unwrap().backward().unwrap();
                let grads: Vec<Tensor> = [&d, &aa_v, &t_v, &k, &inv_k].iter().map(|v| g.get(v.as_tensor()).unwrap().clone()).collect();
                (uv, grads)
            };
            let ((uf, gf), (uc, gc)) = (run(true), run(false));
            let (tol, checked) = if dtype == DType::F64 { (1e-6, 5) } else { (1e-4, 1) };
            assert_close(&uf, &uc, tol, "coords").map_err(TestCaseError::fail)?;
            for ((a, c), what) in gf.iter().zip(&gc).zip(["depth", "axisangle", "translation", "k", "inv_k"]).take(checked) {
                assert_close(a, c, tol, &format!("{what} {dtype:?}")).map_err(TestCaseError::fail)?;
            }
        }
    }

    /// Back-projecting then projecting with the identity pose returns the pixel grid.
    #[test]
    fn backproject_project_identity_is_grid(cam in camera(), seed in 0u64..1000) {
        let (h, w) = (cam.height, cam.width);
        let pts = backproject(&depth(2, h, w, seed), &cam.inverse_to_tensor(2, &DEV).unwrap()).unwrap();
        let eye = Tensor::eye(4, DType::F32, &DEV).unwrap().unsqueeze(0).unwrap().repeat((2, 1, 1)).unwrap();
        let pix = project(&pts, &cam.to_tensor(2, &DEV).unwrap(), &eye).unwrap();
        let grid = pixel_grid(h, w, DType::F32, &DEV).unwrap().repeat((2, 1, 1, 1)).unwrap();
        assert_close(&pix, &grid, 1e-4, "grid").map_err(TestCaseError::fail)?;
    }

    /// Projecting with T, back-projecting at the new depth and projecting with T^-1
    /// returns the start.
    #[test]
    fn project_with_t_then_inverse_returns(cam in camera(), aa in vec3(0.2), t in vec3(0.5), seed in 0u64..1000) {
        let (h, w) = (cam.height, cam.width);
        let (k, inv_k) = (cam.to_tensor(1, &DEV).unwrap(), cam.inverse_to_tensor(1, &DEV).unwrap());
        let d = depth(1, h, w, seed).affine(1.0, 5.0).unwrap(); // >= 6 m: stays in front after |t| <= 0.9 m
        let pts = backproject(&d, &inv_k).unwrap();
        let (tf, ti) = (pose_tensor(&aa, &t, false), pose_tensor(&aa, &t, true));
        let pix = project(&pts, &k, &tf).unwrap();
        // z of T p, per pixel.
        let flat = pts.reshape((1, 3, h * w)).unwrap();
        let moved = tf.narrow(1, 0, 3).unwrap().narrow(2, 0, 3).unwrap().matmul(&flat).unwrap()
            .broadcast_add(&tf.narrow(1, 0, 3).unwrap().narrow(2, 3, 1).unwrap()).unwrap();
        let z = moved.narrow(1, 2, 1).unwrap().reshape((1, 1, h, w)).unwrap();
        let pix_h = Tensor::cat(&[pix.permute((0, 3, 1, 2)).unwrap(), Tensor::ones((1, 1, h, w), DType::F32, &DEV).unwrap()], 1).unwrap();
        let pts2 = inv_k.matmul(&pix_h.reshape((1, 3, h * w)).unwrap()).unwrap().reshape((1, 3, h, w)).unwrap()
            .broadcast_mul(&z).unwrap();
        let back = project(&pts2, &k, &ti).unwrap();
        let grid = pixel_grid(h, w, DType::F32, &DEV).unwrap();
        assert_close(&back, &grid, 1e-3, "round trip").map_err(TestCaseError::fail)?;
    }

    /// `invert = true` gives the matrix inverse of `invert = false`, and both equal the
    /// host-side parametrisation.
    #[test]
    fn inverted_parameters_are_the_matrix_inverse(aa in vec3(3.0), t in vec3(5.0)) {
        let (tf, ti) = (pose_tensor(&aa, &t, false), pose_tensor(&aa, &t, true));
        let prod = tf.matmul(&ti).unwrap();
        let eye = Tensor::eye(4, DType::F32, &DEV).unwrap().unsqueeze(0).unwrap();
        assert_close(&prod, &eye, 1e-5, "T T^-1").map_err(TestCaseError::fail)?;
        let host = se3::to_tensor(&[se3::from_parameters(&aa, &t, false)], &DEV).unwrap();
        assert_close(&tf, &host, 1e-5, "host").map_err(TestCaseError::fail)?;
        let host_inv = se3::to_tensor(&[se3::from_parameters(&aa, &t, true)], &DEV).unwrap();
        assert_close(&ti, &host_inv, 1e-5, "host inverse").map_err(TestCaseError::fail)?;
    }

    /// Axis-angle exp / log round trips, for SO(3) and SE(3), near zero too.
    #[test]
    fn exp_log_round_trip(w in vec3(1.8), u in vec3(10.0), tiny in 0.0..1e-5f64) {
        for omega in [w, w * tiny] {
            let back = se3::so3_log(&se3::so3_exp(&omega));
            prop_assert!((back - omega).norm() < 1e-9, "so3 {omega:?} -> {back:?}");
            let pose = se3::exp(&omega, &u);
            let (o2, u2) = se3::log(&pose);
            prop_assert!((o2 - omega).norm() < 1e-9 && (u2 - u).norm() < 1e-8, "se3 {omega:?} {u:?} -> {o2:?} {u2:?}");
            let again = se3::exp(&o2, &u2);
            prop_assert!((again.to_homogeneous() - pose.to_homogeneous()).norm() < 1e-9);
        }
    }

    /// Interpolation hits its endpoints, and composing with the relative pose gives b.
    #[test]
    fn interpolation_and_relative(w1 in vec3(1.0), t1 in vec3(5.0), w2 in vec3(1.0), t2 in vec3(5.0)) {
        let a = Isometry3::from_parts(Translation3::from(t1), UnitQuaternion::from_scaled_axis(w1));
        let b = Isometry3::from_parts(Translation3::from(t2), UnitQuaternion::from_scaled_axis(w2));
        prop_assert!((se3::interpolate(&a, &b, 0.0).to_homogeneous() - a.to_homogeneous()).norm() < 1e-9);
        prop_assert!((se3::interpolate(&a, &b, 1.0).to_homogeneous() - b.to_homogeneous()).norm() < 1e-9);
        let mid = se3::interpolate(&a, &b, 0.5);
        prop_assert!((mid.translation.vector - (t1 + t2) / 2.0).norm() < 1e-9);
        prop_assert!((mid.rotation.angle_to(&a.rotation) - mid.rotation.angle_to(&b.rotation)).abs() < 1e-9);
        let a_from_b = se3::relative(&a, &b);
        prop_assert!(((a * a_from_b).to_homogeneous() - b.to_homogeneous()).norm() < 1e-9);
    }

    /// Resizing moves pixels by x' = (x + 0.5) s - 0.5; cropping shifts them; flipping
    /// mirrors them; tensor round trips keep the values.
    #[test]
    fn intrinsics_conventions(cam in camera(), p in (-2.0..2.0f64, -2.0..2.0f64, 1.0..30.0f64), nw in 2usize..50, nh in 2usize..50) {
        let pt = Point3::new(p.0, p.1, p.2);
        let uv = cam.project(&pt).unwrap();
        let r = cam.resized(nw, nh).unwrap();
        let uv_r = r.project(&pt).unwrap();
        let (sx, sy) = (nw as f64 / cam.width as f64, nh as f64 / cam.height as f64);
        prop_assert!((uv_r.x - ((uv.x + 0.5) * sx - 0.5)).abs() < 1e-9 && (uv_r.y - ((uv.y + 0.5) * sy - 0.5)).abs() < 1e-9);
        let c = cam.cropped(1, 1, cam.width - 1, cam.height - 1).unwrap();
        let uv_c = c.project(&pt).unwrap();
        prop_assert!((uv_c.x - (uv.x - 1.0)).abs() < 1e-9 && (uv_c.y - (uv.y - 1.0)).abs() < 1e-9);
        let f = cam.flipped_horizontally();
        let uv_f = f.project(&Point3::new(-p.0, p.1, p.2)).unwrap();
        prop_assert!((uv_f.x - (cam.width as f64 - 1.0 - uv.x)).abs() < 1e-9);
        let q = cam.backproject(uv.x, uv.y, p.2);
        prop_assert!((q - pt).norm() < 1e-9);
        let k = cam.to_tensor(2, &DEV).unwrap();
        let back = Intrinsics::from_tensor(&k, cam.width, cam.height).unwrap();
        prop_assert!((back[1].fx - cam.fx).abs() < 1e-4 * cam.fx && (back[0].cy - cam.cy).abs() < 1e-4);
        let ki = Intrinsics::stack_inverse(&[cam], &DEV).unwrap().matmul(&k.narrow(0, 0, 1).unwrap()).unwrap();
        assert_close(&ki, &Tensor::eye(3, DType::F32, &DEV).unwrap().unsqueeze(0).unwrap(), 1e-5, "K^-1 K").map_err(TestCaseError::fail)?;
    }

    /// Sampling at integer coordinates equals indexing; a constant image samples to the
    /// constant everywhere in bounds.
    #[test]
    fn sampling_at_integers_is_indexing(b in 1usize..3, c in 1usize..4, h in 1usize..9, w in 1usize..9, seed in 0u64..1000, v in -3.0..3.0f64) {
        let mut rng = SeededRng::new(seed);
        let img = rng.uniform((b, c, h, w), -1.0, 1.0, DType::F32, &DEV).unwrap();
        let (ho, wo) = (5, 4);
        let xs: Vec<f32> = (0..b * ho * wo).map(|_| rng.below(w as u64).unwrap() as f32).collect();
        let ys: Vec<f32> = (0..b * ho * wo).map(|_| rng.below(h as u64).unwrap() as f32).collect();
        let coords: Vec<f32> = xs.iter().zip(&ys).flat_map(|(x, y)| [*x, *y]).collect();
        let coords = Tensor::from_vec(coords, (b, ho, wo, 2), &DEV).unwrap();
        for padding in [Padding::Border, Padding::Zeros] {
            let out = values(&bilinear_sample(&img, &coords, padding).unwrap()).unwrap();
            let src = values(&img).unwrap();
            for bi in 0..b { for ci in 0..c { for p in 0..ho * wo {
                let (x, y) = (xs[bi * ho * wo + p] as usize, ys[bi * ho * wo + p] as usize);
                prop_assert_eq!(out[(bi * c + ci) * ho * wo + p], src[((bi * c + ci) * h + y) * w + x]);
            }}}
        }
        let constant = (Tensor::ones((b, c, h, w), DType::F32, &DEV).unwrap() * v).unwrap();
        let inside = rng.uniform((b, ho, wo, 2), 0.0, 1.0, DType::F32, &DEV).unwrap()
            .broadcast_mul(&Tensor::new(&[(w - 1) as f32, (h - 1) as f32], &DEV).unwrap()).unwrap();
        let out = bilinear_sample(&constant, &inside, Padding::Zeros).unwrap();
        let expect = (Tensor::ones((b, c, ho, wo), DType::F32, &DEV).unwrap() * v).unwrap();
        assert_close(&out, &expect, 1e-6, "constant").map_err(TestCaseError::fail)?;
    }

    /// Fused and composed samplers agree (outputs and both gradients) on random shapes,
    /// and batch 2 equals two batch-1 calls.
    #[test]
    fn sampler_fused_equals_composed(b in 1usize..3, c in 1usize..4, h in 2usize..11, w in 2usize..11,
                                     ho in 1usize..7, wo in 1usize..7, seed in 0u64..1000, zeros in proptest::bool::ANY) {
        let padding = if zeros { Padding::Zeros } else { Padding::Border };
        let mut rng = SeededRng::new(seed);
        let img = Var::from_tensor(&rng.uniform((b, c, h, w), -1.0, 1.0, DType::F32, &DEV).unwrap()).unwrap();
        let coords = away_from_integers(&mut rng, b, ho, wo, h, w);
        let coords = Var::from_tensor(&coords).unwrap();
        let up = rng.uniform((b, c, ho, wo), -1.0, 1.0, DType::F32, &DEV).unwrap();
        let run = |composed: bool| {
            let out = if composed { bilinear_sample_composed(img.as_tensor(), coords.as_tensor(), padding) }
                      else { bilinear_sample(img.as_tensor(), coords.as_tensor(), padding) }.unwrap();
            let g = (&out * &up).unwrap().sum_all().unwrap().backward().unwrap();
            (out, g.get(img.as_tensor()).unwrap().clone(), g.get(coords.as_tensor()).unwrap().clone())
        };
        let (of, gif, gcf) = run(false);
        let (oc, gic, gcc) = run(true);
        assert_close(&of, &oc, 1e-5, "out").map_err(TestCaseError::fail)?;
        assert_close(&gif, &gic, 1e-5, "grad image").map_err(TestCaseError::fail)?;
        assert_close(&gcf, &gcc, 1e-4, "grad coords").map_err(TestCaseError::fail)?;
        if b == 2 {
            for i in 0..2 {
                let one = bilinear_sample(&img.as_tensor().narrow(0, i, 1).unwrap(), &coords.as_tensor().narrow(0, i, 1).unwrap(), padding).unwrap();
                assert_close(&one, &of.narrow(0, i, 1).unwrap(), 0.0, "batch item").map_err(TestCaseError::fail)?;
            }
        }
    }
}

/// Random coordinates spanning the image and 1.5 px beyond it, kept >= 0.05 px from
/// integers (where bilinear sampling has kinks), so gradients are well defined.
fn away_from_integers(rng: &mut SeededRng, b: usize, ho: usize, wo: usize, h: usize, w: usize) -> Tensor {
    let n = b * ho * wo;
    let mut v = Vec::with_capacity(2 * n);
    for _ in 0..n {
        for extent in [w, h] {
            let x = -1.5 + (extent as f64 + 2.0) * rng.next_f64();
            let (fl, fr) = (x.floor(), x - x.floor());
            v.push((fl + 0.05 + 0.9 * fr) as f32);
        }
    }
    Tensor::from_vec(v, (b, ho, wo, 2), &DEV).unwrap()
}

#[test]
fn sampler_gradients_match_finite_differences() {
    let mut rng = SeededRng::new(11);
    let (b, c, h, w, ho, wo) = (2, 2, 5, 6, 4, 3);
    let img = rng.uniform((b, c, h, w), -1.0, 1.0, DType::F64, &DEV).unwrap();
    let coords = away_from_integers(&mut rng, b, ho, wo, h, w).to_dtype(DType::F64).unwrap();
    let up = rng.uniform((b, c, ho, wo), -1.0, 1.0, DType::F64, &DEV).unwrap();
    for padding in [Padding::Border, Padding::Zeros] {
        let (crd, u) = (coords.clone(), up.clone());
        check_gradient(
            &img,
            |x| {
                bilinear_sample(x, &crd, padding)
                    .map_err(|e| candle_core::Error::Msg(e.to_string()))?
                    .mul(&u)?
                    .sum_all()
            },
            1e-6,
            1e-6,
            "image",
        )
        .unwrap();
        let (im, u) = (img.clone(), up.clone());
        check_gradient(
            &coords,
            |x| {
                bilinear_sample(&im, x, padding).map_err(|e| candle_core::Error::Msg(e.to_string()))?.mul(&u)?.sum_all()
            },
            1e-6,
            1e-6,
            "coords",
        )
        .unwrap();
    }
}

#[test]
fn pure_translation_shifts_by_f_t_over_d() {
    // fx = 100, depth 4 m, source 0.2 m to the left: target pixel x samples source x + 5.
    let cam = Intrinsics::new(100.0, 80.0, 7.5, 4.5, 16, 10).unwrap();
    let d = Tensor::full(4f32, (1, 1, 10, 16), &DEV).unwrap();
    let pts = backproject(&d, &cam.inverse_to_tensor(1, &DEV).unwrap()).unwrap();
    let pix = project(
        &pts,
        &cam.to_tensor(1, &DEV).unwrap(),
        &pose_tensor(&Vector3::zeros(), &Vector3::new(0.2, 0.0, 0.0), false),
    )
    .unwrap();
    let shift = (pix - pixel_grid(10, 16, DType::F32, &DEV).unwrap()).unwrap();
    let v = values(&shift).unwrap();
    assert!(v.chunks(2).all(|s| (s[0] - 5.0).abs() < 1e-4 && s[1].abs() < 1e-4), "{:?}", &v[..4]);
}

#[test]
fn mask_is_the_bilinear_support_in_bounds() {
    let coords = Tensor::new(
        &[[[[-0.0005f32, 0.0], [-0.01, 0.0], [3.0005, 1.0], [3.01, 0.0], [0.0, 1.01], [1.5, 0.5], [-0.5, 0.0]]]],
        &DEV,
    )
    .unwrap();
    let m = in_bounds_mask(&coords, 4, 2).unwrap();
    assert_eq!(m.dims(), &[1, 1, 1, 7]);
    assert_eq!(values(&m).unwrap(), [1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0]);
}

proptest! {
    /// Where M_t is 1, zero padding never darkens the sample by more than the tolerance: a
    /// white image stays white.
    #[test]
    fn masked_in_samples_see_no_padding(xs in proptest::collection::vec((-1.5f32..5.5, -1.5f32..3.5), 16)) {
        let flat: Vec<f32> = xs.iter().flat_map(|&(x, y)| [x, y]).collect();
        let coords = Tensor::from_vec(flat, (1, 1, 16, 2), &DEV).unwrap();
        let white = Tensor::ones((1, 3, 3, 5), DType::F32, &DEV).unwrap();
        let sampled = values(&bilinear_sample(&white, &coords, Padding::Zeros).unwrap()).unwrap();
        let mask = values(&in_bounds_mask(&coords, 5, 3).unwrap()).unwrap();
        for (i, &m) in mask.iter().enumerate() {
            if m == 1.0 {
                for c in 0..3 {
                    let dark = 1.0 - sampled[c * 16 + i] as f64;
                    prop_assert!(dark <= allday_geometry::SUPPORT_TOLERANCE_PX + 1e-6, "{:?}: {}", xs[i], sampled[c * 16 + i]);
                }
            }
        }
    }
}

#[test]
fn bad_inputs_name_the_argument() {
    let img = Tensor::zeros((2, 3, 4, 5), DType::F32, &DEV).unwrap();
    let msg = |r: allday_geometry::Result<Tensor>| r.unwrap_err().to_string();
    let e = msg(bilinear_sample(&img, &Tensor::zeros((1, 2, 2, 2), DType::F32, &DEV).unwrap(), Padding::Border));
    assert!(e.contains("`coords`") && e.contains("batch"), "{e}");
    let e = msg(bilinear_sample(&img, &Tensor::zeros((2, 2, 2, 3), DType::F32, &DEV).unwrap(), Padding::Border));
    assert!(e.contains("`coords`"), "{e}");
    let e = msg(bilinear_sample(
        &img.to_dtype(DType::F16).unwrap(),
        &Tensor::zeros((2, 2, 2, 2), DType::F32, &DEV).unwrap(),
        Padding::Zeros,
    ));
    assert!(e.contains("`image`") && e.contains("dtype"), "{e}");
    let e = msg(bilinear_sample(&img, &Tensor::zeros((2, 2, 2, 2), DType::F64, &DEV).unwrap(), Padding::Zeros));
    assert!(e.contains("`coords`") && e.contains("dtype"), "{e}");
    let e = msg(bilinear_sample(
        &Tensor::zeros((2, 3, 0, 5), DType::F32, &DEV).unwrap(),
        &Tensor::zeros((2, 2, 2, 2), DType::F32, &DEV).unwrap(),
        Padding::Zeros,
    ));
    assert!(e.contains("`image`") && e.contains("empty"), "{e}");
    let kk = Tensor::zeros((2, 3, 3), DType::F32, &DEV).unwrap();
    let e = msg(backproject(&Tensor::zeros((2, 2, 4, 5), DType::F32, &DEV).unwrap(), &kk));
    assert!(e.contains("`depth`") && e.contains("[B,1,H,W]"), "{e}");
    let nan_depth = Tensor::new(&[[[[1f32, f32::NAN]]], [[[1f32, 2.0]]]], &DEV).unwrap();
    let e = msg(backproject(&nan_depth, &kk));
    assert!(e.contains("`depth`") && e.contains("non-finite"), "{e}");
    let e = msg(backproject(&Tensor::zeros((3, 1, 4, 5), DType::F32, &DEV).unwrap(), &kk));
    assert!(e.contains("`inv_k`"), "{e}");
    let pts = Tensor::zeros((2, 3, 4, 5), DType::F32, &DEV).unwrap();
    let e = msg(project(&pts, &kk, &Tensor::zeros((2, 3, 4), DType::F32, &DEV).unwrap()));
    assert!(e.contains("`t`") && e.contains("[2,4,4]"), "{e}");
    let e = msg(transformation_from_parameters(
        &Tensor::zeros((2, 4), DType::F32, &DEV).unwrap(),
        &Tensor::zeros((2, 3), DType::F32, &DEV).unwrap(),
        false,
    ));
    assert!(e.contains("`axisangle`"), "{e}");
    let e = msg(transformation_from_parameters(
        &Tensor::zeros((2, 3), DType::F32, &DEV).unwrap(),
        &Tensor::zeros((3, 3), DType::F32, &DEV).unwrap(),
        false,
    ));
    assert!(e.contains("`translation`"), "{e}");
    assert!(Intrinsics::new(-1.0, 1.0, 0.0, 0.0, 4, 4).unwrap_err().to_string().contains("fx"));
    assert!(Intrinsics::new(1.0, 1.0, f64::NAN, 0.0, 4, 4).unwrap_err().to_string().contains("cx"));
    let cam = Intrinsics::new(1.0, 1.0, 0.0, 0.0, 4, 4).unwrap();
    assert!(cam.cropped(2, 0, 3, 4).unwrap_err().to_string().contains("`crop`"));
    assert!(
        se3::from_tensor(&Tensor::zeros((1, 4, 4), DType::F32, &DEV).unwrap()).unwrap_err().to_string().contains("`t`")
    );
}

/// The fused warp's gradients w.r.t. the depth, K^-1 and the 3x4 projection equal central
/// finite differences in f64 (K and the pose reach the kernel through that projection).
#[test]
fn warp_gradients_match_finite_differences() {
    let mut rng = SeededRng::new(12);
    let (b, h, w) = (2, 4, 5);
    let cam = Intrinsics::new(30.0, 28.0, 2.1, 1.4, w, h).unwrap();
    let d = rng.uniform((b, 1, h, w), 4.0, 9.0, DType::F64, &DEV).unwrap();
    let k = cam.to_tensor(b, &DEV).unwrap().to_dtype(DType::F64).unwrap();
    let inv_k = cam.inverse_to_tensor(b, &DEV).unwrap().to_dtype(DType::F64).unwrap();
    let aa = rng.uniform((b, 3), -0.2, 0.2, DType::F64, &DEV).unwrap();
    let tr = rng.uniform((b, 3), -0.5, 0.5, DType::F64, &DEV).unwrap();
    let pose = transformation_from_parameters(&aa, &tr, false).unwrap();
    let up = rng.uniform((b, h, w, 2), -1.0, 1.0, DType::F64, &DEV).unwrap();
    let e = |e: allday_geometry::GeometryError| candle_core::Error::Msg(e.to_string());
    let loss = |d: &Tensor, inv_k: &Tensor, k: &Tensor, pose: &Tensor| {
        warp_coords(d, inv_k, k, pose).map_err(e)?.mul(&up)?.sum_all()
    };
    check_gradient(&d, |x| loss(x, &inv_k, &k, &pose), 1e-6, 1e-6, "depth").unwrap();
    check_gradient(&inv_k, |x| loss(&d, x, &k, &pose), 1e-6, 1e-6, "inv_k").unwrap();
    check_gradient(&k, |x| loss(&d, &inv_k, x, &pose), 1e-6, 1e-6, "k").unwrap();
    check_gradient(&pose, |x| loss(&d, &inv_k, &k, x), 1e-6, 1e-6, "pose").unwrap();
}

/// Files written by numpy itself: float64 (its default) and float32 read, int32 refused.
#[test]
fn numpy_written_npy_files_read() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/npy");
    let expected = [0.5f32, -1.25, 3.0, 1e-3, 80.0, 2f32.powi(-20)];
    for name in ["f64.npy", "f32.npy"] {
        let (shape, data) = allday_geometry::npy::read_npy(&dir.join(name)).unwrap();
        assert_eq!(shape, vec![2, 3], "{name}");
        assert_eq!(data, expected, "{name}");
    }
    let err = allday_geometry::npy::read_npy(&dir.join("i32.npy")).unwrap_err().to_string();
    assert!(err.contains("i32.npy") && err.contains("<i4"), "{err}");
}
