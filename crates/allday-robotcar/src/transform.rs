//! The SDK's rigid-transform conventions (FORMAT.md §4.1).
//!
//! A 6-vector `(x, y, z, roll, pitch, yaw)` (metres, radians) is the transform
//! `[Rz(yaw) Ry(pitch) Rx(roll) | (x, y, z)]`: intrinsic Z-Y'-X'' Euler angles. The inverse
//! conversions reproduce the SDK's own choices (root order, the largest-candidate quaternion
//! with unnormalised sign) so that cross-checks agree to the last digit.

use crate::error::{Result, RobotcarError};
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};

/// `x, y, z, roll, pitch, yaw` as the SDK's files write them.
pub type XyzRpy = [f64; 6];

/// The rotation `Rz(yaw) Ry(pitch) Rx(roll)`.
pub fn rotation_from_rpy(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr);
    let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rz = Matrix3::new(cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0);
    rz * ry * rx
}

/// The SDK's `build_se3_transform`: the 4x4 matrix of `v`.
pub fn matrix_from_xyzrpy(v: &XyzRpy) -> Matrix4<f64> {
    let r = rotation_from_rpy(v[3], v[4], v[5]);
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m[(0, 3)] = v[0];
    m[(1, 3)] = v[1];
    m[(2, 3)] = v[2];
    m
}

/// A rigid 4x4 matrix as an isometry; errors when its rotation block is not a rotation.
pub fn isometry_from_matrix(m: &Matrix4<f64>, arg: &'static str) -> Result<Isometry3<f64>> {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let orthogonality = (r.transpose() * r - Matrix3::identity()).abs().max();
    if !(orthogonality < 1e-6 && (r.determinant() - 1.0).abs() < 1e-6) || m.row(3).transpose() != nalgebra::Vector4::w()
    {
        return Err(RobotcarError::invalid(arg, format!("not a rigid transform:{m}")));
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), rotation))
}

/// The SDK's `so3_to_euler`: `(roll, pitch, yaw)` of a rotation matrix.
///
/// roll = atan2(R21, R22), yaw = atan2(R10, R00), pitch = atan2(-R20, ±sqrt(R00² + R10²)),
/// the `+` root first. The SDK accepts a root when the *signed* sum of `R - R(rpy)` is below
/// 1e-4 (FORMAT.md §4.1 calls it a quirk); this port checks the largest absolute entry, which
/// accepts the same roots on rotations and rejects matrices that are not rotations.
pub fn rpy_from_rotation(r: &Matrix3<f64>) -> Result<[f64; 3]> {
    let roll = r[(2, 1)].atan2(r[(2, 2)]);
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    let h = (r[(0, 0)].powi(2) + r[(1, 0)].powi(2)).sqrt();
    for root in [h, -h] {
        let pitch = (-r[(2, 0)]).atan2(root);
        if (r - rotation_from_rpy(roll, pitch, yaw)).abs().max() < 1e-4 {
            return Ok([roll, pitch, yaw]);
        }
    }
    Err(RobotcarError::invalid("rotation", format!("no roll/pitch/yaw reproduces the matrix:{r}")))
}

/// `(x, y, z, roll, pitch, yaw)` of a 4x4 rigid transform (the SDK's `se3_to_components`).
pub fn xyzrpy_from_matrix(m: &Matrix4<f64>) -> Result<XyzRpy> {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let [roll, pitch, yaw] = rpy_from_rotation(&r)?;
    Ok([m[(0, 3)], m[(1, 3)], m[(2, 3)], roll, pitch, yaw])
}

/// The SDK's `so3_to_quaternion`: `[w, x, y, z]`, from the largest of the four magnitude
/// candidates (ties to the first of w, x, y, z), sign not normalised (w may be negative).
pub fn sdk_quaternion_from_rotation(r: &Matrix3<f64>) -> [f64; 4] {
    let trace = r.trace();
    let w = if trace + 1.0 < 0.0 { 0.0 } else { (trace + 1.0).sqrt() / 2.0 };
    let x = (1.0 + r[(0, 0)] - r[(1, 1)] - r[(2, 2)]).max(0.0).sqrt() / 2.0;
    let y = (1.0 + r[(1, 1)] - r[(0, 0)] - r[(2, 2)]).max(0.0).sqrt() / 2.0;
    let z = (1.0 + r[(2, 2)] - r[(1, 1)] - r[(0, 0)]).max(0.0).sqrt() / 2.0;
    let candidates = [w, x, y, z];
    let mut best = 0;
    for k in 1..4 {
        if candidates[k] > candidates[best] {
            best = k;
        }
    }
    match best {
        0 => [
            w,
            (r[(2, 1)] - r[(1, 2)]) / (4.0 * w),
            (r[(0, 2)] - r[(2, 0)]) / (4.0 * w),
            (r[(1, 0)] - r[(0, 1)]) / (4.0 * w),
        ],
        1 => [
            (r[(2, 1)] - r[(1, 2)]) / (4.0 * x),
            x,
            (r[(0, 1)] + r[(1, 0)]) / (4.0 * x),
            (r[(2, 0)] + r[(0, 2)]) / (4.0 * x),
        ],
        2 => [
            (r[(0, 2)] - r[(2, 0)]) / (4.0 * y),
            (r[(0, 1)] + r[(1, 0)]) / (4.0 * y),
            y,
            (r[(1, 2)] + r[(2, 1)]) / (4.0 * y),
        ],
        _ => [
            (r[(1, 0)] - r[(0, 1)]) / (4.0 * z),
            (r[(2, 0)] + r[(0, 2)]) / (4.0 * z),
            (r[(1, 2)] + r[(2, 1)]) / (4.0 * z),
            z,
        ],
    }
}

/// The rotation of a unit quaternion `[w, x, y, z]` (the formula inside the SDK's
/// `interpolate_poses`; not renormalised, as there).
pub fn rotation_from_quaternion(q: &[f64; 4]) -> Matrix3<f64> {
    let [w, x, y, z] = *q;
    Matrix3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - z * w),
        2.0 * (x * z + y * w),
        2.0 * (x * y + z * w),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - x * w),
        2.0 * (x * z - y * w),
        2.0 * (y * z + x * w),
        1.0 - 2.0 * (x * x + y * y),
    )
}

/// The 4x4 matrix of an isometry.
pub fn matrix_from_isometry(t: &Isometry3<f64>) -> Matrix4<f64> {
    t.to_homogeneous()
}

/// The inverse of a rigid 4x4 matrix, `[Rᵀ | -Rᵀ t]` (exact for rigid matrices, and better
/// conditioned than a general inverse when `t` is a UTM coordinate of 5.7e6 m).
pub fn rigid_inverse(m: &Matrix4<f64>) -> Matrix4<f64> {
    let rt: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).transpose();
    let t = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    let ti = -(rt * t);
    let mut out = Matrix4::identity();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
    out[(0, 3)] = ti.x;
    out[(1, 3)] = ti.y;
    out[(2, 3)] = ti.z;
    out
}
