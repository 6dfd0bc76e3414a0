#![doc = include_str!("../README.md")]

use allday_ops::{OpsError, check};
use candle_core::Tensor;

/// Errors of `allday-lighting`.
#[derive(Debug, thiserror::Error)]
pub enum LightingError {
    /// A bad argument (named in the message).
    #[error(transparent)]
    Ops(#[from] OpsError),
    /// An error raised by candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

/// `Result` with [`LightingError`].
pub type Result<T> = std::result::Result<T, LightingError>;

/// Which lighting-change model the decoder predicts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LightingModel {
    /// Contrast only (one channel): `I~ = C . I'`.
    ScaleOnly,
    /// Contrast and brightness (two channels): `I~ = C . I' + B`.
    Affine,
}

impl LightingModel {
    /// Number of raw channels the decoder outputs for this model.
    pub fn channels(self) -> usize {
        match self {
            LightingModel::ScaleOnly => 1,
            LightingModel::Affine => 2,
        }
    }
}

/// Bounds of the parametrisation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LightingParams {
    /// Largest contrast factor `c_max > 1`; `C` lies in `[1 / c_max, c_max]`.
    pub max_contrast: f64,
    /// Largest absolute brightness shift `b_max > 0`, in image units ([0, 1] images).
    pub max_brightness: f64,
}

impl Default for LightingParams {
    fn default() -> Self {
        LightingParams { max_contrast: 4.0, max_brightness: 0.5 }
    }
}

impl LightingParams {
    fn validate(&self) -> Result<()> {
        if !(self.max_contrast.is_finite() && self.max_contrast > 1.0) {
            return Err(OpsError::invalid(
                "max_contrast",
                format!("must be finite and > 1, got {}", self.max_contrast),
            )
            .into());
        }
        if !(self.max_brightness.is_finite() && self.max_brightness > 0.0) {
            return Err(OpsError::invalid(
                "max_brightness",
                format!("must be finite and > 0, got {}", self.max_brightness),
            )
            .into());
        }
        Ok(())
    }
}

/// Per-pixel lighting change: contrast `[B,1,H,W]` and, for the affine model,
/// brightness `[B,1,H,W]`.
#[derive(Clone, Debug)]
pub struct LightingChange {
    /// `C`, strictly positive.
    pub contrast: Tensor,
    /// `B`, or `None` for the scale-only model.
    pub brightness: Option<Tensor>,
}

impl LightingChange {
    /// Applies the change to `image` `[B,C,H,W]`.
    pub fn apply(&self, image: &Tensor) -> Result<Tensor> {
        match &self.brightness {
            Some(b) => apply(&self.contrast, b, image),
            None => apply_scale(&self.contrast, image),
        }
    }

    /// The maps resized bilinearly to `height x width` (when the decoder predicts at a
    /// lower resolution than the image it corrects).
    pub fn resized(&self, height: usize, width: usize) -> Result<Self> {
        let r = |t: &Tensor| allday_ops::resize_bilinear(t, height, width);
        Ok(LightingChange { contrast: r(&self.contrast)?, brightness: self.brightness.as_ref().map(r).transpose()? })
    }
}

/// `C = exp(ln(c_max) tanh(a))` from raw outputs `a`.
pub fn contrast_from_raw(raw: &Tensor, params: LightingParams) -> Result<Tensor> {
    params.validate()?;
    check::float(raw, "raw")?;
    Ok(raw.tanh()?.affine(params.max_contrast.ln(), 0.0)?.exp()?)
}

/// `B = b_max tanh(b)` from raw outputs `b`.
pub fn brightness_from_raw(raw: &Tensor, params: LightingParams) -> Result<Tensor> {
    params.validate()?;
    check::float(raw, "raw")?;
    Ok(raw.tanh()?.affine(params.max_brightness, 0.0)?)
}

/// The lighting change from the decoder's raw output `raw` `[B,K,H,W]` with
/// `K = model.channels()` (channel 0 -> contrast, channel 1 -> brightness).
pub fn lighting_from_raw(raw: &Tensor, model: LightingModel, params: LightingParams) -> Result<LightingChange> {
    let d = check::tensor(raw, "raw", 4, "[B,K,H,W]")?;
    check::dim_eq(d, 1, model.channels(), "raw", &format!("[B,{},H,W] for {model:?}", model.channels()))?;
    let contrast = contrast_from_raw(&raw.narrow(1, 0, 1)?, params)?;
    let brightness = match model {
        LightingModel::ScaleOnly => None,
        LightingModel::Affine => Some(brightness_from_raw(&raw.narrow(1, 1, 1)?, params)?),
    };
    Ok(LightingChange { contrast, brightness })
}

fn check_map(map: &Tensor, arg: &'static str, image: &[usize]) -> Result<()> {
    let d = check::tensor(map, arg, 4, "[B,1,H,W]")?;
    if d[0] != image[0] || d[1] != 1 || d[2] != image[2] || d[3] != image[3] {
        return Err(OpsError::Shape {
            arg,
            expected: format!("[{},1,{},{}] (size of `image`)", image[0], image[2], image[3]),
            got: d.to_vec(),
        }
        .into());
    }
    Ok(())
}

/// The affine lighting transform `C . I + B`: `contrast`, `brightness` `[B,1,H,W]`
/// broadcast over the channels of `image` `[B,C,H,W]`.
pub fn apply(contrast: &Tensor, brightness: &Tensor, image: &Tensor) -> Result<Tensor> {
    let d = check::tensor(image, "image", 4, "[B,C,H,W]")?.to_vec();
    check_map(contrast, "contrast", &d)?;
    check_map(brightness, "brightness", &d)?;
    Ok(image.broadcast_mul(contrast)?.broadcast_add(brightness)?)
}

/// The scale-only lighting transform `C . I`.
pub fn apply_scale(contrast: &Tensor, image: &Tensor) -> Result<Tensor> {
    let d = check::tensor(image, "image", 4, "[B,C,H,W]")?.to_vec();
    check_map(contrast, "contrast", &d)?;
    Ok(image.broadcast_mul(contrast)?)
}
