//! Property tests of the geometric conventions.

use allday_base::Intrinsics;
use allday_robotcar::lidar::{PixelRule, SparseDepth};
use allday_robotcar::poses::PoseSamples;
use allday_robotcar::transform::{
    matrix_from_xyzrpy, rotation_from_quaternion, rotation_from_rpy, rpy_from_rotation, sdk_quaternion_from_rotation,
};
use nalgebra::{Matrix3, Point3};
use proptest::prelude::*;
use std::f64::consts::{FRAC_PI_2, PI};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Euler -> matrix -> Euler returns the angles (pitch away from the +/-90 degree singularity),
    /// and matrix -> SDK quaternion -> matrix returns the matrix.
    #[test]
    fn euler_matrix_quaternion_round_trips(roll in -PI + 1e-3..PI - 1e-3, pitch in -FRAC_PI_2 + 1e-2..FRAC_PI_2 - 1e-2, yaw in -PI + 1e-3..PI - 1e-3) {
        let r = rotation_from_rpy(roll, pitch, yaw);
        prop_assert!((r.transpose() * r - Matrix3::identity()).abs().max() < 1e-12);
        let [r2, p2, y2] = rpy_from_rotation(&r).unwrap();
        prop_assert!((r2 - roll).abs() < 1e-9 && (p2 - pitch).abs() < 1e-9 && (y2 - yaw).abs() < 1e-9, "{roll} {pitch} {yaw} -> {r2} {p2} {y2}");
        let q = sdk_quaternion_from_rotation(&r);
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        prop_assert!((norm - 1.0).abs() < 1e-9);
        prop_assert!((rotation_from_quaternion(&q) - r).abs().max() < 1e-9);
    }

    /// Interpolating at a sample time returns that sample (relative to the origin), in both modes.
    #[test]
    fn interpolation_at_a_sample_returns_it(
        steps in prop::collection::vec((1i64..200_000, -2.0f64..2.0, -2.0f64..2.0, -0.5f64..0.5), 2..12),
        pick in 0usize..12,
        origin_pick in 0usize..12,
    ) {
        let mut t = 1_000_000i64;
        let mut samples = PoseSamples { timestamps: Vec::new(), poses: Vec::new() };
        for (dt, x, y, yaw) in &steps {
            t += dt;
            samples.timestamps.push(t);
            samples.poses.push(matrix_from_xyzrpy(&[5.7e6 + x, 6.2e5 + y, -60.0, 0.01, -0.02, *yaw]));
        }
        let (i, o) = (pick % steps.len(), origin_pick % steps.len());
        let (ti, to) = (samples.timestamps[i], samples.timestamps[o]);
        let direct = {
            let p0 = samples.poses[o];
            let pi = samples.poses[i];
            allday_robotcar::transform::rigid_inverse(&p0) * pi
        };
        for got in [samples.relative_poses(&[ti], to).unwrap()[0], samples.sdk_interpolate(&[ti], to).unwrap()[0]] {
            prop_assert!((got - direct).abs().max() < 1e-6, "{got} vs {direct}");
        }
    }

    /// A point in front of the camera gets a pixel iff the pinhole projection lands in
    /// [-0.5, W - 0.5) x [-0.5, H - 0.5), and then exactly that pixel.
    #[test]
    fn projection_lands_inside_iff_the_pinhole_says_so(x in -30.0f64..30.0, y in -20.0f64..20.0, z in 0.05f64..60.0) {
        let k = Intrinsics::new(245.0, 240.0, 159.7, 96.3, 320, 192).unwrap();
        let d = SparseDepth::rasterise(&[[x, y, z]], &k, PixelRule::Corrected);
        let p = k.project(&Point3::new(x, y, z)).unwrap();
        let inside = p.x >= -0.5 && p.x < 319.5 && p.y >= -0.5 && p.y < 191.5;
        prop_assert_eq!(d.valid_pixels() == 1, inside);
        if inside {
            let (c, r) = ((p.x + 0.5).floor() as usize, (p.y + 0.5).floor() as usize);
            prop_assert!((d.data[r * 320 + c] as f64 - z).abs() < 1e-5 * z.max(1.0));
        }
    }
}
