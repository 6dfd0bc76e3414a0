//! The tensor forms of pinhole intrinsics (`allday_base::Intrinsics`): the `[B,3,3]` K and
//! K^-1 of the training step, and K read back from such a tensor.

use crate::error::{GeometryError, Result};
use allday_base::Intrinsics;
use allday_ops::{OpsError, check};
use candle_core::{DType, Device, Tensor};
use nalgebra::Matrix3;

/// `[B,3,3]` f32 tensors of intrinsics, and intrinsics read back from them.
pub trait IntrinsicsTensors: Sized {
    /// `[B,3,3]` f32 tensor of `K` for each camera.
    fn stack(cameras: &[Self], device: &Device) -> Result<Tensor>;
    /// `[B,3,3]` f32 tensor of `K^-1` for each camera.
    fn stack_inverse(cameras: &[Self], device: &Device) -> Result<Tensor>;
    /// `K` repeated `batch` times as a `[B,3,3]` f32 tensor.
    fn to_tensor(&self, batch: usize, device: &Device) -> Result<Tensor>;
    /// `K^-1` repeated `batch` times as a `[B,3,3]` f32 tensor.
    fn inverse_to_tensor(&self, batch: usize, device: &Device) -> Result<Tensor>;
    /// Reads `k` `[B,3,3]` (pinhole, no skew) back into intrinsics of `width x height` images.
    fn from_tensor(k: &Tensor, width: usize, height: usize) -> Result<Vec<Self>>;
}

impl IntrinsicsTensors for Intrinsics {
    fn stack(cameras: &[Intrinsics], device: &Device) -> Result<Tensor> {
        stack_matrices(cameras.iter().map(Intrinsics::matrix), device)
    }

    fn stack_inverse(cameras: &[Intrinsics], device: &Device) -> Result<Tensor> {
        stack_matrices(cameras.iter().map(Intrinsics::inverse_matrix), device)
    }

    fn to_tensor(&self, batch: usize, device: &Device) -> Result<Tensor> {
        Intrinsics::stack(&vec![*self; batch], device)
    }

    fn inverse_to_tensor(&self, batch: usize, device: &Device) -> Result<Tensor> {
        Intrinsics::stack_inverse(&vec![*self; batch], device)
    }

    fn from_tensor(k: &Tensor, width: usize, height: usize) -> Result<Vec<Intrinsics>> {
        let d = check::tensor(k, "k", 3, "[B,3,3]")?;
        if d[1] != 3 || d[2] != 3 {
            return Err(OpsError::Shape { arg: "k", expected: "[B,3,3]".into(), got: d.to_vec() }.into());
        }
        let v = k.to_dtype(DType::F64)?.flatten_all()?.to_vec1::<f64>()?;
        v.chunks_exact(9)
            .enumerate()
            .map(|(b, m)| {
                let pinhole = m[1] == 0.0 && m[3] == 0.0 && m[6] == 0.0 && m[7] == 0.0 && m[8] == 1.0;
                if !pinhole {
                    return Err(GeometryError::invalid("k", format!("item {b} is not a pinhole matrix: {m:?}")));
                }
                Ok(Intrinsics::new(m[0], m[4], m[2], m[5], width, height)?)
            })
            .collect()
    }
}

fn stack_matrices(ms: impl Iterator<Item = Matrix3<f64>>, device: &Device) -> Result<Tensor> {
    let mut v = Vec::new();
    for m in ms {
        // nalgebra is column-major; the tensor is row-major.
        v.extend(m.transpose().iter().map(|&x| x as f32));
    }
    let b = v.len() / 9;
    if b == 0 {
        return Err(GeometryError::invalid("cameras", "need at least one camera"));
    }
    Ok(Tensor::from_vec(v, (b, 3, 3), device)?)
}
