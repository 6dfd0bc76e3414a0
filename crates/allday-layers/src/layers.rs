//! The building blocks shared by the networks, named as their PyTorch modules.

use crate::error::Result;
use crate::params::{Builder, InitKind};
use allday_ops::{
    BatchNormOutput, ConvSpec, NormStats, batch_norm2d, batch_norm2d_add_relu, conv2d, conv2d_batch_norm, conv2d_elu,
};
use candle_core::{Tensor, Var};

/// `nn.Conv2d` with its init rule, run by `allday_ops::conv2d` (the fast CPU path unless
/// switched off).
#[derive(Clone, Debug)]
pub struct Conv {
    weight: Tensor,
    bias: Option<Tensor>,
    spec: ConvSpec,
}

/// How a conv's weight starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ConvInit {
    /// torchvision ResNet: Kaiming normal, fan-out.
    Kaiming,
    /// PyTorch's default `nn.Conv2d` init.
    Default,
    /// All zero (weight and bias): the last layer of a head that must start as a no-op.
    Zero,
    /// Kaiming normal over the fan-in times a scale, zero bias (Neighbor2Neighbor's UNet: 0.1).
    KaimingFanIn(f64),
}

impl Conv {
    /// `nn.Conv2d(cin, cout, k, stride, padding, bias)` under `b` (tensors `weight`, `bias`),
    /// argument for argument as PyTorch's constructor.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        b: &Builder,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        padding: usize,
        bias: bool,
        init: ConvInit,
    ) -> Result<Self> {
        let fan_in = cin * k * k;
        let (w_init, b_init) = match init {
            ConvInit::Kaiming => (InitKind::KaimingNormalFanOut, InitKind::Const(0.0)),
            ConvInit::Default => (InitKind::PytorchDefault { fan_in }, InitKind::PytorchDefault { fan_in }),
            ConvInit::Zero => (InitKind::Const(0.0), InitKind::Const(0.0)),
            ConvInit::KaimingFanIn(scale) => (InitKind::KaimingNormalFanIn { scale }, InitKind::Const(0.0)),
        };
        let weight = b.get(&[cout, cin, k, k], "weight", w_init)?;
        let bias = if bias { Some(b.get(&[cout], "bias", b_init)?) } else { None };
        Ok(Conv { weight, bias, spec: ConvSpec::zeros(stride, padding) })
    }

    /// The same layer reading a reflection-padded input (padding folded into the gather).
    fn reflecting(mut self, padding: usize) -> Self {
        self.spec = ConvSpec::reflect(padding);
        self
    }

    /// The same layer with its tensors detached from the parameters: a frozen copy whose
    /// outputs never track gradients (and whose convolutions keep nothing for a backward).
    pub fn detached(&self) -> Self {
        Conv { weight: self.weight.detach(), bias: self.bias.as_ref().map(Tensor::detach), spec: self.spec }
    }

    /// Applies the convolution.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(conv2d(x, &self.weight, self.bias.as_ref(), self.spec)?)
    }

    /// The convolution, then ELU(alpha), as one fused op.
    pub fn forward_elu(&self, x: &Tensor, alpha: f64) -> Result<Tensor> {
        Ok(conv2d_elu(x, &self.weight, self.bias.as_ref(), self.spec, alpha)?)
    }

    /// The convolution, then `norm` (and ReLU when `relu`): one fused op for a convolution
    /// without bias (ResNet's), whose output is then no graph node; two ops otherwise.
    pub fn forward_norm(&self, norm: &Norm, x: &Tensor, train: bool, relu: bool) -> Result<Tensor> {
        if self.bias.is_some() {
            return norm.run(&self.forward(x)?, train, relu);
        }
        let (w, b, stats) = (&norm.weight, &norm.bias, norm.stats(train));
        norm.update(conv2d_batch_norm(x, &self.weight, self.spec, w, b, stats, BN_EPS, relu)?)
    }
}

/// `nn.BatchNorm2d(c)`: eps 1e-5, momentum 0.1; running statistics updated in training
/// mode with the unbiased batch variance, as PyTorch. Runs `allday_ops::batch_norm2d`
/// (fused on CPU, with the following ReLU where there is one).
#[derive(Clone, Debug)]
pub struct Norm {
    weight: Tensor,
    bias: Tensor,
    running_mean: Var,
    running_var: Var,
}

/// PyTorch's default batch-norm epsilon and momentum.
const BN_EPS: f64 = 1e-5;
const BN_MOMENTUM: f64 = 0.1;

impl Norm {
    /// Batch norm over `c` channels under `b` (`weight`, `bias`, `running_mean`, `running_var`).
    pub fn new(b: &Builder, c: usize) -> Result<Self> {
        let weight = b.get(&[c], "weight", InitKind::Const(1.0))?;
        let bias = b.get(&[c], "bias", InitKind::Const(0.0))?;
        // The builder's tensors are variables: these handles share their storage.
        let running_mean = Var::from_tensor(&b.get(&[c], "running_mean", InitKind::Const(0.0))?)?;
        let running_var = Var::from_tensor(&b.get(&[c], "running_var", InitKind::Const(1.0))?)?;
        Ok(Norm { weight, bias, running_mean, running_var })
    }

    /// Batch statistics (and a running-statistics update) when `train`, else running ones.
    pub fn forward(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.run(x, train, false)
    }

    /// [`Norm::forward`] then ReLU, fused.
    pub fn forward_relu(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.run(x, train, true)
    }

    /// `max(0, self(x) + residual)`, fused (a ResNet block's tail).
    pub fn forward_add_relu(&self, x: &Tensor, residual: &Tensor, train: bool) -> Result<Tensor> {
        self.update(batch_norm2d_add_relu(x, residual, &self.weight, &self.bias, self.stats(train), BN_EPS)?)
    }

    fn stats(&self, train: bool) -> NormStats<'_> {
        if train {
            NormStats::Batch
        } else {
            NormStats::Running { mean: self.running_mean.as_tensor(), var: self.running_var.as_tensor() }
        }
    }

    fn run(&self, x: &Tensor, train: bool, relu: bool) -> Result<Tensor> {
        self.update(batch_norm2d(x, &self.weight, &self.bias, self.stats(train), BN_EPS, relu)?)
    }

    /// The output, after blending the batch statistics (if any) into the running ones.
    fn update(&self, out: BatchNormOutput) -> Result<Tensor> {
        if let Some((mean, var)) = out.batch_stats {
            for (running, batch) in [(&self.running_mean, mean), (&self.running_var, var)] {
                let blended = ((running.as_tensor() * (1.0 - BN_MOMENTUM))? + (batch * BN_MOMENTUM)?)?;
                running.set(&blended)?;
            }
        }
        Ok(out.y)
    }

    /// The running mean.
    pub fn running_mean(&self) -> &Tensor {
        self.running_mean.as_tensor()
    }

    /// The running variance.
    pub fn running_var(&self) -> &Tensor {
        self.running_var.as_tensor()
    }
}

/// Monodepth2's `Conv3x3`: reflection padding 1, then a 3x3 conv with bias (`conv.*`).
#[derive(Clone, Debug)]
pub struct Conv3x3 {
    conv: Conv,
}

impl Conv3x3 {
    /// Under `b`, the conv's tensors are `conv.weight` / `conv.bias`.
    pub fn new(b: &Builder, cin: usize, cout: usize, init: ConvInit) -> Result<Self> {
        Ok(Conv3x3 { conv: Conv::new(&b.pp("conv"), cin, cout, 3, 1, 0, true, init)?.reflecting(1) })
    }

    /// Pads by reflection and convolves.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.conv.forward(x)
    }
}

/// Monodepth2's `ConvBlock`: `Conv3x3` then ELU (`conv.conv.*`).
#[derive(Clone, Debug)]
pub struct ConvBlock {
    conv: Conv3x3,
}

impl ConvBlock {
    /// Under `b`, the tensors are `conv.conv.weight` / `conv.conv.bias`.
    pub fn new(b: &Builder, cin: usize, cout: usize) -> Result<Self> {
        Ok(ConvBlock { conv: Conv3x3::new(&b.pp("conv"), cin, cout, ConvInit::Default)? })
    }

    /// Conv, then ELU(1), fused.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.conv.conv.forward_elu(x, 1.0)
    }
}
