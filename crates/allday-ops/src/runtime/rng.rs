//! Tensors drawn from a [`SeededRng`] (allday-base): candle 0.11's CPU `randn` / `rand`
//! use an unseedable thread RNG, so nothing built on them repeats; these draw on the host
//! and upload the values.

use crate::error::Result;
use allday_base::SeededRng;
use candle_core::{DType, Device, Shape, Tensor};

/// Random tensors from a seeded source, drawn in the order of their elements.
pub trait RandomTensors {
    /// A tensor of `shape` with values uniform in `[lo, hi)`.
    fn uniform(&mut self, shape: impl Into<Shape>, lo: f64, hi: f64, dtype: DType, device: &Device) -> Result<Tensor>;

    /// A tensor of `shape` with values normal with `mean` and standard deviation `std`
    /// (drawn in f64, then rounded to `dtype`).
    fn normal(&mut self, shape: impl Into<Shape>, mean: f64, std: f64, dtype: DType, device: &Device)
    -> Result<Tensor>;
}

impl RandomTensors for SeededRng {
    fn uniform(&mut self, shape: impl Into<Shape>, lo: f64, hi: f64, dtype: DType, device: &Device) -> Result<Tensor> {
        let shape = shape.into();
        let v = self.uniform_values(shape.elem_count(), lo, hi)?;
        Ok(Tensor::from_vec(v, shape, device)?.to_dtype(dtype)?)
    }

    fn normal(
        &mut self,
        shape: impl Into<Shape>,
        mean: f64,
        std: f64,
        dtype: DType,
        device: &Device,
    ) -> Result<Tensor> {
        let shape = shape.into();
        if dtype == DType::F32 {
            let v = self.normal_values::<f32>(shape.elem_count(), mean, std)?;
            return Ok(Tensor::from_vec(v, shape, device)?);
        }
        let v = self.normal_values::<f64>(shape.elem_count(), mean, std)?;
        Ok(Tensor::from_vec(v, shape, device)?.to_dtype(dtype)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tensors_hold_the_host_draws_in_order() {
        let t = SeededRng::new(4).normal((2, 3), 1.0, 2.0, DType::F32, &Device::Cpu).unwrap();
        let host = SeededRng::new(4).normal_values::<f32>(6, 1.0, 2.0).unwrap();
        assert_eq!(t.flatten_all().unwrap().to_vec1::<f32>().unwrap(), host);
        let u = SeededRng::new(4).uniform(5, -1.0, 1.0, DType::F64, &Device::Cpu).unwrap();
        assert_eq!(u.to_vec1::<f64>().unwrap(), SeededRng::new(4).uniform_values(5, -1.0, 1.0).unwrap());
        assert!(SeededRng::new(4).normal(3, 0.0, f64::NAN, DType::F32, &Device::Cpu).is_err());
    }
}
