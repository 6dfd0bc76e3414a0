//! Argument checks for public tensor functions: each failure names the argument.
//!
//! The other allday crates use these at their public boundary so that every bad input
//! gives an [`OpsError`] naming the argument and the expected shape.

use crate::error::{OpsError, Result};
use candle_core::{DType, Tensor};

/// Checks that `t` is f32 or f64 (f64 is accepted for finite-difference verification).
pub fn float(t: &Tensor, arg: &'static str) -> Result<DType> {
    match t.dtype() {
        d @ (DType::F32 | DType::F64) => Ok(d),
        got => Err(OpsError::DType { arg, got }),
    }
}

/// Checks dtype, rank and non-emptiness; returns the dims. `expected` describes the
/// shape in words for the error message, e.g. `"[B,C,H,W]"`.
pub fn tensor<'a>(t: &'a Tensor, arg: &'static str, rank: usize, expected: &str) -> Result<&'a [usize]> {
    float(t, arg)?;
    let dims = t.dims();
    if dims.len() != rank {
        return Err(OpsError::Shape { arg, expected: expected.to_string(), got: dims.to_vec() });
    }
    if dims.contains(&0) {
        return Err(OpsError::invalid(arg, format!("empty tensor of shape {dims:?}")));
    }
    Ok(dims)
}

/// Checks that dimension `dim` of `dims` equals `value`.
pub fn dim_eq(dims: &[usize], dim: usize, value: usize, arg: &'static str, expected: &str) -> Result<()> {
    if dims.get(dim) != Some(&value) {
        return Err(OpsError::Shape { arg, expected: expected.to_string(), got: dims.to_vec() });
    }
    Ok(())
}

/// Checks that `b` has the same dtype as `a` (named `arg_b` in the error).
pub fn same_dtype(a: &Tensor, b: &Tensor, arg_b: &'static str) -> Result<()> {
    if a.dtype() != b.dtype() {
        return Err(OpsError::invalid(
            arg_b,
            format!("dtype {:?} differs from {:?} of the other input", b.dtype(), a.dtype()),
        ));
    }
    Ok(())
}

/// Checks that every element of `t` is finite (reads the tensor to the host).
pub fn finite(t: &Tensor, arg: &'static str) -> Result<()> {
    let flat = t.flatten_all()?;
    let bad = match t.dtype() {
        DType::F64 => flat.to_vec1::<f64>()?.iter().position(|v| !v.is_finite()),
        _ => flat.to_dtype(DType::F32)?.to_vec1::<f32>()?.iter().position(|v| !v.is_finite()),
    };
    if let Some(i) = bad {
        return Err(OpsError::invalid(arg, format!("non-finite value at flat index {i}")));
    }
    Ok(())
}
