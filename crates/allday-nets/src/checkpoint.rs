//! Loading torchvision ResNet weights into an encoder.

use crate::error::Result;
use crate::params::Params;
use candle_core::Tensor;
use std::path::Path;

/// Loads the tensors under `prefix` (e.g. `encoder.`) from a torchvision ResNet
/// safetensors file whose keys have no prefix (`conv1.weight`, `layer1.0.bn1.bias`, ...).
/// For `frames > 1` stacked frames, the file's 3-channel `conv1.weight` is repeated
/// `frames` times along the input channels and divided by `frames` (Monodepth2's rule).
/// Tensors outside `prefix` are left as they are; `fc.*` and `num_batches_tracked` are
/// ignored.
pub fn load_torchvision(params: &Params, prefix: &str, frames: usize, path: impl AsRef<Path>) -> Result<()> {
    Ok(params.load_from(
        path,
        |name| name.strip_prefix(prefix).map(str::to_string),
        |name, t: Tensor, want| {
            let is_conv1 = name.strip_prefix(prefix) == Some("conv1.weight");
            if is_conv1 && frames > 1 && t.dims().len() == 4 && t.dim(1)? * frames == want[1] {
                let reps = vec![t.clone(); frames];
                return Ok((Tensor::cat(&reps, 1)? / frames as f64)?);
            }
            Ok(t)
        },
    )?)
}
