//! Random training inputs of a given size — three frames, RobotCar-like intrinsics — shared
//! by the training-step bench and the step-memory example (included with `#[path]`).

use allday::method::Batch;
use allday::ops::SeededRng;
use allday_geometry::IntrinsicsTensors;
use allday_ops::RandomTensors;
use candle_core::{DType, Device, Tensor};

/// The tensors a [`Batch`] borrows: frames t-1, t, t+1 and the intrinsics.
pub struct RandomBatch {
    target: Tensor,
    sources: [Tensor; 2],
    k: Tensor,
    inv_k: Tensor,
}

impl RandomBatch {
    /// Uniform [0, 1) frames `[b,3,h,w]` from seed 1.
    pub fn new(b: usize, h: usize, w: usize, dev: &Device) -> Result<Self, Box<dyn std::error::Error>> {
        Self::with_seed(b, h, w, 1, dev)
    }

    /// Uniform [0, 1) frames `[b,3,h,w]` from `seed`.
    pub fn with_seed(
        b: usize,
        h: usize,
        w: usize,
        seed: u64,
        dev: &Device,
    ) -> Result<Self, Box<dyn std::error::Error>> {
        let mut rng = SeededRng::new(seed);
        let mut frame = || rng.uniform((b, 3, h, w), 0.0, 1.0, DType::F32, dev);
        let (earlier, target, later) = (frame()?, frame()?, frame()?);
        let camera = allday::synth::camera::robotcar_intrinsics(w, h)?;
        Ok(RandomBatch {
            target,
            sources: [earlier, later],
            k: camera.to_tensor(b, dev)?,
            inv_k: camera.inverse_to_tensor(b, dev)?,
        })
    }

    /// The same frames and intrinsics on `dev`.
    #[allow(dead_code)] // used by some of the harnesses that include this file
    pub fn to_device(&self, dev: &Device) -> Result<Self, Box<dyn std::error::Error>> {
        let [earlier, later] = &self.sources;
        Ok(RandomBatch {
            target: self.target.to_device(dev)?,
            sources: [earlier.to_device(dev)?, later.to_device(dev)?],
            k: self.k.to_device(dev)?,
            inv_k: self.inv_k.to_device(dev)?,
        })
    }

    /// The batch, the same frames feeding the networks and the loss.
    pub fn batch(&self) -> Batch<'_> {
        Batch::same_frames(&self.target, &self.sources, &[-1, 1], &self.k, &self.inv_k)
    }
}
