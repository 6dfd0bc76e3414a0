//! 2-D convolution with a fused, multi-threaded CPU path (custom candle ops).
//!
//! candle 0.11's CPU `conv2d` spends most of its time in a scalar im2col gather, lays its
//! GEMM out the slow way round, computes its input gradient with a direct
//! `conv_transpose2d` loop at ~10 GFLOP/s and keeps a full-size patch matrix alive for the
//! backward pass. Here one custom op runs the forward pass as tiled im2col + GEMM
//! (`conv_kernels`), keeps only its input, and its backward computes the input gradient as
//! GEMM + col2im — skipped when the input needs no gradient, e.g. the image entering the
//! first layer — and the weight and bias gradient as one GEMM accumulation over the batch
//! that re-gathers the patches tile by tile. Reflection padding (Monodepth2's `Conv3x3`)
//! is folded into the gather: no padded copy is made. Wide layers (64 output columns or
//! more: the stem, ResNet's layer 1, the decoder's upper levels) run their forward pass,
//! and where they have few channels their input gradient, on a direct kernel instead
//! (`conv_direct`, f32 on AVX-512).
//!
//! [`conv2d_composed`] is the reference: candle's own `conv2d` (after the composed
//! reflection padding where asked). A [`crate::KernelPolicy`] with `fused: false` switches the fast path off;
//! other devices always take the composed path.

use crate::check;
use crate::conv_kernels::{self, ConvShape};
use crate::cpu::{dims4, slice, with_real};
use crate::error::{OpsError, Result};
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Tensor, WithDType, bail};

/// How a convolution pads its input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ConvPadding {
    /// Zeros (`nn.Conv2d`).
    Zeros,
    /// Reflection, as `ReflectionPad2d(p)` before an unpadded conv (Monodepth2's
    /// `Conv3x3`), folded into the gather: no padded copy is made.
    Reflect,
}

/// Stride and padding of a square-kernel convolution (dilation 1, groups 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ConvSpec {
    /// Step between output pixels.
    pub stride: usize,
    /// Padding on every side.
    pub padding: usize,
    /// What the padding reads.
    pub mode: ConvPadding,
}

impl ConvSpec {
    /// Zero padding `padding`, stride `stride`.
    pub fn zeros(stride: usize, padding: usize) -> Self {
        ConvSpec { stride, padding, mode: ConvPadding::Zeros }
    }

    /// Reflection padding `padding`, stride 1.
    pub fn reflect(padding: usize) -> Self {
        ConvSpec { stride: 1, padding, mode: ConvPadding::Reflect }
    }

    pub(crate) fn out_len(&self, n: usize, k: usize) -> usize {
        (n + 2 * self.padding - k) / self.stride + 1
    }
}

pub(crate) fn validate(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, spec: ConvSpec) -> Result<()> {
    let d = check::tensor(x, "x", 4, "[B,Cin,H,W]")?;
    let wd = check::tensor(weight, "weight", 4, "[Cout,Cin,k,k]")?;
    if wd[1] != d[1] || wd[2] != wd[3] {
        return Err(OpsError::Shape {
            arg: "weight",
            expected: format!("[Cout,{},k,k] (square kernel, Cin of `x`)", d[1]),
            got: wd.to_vec(),
        });
    }
    check::same_dtype(x, weight, "weight")?;
    if let Some(b) = bias {
        if b.dims() != [wd[0]] {
            return Err(OpsError::Shape { arg: "bias", expected: format!("[{}]", wd[0]), got: b.dims().to_vec() });
        }
        check::same_dtype(x, b, "bias")?;
    }
    let k = wd[2];
    if spec.stride == 0 {
        return Err(OpsError::invalid("spec", "stride must be positive"));
    }
    if d[2] + 2 * spec.padding < k || d[3] + 2 * spec.padding < k {
        return Err(OpsError::invalid(
            "x",
            format!("{d:?} padded by {} is smaller than the {k}x{k} kernel", spec.padding),
        ));
    }
    if spec.mode == ConvPadding::Reflect && (spec.padding >= d[2] || spec.padding >= d[3]) {
        return Err(OpsError::invalid(
            "spec",
            format!("reflection padding {} must be smaller than H and W of {d:?}", spec.padding),
        ));
    }
    Ok(())
}

/// Convolution of `x` `[B,Cin,H,W]` with `weight` `[Cout,Cin,k,k]` and optional `bias`
/// `[Cout]` -> `[B,Cout,Ho,Wo]`, as PyTorch's `conv2d` (or reflection pad + `conv2d`).
/// Fast path on CPU (see the module docs), candle's `conv2d` elsewhere or when switched off.
///
/// ```
/// use allday_ops::{conv2d, ConvSpec};
/// use candle_core::{DType, Device, Tensor};
/// let x = Tensor::ones((1, 2, 5, 5), DType::F32, &Device::Cpu)?;
/// let w = Tensor::ones((3, 2, 3, 3), DType::F32, &Device::Cpu)?;
/// let y = conv2d(&x, &w, None, ConvSpec::zeros(1, 1))?;
/// assert_eq!(y.dims(), &[1, 3, 5, 5]);
/// assert_eq!(y.get(0)?.get(0)?.get(2)?.get(2)?.to_scalar::<f32>()?, 18.0); // 2 x 3 x 3 ones
/// # Ok::<(), allday_ops::OpsError>(())
/// ```
pub fn conv2d(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, spec: ConvSpec) -> Result<Tensor> {
    validate(x, weight, bias, spec)?;
    if !crate::use_fused_kernels(x.device()) {
        return conv2d_composed(x, weight, bias, spec);
    }
    fused(x, weight, bias, ConvOp { k: weight.dim(2)?, spec, elu: None })
}

/// `elu(conv2d(x, weight, bias), alpha)` (Monodepth2's `ConvBlock`) as one op: the ELU is
/// applied to each output tile while it is in cache and is no separate graph node (whose
/// gradient candle would allocate, zero and accumulate); the backward reads the output
/// only. Otherwise as [`conv2d`].
///
/// ```
/// use allday_ops::{conv2d_elu, ConvSpec};
/// use candle_core::{DType, Device, Tensor};
/// let x = Tensor::ones((1, 1, 3, 3), DType::F32, &Device::Cpu)?;
/// let w = (Tensor::ones((1, 1, 1, 1), DType::F32, &Device::Cpu)? * -1.0)?;
/// let y = conv2d_elu(&x, &w, None, ConvSpec::zeros(1, 0), 1.0)?;
/// assert!((y.flatten_all()?.to_vec1::<f32>()?[0] - (-1f32).exp_m1()).abs() < 1e-6);
/// # Ok::<(), allday_ops::OpsError>(())
/// ```
pub fn conv2d_elu(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, spec: ConvSpec, alpha: f64) -> Result<Tensor> {
    validate(x, weight, bias, spec)?;
    crate::activation::check_alpha(alpha)?;
    if !crate::use_fused_kernels(x.device()) {
        return conv2d_elu_composed(x, weight, bias, spec, alpha);
    }
    fused(x, weight, bias, ConvOp { k: weight.dim(2)?, spec, elu: Some(alpha) })
}

/// Reference for [`conv2d_elu`]: [`conv2d_composed`] then candle's `elu` (any device).
pub fn conv2d_elu_composed(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    spec: ConvSpec,
    alpha: f64,
) -> Result<Tensor> {
    crate::activation::check_alpha(alpha)?;
    crate::activation::elu_composed(&conv2d_composed(x, weight, bias, spec)?, alpha)
}

fn fused(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, op: ConvOp) -> Result<Tensor> {
    let (x, weight) = (x.contiguous()?, weight.contiguous()?);
    Ok(match bias {
        Some(b) => x.apply_op3(&weight, &b.contiguous()?, ConvWithBias(op))?,
        None => x.apply_op2(&weight, op)?,
    })
}

/// Reference convolution from candle's own ops (any device): the same contract as
/// [`conv2d`].
pub fn conv2d_composed(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, spec: ConvSpec) -> Result<Tensor> {
    validate(x, weight, bias, spec)?;
    let (input, pad) = match spec.mode {
        ConvPadding::Zeros => (x.clone(), spec.padding),
        ConvPadding::Reflect => (crate::pad::reflection_pad2d_composed(x, spec.padding)?, 0),
    };
    let y = input.conv2d(weight, pad, spec.stride, 1, 1)?;
    Ok(match bias {
        Some(b) => y.broadcast_add(&b.reshape((1, b.dim(0)?, 1, 1))?)?,
        None => y,
    })
}

/// The fused convolution without bias: `(x, weight) -> y`, then ELU(alpha) when `elu`.
#[derive(Clone, Copy)]
pub(crate) struct ConvOp {
    k: usize,
    spec: ConvSpec,
    elu: Option<f64>,
}

/// The fused convolution with bias: `(x, weight, bias) -> y`.
#[derive(Clone, Copy)]
struct ConvWithBias(ConvOp);

/// `(weight, dy) -> dx` for an input of dims `x_dims`.
struct ConvInputGrad {
    op: ConvOp,
    x_dims: [usize; 4],
}

/// `(x, dy) -> [Cout C k k (+ Cout)]`: the weight gradient, flattened, followed by the bias
/// gradient when `bias`.
struct ConvWeightGrad {
    op: ConvOp,
    cout: usize,
    bias: bool,
}

impl ConvOp {
    /// The convolution without bias or ELU by a `k x k` kernel.
    pub(crate) fn plain(k: usize, spec: ConvSpec) -> Self {
        ConvOp { k, spec, elu: None }
    }

    pub(crate) fn shape(&self, x: [usize; 4], cout: usize) -> ConvShape {
        let [b, c, h, w] = x;
        ConvShape { b, c, h, w, cout, k: self.k, spec: self.spec }
    }

    pub(crate) fn out_shape(&self, s: &ConvShape) -> Shape {
        Shape::from((s.b, s.cout, self.spec.out_len(s.h, s.k), self.spec.out_len(s.w, s.k)))
    }

    fn fwd(
        &self,
        name: &str,
        (s_x, l_x): (&CpuStorage, &Layout),
        (s_w, l_w): (&CpuStorage, &Layout),
        bias: Option<(&CpuStorage, &Layout)>,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let wd = dims4(l_w, "weight", name)?;
        let s = self.shape(dims4(l_x, "x", name)?, wd[0]);
        with_real!(s_x, name, |T| {
            let x = slice::<T>(s_x, l_x, name)?;
            let w = slice::<T>(s_w, l_w, name)?;
            let b = bias.map(|(sb, lb)| slice::<T>(sb, lb, name)).transpose()?;
            let y = conv_kernels::forward(x, w, b, self.elu.map(T::from_f64), &s)?;
            Ok((T::to_cpu_storage_owned(y), self.out_shape(&s)))
        })
    }

    /// The gradients of input (if it is tracked) and weight; the bias gradient with the
    /// weight's when `bias`.
    pub(crate) fn grads(
        &self,
        x: &Tensor,
        weight: &Tensor,
        y: &Tensor,
        grad: &Tensor,
        bias: bool,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let grad = match self.elu {
            // Through the ELU first, from the output alone.
            Some(alpha) => crate::activation::elu_grad(y, grad, alpha)?,
            None => grad.contiguous()?,
        };
        let (cout, cin, k, _) = weight.dims4()?;
        let dx = if x.track_op() {
            let (b, c, h, w) = x.dims4()?;
            let dx = weight.apply_op2_no_bwd(&grad, &ConvInputGrad { op: *self, x_dims: [b, c, h, w] })?;
            // An input that is a variable (an image being optimised, a benchmark's input)
            // is a leaf like the weight: its gradient can bypass candle's accumulation too.
            crate::backward::hand_over(x, dx)?
        } else {
            None
        };
        let (dw, db) = if weight.track_op() || bias {
            let g = x.apply_op2_no_bwd(&grad, &ConvWeightGrad { op: *self, cout, bias })?;
            let n = cout * cin * k * k;
            let dw = g.narrow(0, 0, n)?.reshape(weight.shape())?;
            let db = if bias { Some(g.narrow(0, n, cout)?) } else { None };
            (crate::backward::hand_over(weight, dw)?, db)
        } else {
            (None, None)
        };
        Ok((dx, dw, db))
    }
}

impl CustomOp2 for ConvOp {
    fn name(&self) -> &'static str {
        if self.elu.is_some() { "conv2d-elu" } else { "conv2d" }
    }

    fn cpu_fwd(
        &self,
        s_x: &CpuStorage,
        l_x: &Layout,
        s_w: &CpuStorage,
        l_w: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        self.fwd("conv2d", (s_x, l_x), (s_w, l_w), None)
    }

    fn bwd(
        &self,
        x: &Tensor,
        weight: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (dx, dw, _) = self.grads(x, weight, res, grad, false)?;
        Ok((dx, dw))
    }
}

impl CustomOp3 for ConvWithBias {
    fn name(&self) -> &'static str {
        if self.0.elu.is_some() { "conv2d-bias-elu" } else { "conv2d-bias" }
    }

    fn cpu_fwd(
        &self,
        s_x: &CpuStorage,
        l_x: &Layout,
        s_w: &CpuStorage,
        l_w: &Layout,
        s_b: &CpuStorage,
        l_b: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        self.0.fwd("conv2d-bias", (s_x, l_x), (s_w, l_w), Some((s_b, l_b)))
    }

    fn bwd(
        &self,
        x: &Tensor,
        weight: &Tensor,
        _bias: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        self.0.grads(x, weight, res, grad, true)
    }
}

impl CustomOp2 for ConvInputGrad {
    fn name(&self) -> &'static str {
        "conv2d-input-grad"
    }

    fn cpu_fwd(
        &self,
        s_w: &CpuStorage,
        l_w: &Layout,
        s_g: &CpuStorage,
        l_g: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let s = self.op.shape(self.x_dims, dims4(l_w, "weight", self.name())?[0]);
        if l_g.shape() != &self.op.out_shape(&s) {
            bail!("{}: gradient shape {:?} does not match the output's", self.name(), l_g.dims())
        }
        with_real!(s_w, self.name(), |T| {
            let w = slice::<T>(s_w, l_w, self.name())?;
            let dy = slice::<T>(s_g, l_g, self.name())?;
            let dx = conv_kernels::input_grad(w, dy, &s)?;
            Ok((T::to_cpu_storage_owned(dx), Shape::from(self.x_dims.to_vec())))
        })
    }
}

/// Length of [`ConvWeightGrad`]'s output.
fn weight_grad_len(s: &ConvShape, bias: bool) -> usize {
    s.cout * s.kf() + if bias { s.cout } else { 0 }
}

impl CustomOp2 for ConvWeightGrad {
    fn name(&self) -> &'static str {
        "conv2d-weight-grad"
    }

    fn cpu_fwd(
        &self,
        s_x: &CpuStorage,
        l_x: &Layout,
        s_g: &CpuStorage,
        l_g: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let s = self.op.shape(dims4(l_x, "x", self.name())?, self.cout);
        if l_g.shape() != &self.op.out_shape(&s) {
            bail!("{}: gradient shape {:?} does not match the output's", self.name(), l_g.dims())
        }
        with_real!(s_x, self.name(), |T| {
            let x = slice::<T>(s_x, l_x, self.name())?;
            let dy = slice::<T>(s_g, l_g, self.name())?;
            let g = conv_kernels::weight_grad(x, dy, &s, self.bias)?;
            Ok((T::to_cpu_storage_owned(g), Shape::from(weight_grad_len(&s, self.bias))))
        })
    }
}
