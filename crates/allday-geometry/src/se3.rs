//! SE(3) on the host with nalgebra: exponential and logarithm maps, interpolation,
//! relative poses, Monodepth2's pose parametrisation and tensor conversion.
//!
//! Poses are `Isometry3<f64>` named by frames: `a_from_b` maps points in frame b to
//! frame a (the design's `T_{a<-b}`). Tangent vectors are `(omega, upsilon)`: rotation
//! (axis-angle, radians) and the translational part, kept as two named vectors.
//! Composition and inversion are nalgebra's own: `a_from_b * b_from_c` is `a_from_c`, and
//! `a_from_b.inverse()` is `b_from_a` (both property-tested with [`relative`]).

use crate::error::{GeometryError, Result};
use allday_ops::{OpsError, check};
use candle_core::{DType, Device, Tensor};
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Below this angle the series expansions replace the closed forms.
const SMALL_ANGLE: f64 = 1e-4;

fn hat(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// SO(3) exponential: the rotation by `|omega|` radians about `omega`.
pub fn so3_exp(omega: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*omega)
}

/// SO(3) logarithm: the axis-angle vector with angle in `[0, pi]`.
pub fn so3_log(rotation: &UnitQuaternion<f64>) -> Vector3<f64> {
    rotation.scaled_axis()
}

/// The left Jacobian `V(omega)` of SO(3), which maps `upsilon` to the translation.
fn left_jacobian(omega: &Vector3<f64>) -> Matrix3<f64> {
    let theta = omega.norm();
    let w = hat(omega);
    let (a, b) = if theta < SMALL_ANGLE {
        let t2 = theta * theta;
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        ((1.0 - theta.cos()) / (theta * theta), (theta - theta.sin()) / (theta * theta * theta))
    };
    Matrix3::identity() + w * a + w * w * b
}

/// SE(3) exponential of the tangent `(omega, upsilon)`: rotation `exp(omega)` and
/// translation `V(omega) upsilon`.
pub fn exp(omega: &Vector3<f64>, upsilon: &Vector3<f64>) -> Isometry3<f64> {
    let t = left_jacobian(omega) * upsilon;
    Isometry3::from_parts(Translation3::from(t), so3_exp(omega))
}

/// SE(3) logarithm: the tangent `(omega, upsilon)` with `exp(omega, upsilon) == pose`.
pub fn log(pose: &Isometry3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let omega = so3_log(&pose.rotation);
    let theta = omega.norm();
    let w = hat(&omega);
    let c = if theta < SMALL_ANGLE {
        1.0 / 12.0 + theta * theta / 720.0
    } else {
        (1.0 - theta * theta.sin() / (2.0 * (1.0 - theta.cos()))) / (theta * theta)
    };
    let v_inv = Matrix3::identity() - w * 0.5 + w * w * c;
    (omega, v_inv * pose.translation.vector)
}

/// Interpolates from `a` (t = 0) to `b` (t = 1): slerp of the rotations, linear in the
/// translations (the usual way to interpolate timestamped poses).
pub fn interpolate(a: &Isometry3<f64>, b: &Isometry3<f64>, t: f64) -> Isometry3<f64> {
    a.lerp_slerp(b, t)
}

/// `a_from_b` from two poses of the same world: `world_from_a^-1 * world_from_b`.
pub fn relative(world_from_a: &Isometry3<f64>, world_from_b: &Isometry3<f64>) -> Isometry3<f64> {
    world_from_a.inverse() * world_from_b
}

/// Monodepth2's `transformation_from_parameters` on the host: `Trans(t) * R(axisangle)`,
/// or with `invert` its inverse `R^T * Trans(-t)`.
pub fn from_parameters(axisangle: &Vector3<f64>, translation: &Vector3<f64>, invert: bool) -> Isometry3<f64> {
    let pose = Isometry3::from_parts(Translation3::from(*translation), so3_exp(axisangle));
    if invert { pose.inverse() } else { pose }
}

/// A rotation matrix as nalgebra's `Rotation3` (convenience for users holding matrices).
pub fn rotation_matrix(pose: &Isometry3<f64>) -> Rotation3<f64> {
    pose.rotation.to_rotation_matrix()
}

/// `[B,4,4]` f32 tensor of the homogeneous matrices of `poses`.
pub fn to_tensor(poses: &[Isometry3<f64>], device: &Device) -> Result<Tensor> {
    if poses.is_empty() {
        return Err(GeometryError::invalid("poses", "need at least one pose"));
    }
    let v: Vec<f32> = poses
        .iter()
        .flat_map(|p| p.to_homogeneous().transpose().iter().map(|&x| x as f32).collect::<Vec<_>>())
        .collect();
    Ok(Tensor::from_vec(v, (poses.len(), 4, 4), device)?)
}

/// Reads `t` `[B,4,4]` back into poses. The rotation block is projected onto SO(3)
/// (nearest rotation), so float32 round-off is tolerated; a last row other than
/// `[0, 0, 0, 1]` is an error.
pub fn from_tensor(t: &Tensor) -> Result<Vec<Isometry3<f64>>> {
    let d = check::tensor(t, "t", 3, "[B,4,4]")?;
    if d[1] != 4 || d[2] != 4 {
        return Err(OpsError::Shape { arg: "t", expected: "[B,4,4]".into(), got: d.to_vec() }.into());
    }
    let v = t.to_dtype(DType::F64)?.flatten_all()?.to_vec1::<f64>()?;
    v.chunks_exact(16)
        .enumerate()
        .map(|(b, m)| {
            let m = Matrix4::from_row_slice(m);
            let last = m.row(3);
            if (last[0].abs() + last[1].abs() + last[2].abs() + (last[3] - 1.0).abs()) > 1e-5
                || m.iter().any(|x| !x.is_finite())
            {
                return Err(GeometryError::invalid("t", format!("item {b} is not a rigid transform")));
            }
            let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into();
            let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
            Ok(Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), rot))
        })
        .collect()
}
