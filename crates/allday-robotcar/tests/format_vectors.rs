//! The SDK test vectors of shared/robotcar/FORMAT.md (computed by running the unmodified
//! SDK), as unit tests of this crate's `SdkCompat` paths and of the corrected ones.

use allday_robotcar::calibration::{Camera, CameraModel, extrinsics};
use allday_robotcar::poses::{InsLog, PoseMode, PoseSamples, VisualOdometry};
use allday_robotcar::transform::{matrix_from_xyzrpy, sdk_quaternion_from_rotation, xyzrpy_from_matrix};
use nalgebra::{Matrix3, Matrix4, Vector4};
use std::path::Path;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

/// (tx, ty, yaw) of a planar pose.
fn planar(m: &Matrix4<f64>) -> [f64; 3] {
    [m[(0, 3)], m[(1, 3)], m[(1, 0)].atan2(m[(0, 0)])]
}

fn assert_planar(m: &Matrix4<f64>, expected: [f64; 3], tol: f64) {
    let got = planar(m);
    for k in 0..3 {
        assert!(close(got[k], expected[k], tol), "got {got:?}, expected {expected:?}");
    }
    assert!(m[(2, 3)].abs() < 1e-12 && close(m[(2, 2)], 1.0, 1e-12), "not planar:{m}");
}

#[test]
fn extrinsics_matrices_and_quaternions_match_the_sdk() {
    #[rustfmt::skip]
    let table: [(&str, [f64; 9], [f64; 4]); 10] = [
        ("ins", [0.9991876167,-0.0054994360,0.0399232121,0.0049959797,0.9999068778,0.0126994485,-0.0399893342,-0.0124896761,0.9991220452], [0.9997770426,-0.0062986855,0.0199825918,0.0026244391]),
        ("ldmrs", [0.9966143391,0.0314592602,0.0759616613,-0.0298076520,0.9992960477,-0.0227796613,-0.0766248192,0.0204382983,0.9968504968], [0.9990947007,0.0108142801,0.0381811855,-0.0153306068]),
        ("lms_front", [0.1132803527,0.0078185274,-0.9935323006,0.0040344851,0.9999571737,0.0083290905,0.9935548725,-0.0049519136,0.1132439576], [0.7460699505,-0.0044503213,-0.6658514968,-0.0012679918]),
        ("lms_rear", [0.0577676689,-0.0608003068,0.9964769035,-0.0218362970,-0.9979819073,-0.0596262432,0.9980912146,-0.0183148966,-0.0589787419], [0.0142040458,0.7271052740,-0.0284128746,0.6857906926]),
        ("mono_left", [0.3232103464,-0.9387734569,0.1193292450,0.9175054833,0.2799816583,-0.2824782455,0.2317730791,0.2007851282,0.9518227630], [0.7992206779,0.1511670641,-0.0351729620,0.5806528133]),
        ("mono_rear", [-0.9688762792,-0.0162327927,0.2470126556,0.0128796954,-0.9998017538,-0.0151844176,0.2472101718,-0.0115303743,0.9688932766], [0.0073355910,0.1245313194,-0.0067314339,0.9921657258]),
        ("mono_right", [0.2896105143,0.9502884788,0.1143571468,-0.9254160184,0.2474968363,0.2869677839,0.2443991468,-0.1889368229,0.9510898664], [0.7887010234,-0.1508507637,-0.0412203091,-0.5945549840]),
        ("radar", [0.9987502604,0.0,0.0499791693,0.0,1.0,0.0,-0.0499791693,0.0,0.9987502604], [0.9996875163,0.0,0.0249973959,0.0]),
        ("velodyne_left", [-0.9990870943,0.0076659607,0.0420263148,-0.0078856121,-0.9999560894,-0.0050632358,0.0419856549,-0.0053900168,0.9991036746], [-0.0038887941,0.0210078593,-0.0026139187,0.9997683304]),
        ("velodyne_right", [-0.9991008253,0.0060061781,0.0419698307,-0.0058874232,-0.9999783101,0.0029525602,0.0419866540,0.0027028112,0.9991145158], [-0.0029740719,0.0209938620,0.0014141622,0.9997741809]),
    ];
    for (sensor, r, q) in table {
        let m = extrinsics(sensor).unwrap();
        let rot: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        for k in 0..9 {
            assert!(close(rot[(k / 3, k % 3)], r[k], 2e-10), "{sensor} R[{k}] = {} vs {}", rot[(k / 3, k % 3)], r[k]);
        }
        let got = sdk_quaternion_from_rotation(&rot);
        for k in 0..4 {
            assert!(close(got[k], q[k], 2e-10), "{sensor} q = {got:?} vs {q:?}");
        }
        // Each round-trips through se3_to_components exactly.
        let v = xyzrpy_from_matrix(&m).unwrap();
        assert!((matrix_from_xyzrpy(&v) - m).abs().max() < 1e-12, "{sensor}");
    }
}

fn project(model: &CameraModel, e_cam: &Matrix4<f64>, p: [f64; 3]) -> Option<(f64, f64, f64)> {
    let x = model.image_from_camera() * e_cam * Vector4::new(p[0], p[1], p[2], 1.0);
    if x.z <= 0.0 {
        return None;
    }
    Some((model.fx * x.x / x.z + model.cx, model.fy * x.y / x.z + model.cy, x.z))
}

#[test]
fn projection_matches_the_sdk_vectors() {
    let models = ["stereo_narrow_left", "stereo_narrow_right", "stereo_wide_left", "stereo_wide_right"];
    // (vehicle point, (u, v) per model, depth)
    type Case = ([f64; 3], [(f64, f64); 4], f64);
    #[rustfmt::skip]
    let table: [Case; 3] = [
        ([10.0, 1.0, 0.5], [(740.270923, 532.649439), (728.693265, 532.649439), (741.951374, 542.531198), (718.359989, 542.531198)], 10.0),
        ([20.0, -3.0, 1.2], [(499.063678, 542.297729), (493.274849, 542.297729), (496.190372, 552.361638), (484.394680, 552.361638)], 20.0),
        ([5.0, 0.0, 0.0], [(643.788025, 484.407990), (620.632708, 484.407990), (643.646973, 493.378998), (596.464203, 493.378998)], 5.0),
    ];
    let identity = extrinsics("stereo").unwrap();
    assert_eq!(identity, Matrix4::identity());
    for (point, uvs, depth) in table {
        for (name, (u, v)) in models.iter().zip(uvs) {
            let m = CameraModel::builtin(name).unwrap();
            let (pu, pv, d) = project(&m, &identity, point).unwrap();
            assert!(
                close(pu, u, 1e-5) && close(pv, v, 1e-5) && close(d, depth, 1e-9),
                "{name} {point:?}: ({pu}, {pv}, {d})"
            );
        }
    }
    for name in models {
        let m = CameraModel::builtin(name).unwrap();
        assert!(project(&m, &identity, [-5.0, 0.0, 0.0]).is_none());
    }
    let mono = [
        (Camera::MonoLeft, [-1.5, -6.0, 0.5], (378.169720, 449.224913, 5.116990)),
        (Camera::MonoLeft, [-1.0, -3.0, 1.5], (415.870387, 646.866502, 2.581604)),
        (Camera::MonoRight, [-1.5, 6.0, 0.5], (607.963157, 434.822529, 5.065794)),
        (Camera::MonoRear, [-8.0, 0.0, 0.8], (506.471946, 441.480610, 5.890420)),
    ];
    for (camera, point, (u, v, depth)) in mono {
        let e = extrinsics(camera.extrinsics_name()).unwrap();
        let (pu, pv, d) = project(&CameraModel::for_camera(camera), &e, point).unwrap();
        assert!(close(pu, u, 1e-5) && close(pv, v, 1e-5) && close(d, depth, 1e-6), "{camera:?}: ({pu}, {pv}, {d})");
    }
}

fn three_samples() -> PoseSamples {
    PoseSamples {
        timestamps: vec![1000, 2000, 3000],
        poses: vec![
            matrix_from_xyzrpy(&[0.0; 6]),
            matrix_from_xyzrpy(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.1]),
            matrix_from_xyzrpy(&[2.0, 0.5, 0.0, 0.0, 0.0, 0.3]),
        ],
    }
}

#[test]
fn sdk_interpolation_is_a_zero_order_hold() {
    let s = three_samples();
    let out = s.sdk_interpolate(&[1500, 2500, 2999, 3000], 1000).unwrap();
    for (m, e) in out.iter().zip([[0.0, 0.0, 0.0], [1.0, 0.0, 0.1], [1.0, 0.0, 0.1], [2.0, 0.5, 0.3]]) {
        assert_planar(m, e, 1e-9);
    }
    let out = s.sdk_interpolate(&[1500, 2500], 2000).unwrap();
    assert_planar(&out[0], [-0.995004, 0.099833, -0.1], 1e-6);
    assert_planar(&out[1], [0.0, 0.0, 0.0], 1e-12);
    let out = s.sdk_interpolate(&[1500, 2500], 1250).unwrap();
    assert_planar(&out[0], [0.0, 0.0, 0.0], 1e-12);
    assert_planar(&out[1], [1.0, 0.0, 0.1], 1e-9);
}

#[test]
fn corrected_interpolation_matches_true_division() {
    let s = three_samples();
    let out = s.relative_poses(&[1500, 2500], 1000).unwrap();
    assert_planar(&out[0], [0.5, 0.0, 0.05], 1e-9);
    assert_planar(&out[1], [1.5, 0.25, 0.2], 1e-9);
    let out = s.relative_poses(&[1500, 2500], 1250).unwrap();
    let expected = [
        [[0.999688, -0.024997, 0.0, 0.249922], [0.024997, 0.999688, 0.0, -0.006249]],
        [[0.984727, -0.174108, 0.0, 1.255859], [0.174108, 0.984727, 0.0, 0.218675]],
    ];
    for (m, e) in out.iter().zip(expected) {
        for r in 0..2 {
            for c in 0..4 {
                assert!(close(m[(r, c)], e[r][c], 1e-6), "{m} vs {e:?}");
            }
        }
    }
    // Requests outside the samples are rejected, not clamped.
    assert!(s.relative_poses(&[3001], 1000).is_err());
    assert!(s.relative_poses(&[2000], 999).is_err());
}

fn vo_file() -> VisualOdometry {
    let mut text = String::from("source_timestamp,destination_timestamp,x,y,z,roll,pitch,yaw\n");
    for (src, dst) in [(1000, 900), (2000, 1000), (3000, 2000), (4000, 3000), (5000, 4000)] {
        text += &format!("{src},{dst},1,0,0,0,0,0.1\n");
    }
    VisualOdometry::parse(&text, Path::new("vo.csv")).unwrap()
}

#[test]
fn vo_chaining_matches_the_sdk_vectors() {
    let vo = vo_file();
    for mode in [PoseMode::SdkCompat, PoseMode::Corrected] {
        let out = vo.relative_poses(&[2000, 3000, 3500, 4000], 2000, mode).unwrap();
        assert_planar(&out[0], [0.0, 0.0, 0.0], 1e-12);
        assert_planar(&out[1], [1.0, 0.0, 0.1], 1e-9);
        assert_planar(&out[3], [1.995004, 0.099833, 0.2], 1e-6);
        let out = vo.relative_poses(&[3000], 1000, mode).unwrap();
        assert_planar(&out[0], [1.995004, 0.099833, 0.2], 1e-6);
    }
    // 3500: the SDK holds the 3000 pose; a true interpolation goes half way.
    let hold = vo.relative_poses(&[3500], 2000, PoseMode::SdkCompat).unwrap();
    assert_planar(&hold[0], [1.0, 0.0, 0.1], 1e-9);
    let corrected = vo.relative_poses(&[3500], 2000, PoseMode::Corrected).unwrap();
    assert!(planar(&corrected[0])[0] > 1.4 && close(planar(&corrected[0])[2], 0.15, 1e-9));
}

#[test]
fn vo_gaps_are_found_and_never_bridged() {
    let text = "source_timestamp,destination_timestamp,x,y,z,roll,pitch,yaw\n\
                2000,1000,1,0,0,0,0,0\n3000,2000,1,0,0,0,0,0\n5000,4000,1,0,0,0,0,0\n6000,5000,1,0,0,0,0,0\n";
    let vo = VisualOdometry::parse(text, Path::new("vo.csv")).unwrap();
    let gaps = vo.gaps();
    assert_eq!(gaps.len(), 1);
    assert_eq!(
        (gaps[0].line, gaps[0].previous_source, gaps[0].destination, gaps[0].missing_us()),
        (4, 3000, 4000, 1000)
    );
    // The SDK chains 3000 -> 5000 as if it were one row; the corrected path refuses.
    let sdk = vo.relative_poses(&[5000], 3000, PoseMode::SdkCompat).unwrap();
    assert!(close(sdk[0][(0, 3)], 1.0, 1e-12));
    let err = vo.relative_poses(&[5000], 3000, PoseMode::Corrected).unwrap_err().to_string();
    assert!(err.contains("VO gaps are never bridged"), "{err}");
    assert_eq!(vo.trajectory().segments.len(), 2);
}

#[test]
fn ins_poses_match_the_sdk_vector() {
    let mut text = allday_robotcar::poses::INS_HEADER.join(",") + "\n";
    for k in 0..4 {
        let kf = k as f64;
        text += &format!(
            "{},INS_SOLUTION_GOOD,51.76,-1.26,100,{},{},{},30U,0,0,0,{},{},{}\n",
            1000 * (k + 1),
            5735000.0 + 10.0 * kf,
            620000.0 + 5.0 * kf,
            -100.0 - 0.1 * kf,
            0.01 * kf,
            0.02 * kf,
            0.5 + 0.1 * kf
        );
    }
    let ins = InsLog::parse_ins(&text, Path::new("ins.csv")).unwrap();
    let out = ins.relative_poses(&[2000, 3000, 3999], 2000, PoseMode::SdkCompat).unwrap();
    let m = [
        [0.994809, -0.099398, 0.021791, 11.076353],
        [0.099548, 0.995015, -0.005910, -1.518455],
        [-0.021095, 0.008049, 0.999745, 0.136728],
    ];
    assert!((out[0] - Matrix4::identity()).abs().max() < 1e-9);
    for pose in &out[1..] {
        for r in 0..3 {
            for c in 0..4 {
                assert!(close(pose[(r, c)], m[r][c], 1e-6), "{pose}");
            }
        }
    }
    // Corrected interpolates 3999 almost to the 4000 sample instead of holding 3000.
    let corrected = ins.relative_poses(&[3999], 2000, PoseMode::Corrected).unwrap();
    assert!(corrected[0][(0, 3)] > 15.0);
}

fn real_vo(traversal: &str) -> VisualOdometry {
    let path = format!("{}/tests/fixtures/vo_{traversal}_excerpt.csv", env!("CARGO_MANIFEST_DIR"));
    VisualOdometry::read(Path::new(&path)).unwrap()
}

#[test]
fn real_vo_matches_the_sdk_on_both_traversals() {
    let day = real_vo("2014-12-09-13-21-02");
    let origin = 1418132485914975;
    let out = day
        .relative_poses(&[1418132486039964, 1418132487164815, origin + 500_000], origin, PoseMode::SdkCompat)
        .unwrap();
    let m1 = [
        [0.9999973, 0.001973547, -0.001226839, 0.801813],
        [-0.001973359, 0.999998041, 0.000154407, -0.007510673],
        [0.001227142, -0.000151986, 0.999999236, -0.0476512],
    ];
    let m2 = [
        [0.996098907, 0.088242925, 0.000392811, 7.210784926],
        [-0.088243012, 0.996098954, 0.000210973, -0.353520734],
        [-0.000372662, -0.000244813, 0.999999901, -0.43751054],
    ];
    for (pose, m) in out.iter().zip([m1, m2]) {
        for r in 0..3 {
            for c in 0..4 {
                assert!(close(pose[(r, c)], m[r][c], 2e-6), "{pose}");
            }
        }
    }
    for (k, v) in [3.091857897, -0.046436215, -0.184939453].into_iter().enumerate() {
        assert!(close(out[2][(k, 3)], v, 1e-8), "hold {k}: {}", out[2][(k, 3)]);
    }
    let corrected = day.relative_poses(&[origin + 500_000], origin, PoseMode::Corrected).unwrap();
    for (k, v) in [3.092212577, -0.046444046, -0.184959744].into_iter().enumerate() {
        assert!(close(corrected[0][(k, 3)], v, 1e-8), "interpolated {k}: {}", corrected[0][(k, 3)]);
    }

    let night = real_vo("2014-12-16-18-44-24");
    let origin = 1418755542457865;
    let out = night
        .relative_poses(&[1418755542520357, 1418755543457728, origin + 500_000], origin, PoseMode::SdkCompat)
        .unwrap();
    for (k, v) in [0.2117578, 0.01431194, -0.01043013].into_iter().enumerate() {
        assert!(close(out[0][(k, 3)], v, 1e-7));
    }
    let m = [
        [0.989818453, -0.142248254, -0.004986445, 3.964331612],
        [0.14228094, 0.989801828, 0.006962444, 0.510812482],
        [0.003945197, -0.007601032, 0.999963329, -0.17070792],
    ];
    for r in 0..3 {
        for c in 0..4 {
            assert!(close(out[1][(r, c)], m[r][c], 2e-8), "{}", out[1]);
        }
    }
    for (k, v) in [1.825175143, 0.158916677, -0.087110111].into_iter().enumerate() {
        assert!(close(out[2][(k, 3)], v, 1e-8));
    }
    let corrected = night.relative_poses(&[origin + 500_000], origin, PoseMode::Corrected).unwrap();
    for (k, v) in [1.825445113, 0.158949533, -0.087122744].into_iter().enumerate() {
        assert!(close(corrected[0][(k, 3)], v, 1e-8));
    }
}
