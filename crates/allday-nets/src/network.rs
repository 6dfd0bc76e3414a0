//! The one construction path shared by the networks.

use crate::error::Result;
use allday_layers::Params;
use candle_core::{DType, Device};
use std::path::Path;

/// A network built on [`Params`]: the one construction path shared by the networks, from
/// which both a seeded initialisation and a checkpoint load start.
pub(crate) trait Network: Sized {
    /// The network with zero tensors, its initialisers recorded.
    fn build(depth: crate::ResnetDepth, device: &Device, dtype: DType) -> Result<Self>;
    /// Its parameters.
    fn params(&self) -> &Params;

    /// Built and initialised from `seed`.
    fn initialised(depth: crate::ResnetDepth, device: &Device, dtype: DType, seed: u64) -> Result<Self> {
        let net = Self::build(depth, device, dtype)?;
        net.params().initialise(seed)?;
        Ok(net)
    }

    /// A float32 ResNet-18 network loaded from a checkpoint with its own key names.
    fn loaded(path: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let net = Self::build(crate::ResnetDepth::R18, device, DType::F32)?;
        net.params().load(path)?;
        Ok(net)
    }
}
