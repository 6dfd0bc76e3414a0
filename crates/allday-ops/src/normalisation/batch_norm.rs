//! 2-D batch normalisation (+ an optional ReLU) as one fused op with its backward.
//!
//! candle-nn's train-mode `BatchNorm` is about ten full-size tensor ops (transpose, copy,
//! mean, subtract, square, mean, divide, multiply, add, transpose back), each a pass over
//! memory and most single-threaded, and it keeps several full-size intermediates alive
//! for the backward. Here one pass computes the per-channel statistics, a second writes
//! `max(0, gamma (x - mean) / sqrt(var + eps) + beta)`; the backward is one pass per
//! channel for the two reductions and one to write `dx`, from the saved input and output
//! only. Channels run in parallel, each channel's passes in one task, so that its later
//! passes read its planes from cache (a channel's planes are tens to hundreds of KB; the
//! whole tensor, megabytes).
//!
//! The running statistics are the caller's (their momentum is a network's choice):
//! [`batch_norm2d`] returns the batch mean and the unbiased batch variance, as PyTorch
//! uses them to update `running_mean` / `running_var`. [`batch_norm2d_composed`] is the
//! reference from candle's own ops (and what other devices run).

use crate::check;
use crate::cpu::{SharedMut, dims4, simd_dispatch, slice, with_real};
use crate::error::{OpsError, Result};
use crate::real::Real;
use candle_core::{CpuStorage, CustomOp3, DType, Layout, Shape, Tensor, WithDType, bail};
use rayon::prelude::*;
use std::mem::MaybeUninit;
use std::sync::{Arc, OnceLock};

/// Which statistics normalise the input.
#[derive(Clone, Copy, Debug)]
pub enum NormStats<'a> {
    /// The batch's own (training): mean and biased variance over (B, H, W).
    Batch,
    /// Given ones, `[C]` each (evaluation: the running statistics).
    Running {
        /// Per-channel mean.
        mean: &'a Tensor,
        /// Per-channel variance.
        var: &'a Tensor,
    },
}

/// The output of [`batch_norm2d`].
#[derive(Clone, Debug)]
pub struct BatchNormOutput {
    /// The normalised (and rectified, if asked) input, `[B,C,H,W]`.
    pub y: Tensor,
    /// With [`NormStats::Batch`]: the batch mean and the unbiased batch variance, `[C]`
    /// each (not tracked), for the running-statistics update.
    pub batch_stats: Option<(Tensor, Tensor)>,
}

fn validate(x: &Tensor, weight: &Tensor, bias: &Tensor, stats: NormStats<'_>, eps: f64) -> Result<usize> {
    let d = check::tensor(x, "x", 4, "[B,C,H,W]")?;
    validate_dims([d[0], d[1], d[2], d[3]], x, [(weight, "weight"), (bias, "bias")], stats, eps)
}

/// [`validate`] for an input of dims `d` and the dtype of `x` (an input not yet computed:
/// a fused convolution's output), with the affine parameters under their callers' names.
pub(crate) fn validate_dims<'a>(
    d: [usize; 4],
    x: &Tensor,
    affine: [(&'a Tensor, &'static str); 2],
    stats: NormStats<'a>,
    eps: f64,
) -> Result<usize> {
    let c = d[1];
    let mut per_channel = affine.to_vec();
    match stats {
        NormStats::Running { mean, var } => per_channel.extend([(mean, "mean"), (var, "var")]),
        NormStats::Batch if d[0] * d[2] * d[3] < 2 => {
            return Err(OpsError::invalid(
                "x",
                format!("batch statistics need more than one value per channel, got {d:?}"),
            ));
        }
        NormStats::Batch => {}
    }
    for (t, name) in per_channel {
        if t.dims() != [c] {
            return Err(OpsError::Shape { arg: name, expected: format!("[{c}]"), got: t.dims().to_vec() });
        }
        check::same_dtype(x, t, name)?;
    }
    if !(eps.is_finite() && eps > 0.0) {
        return Err(OpsError::invalid("eps", format!("must be positive and finite, got {eps}")));
    }
    Ok(c)
}

/// Batch norm of `x` `[B,C,H,W]` with affine `weight` / `bias` `[C]`, then ReLU when
/// `relu`, as PyTorch's `BatchNorm2d` (+ `ReLU`) in train mode (`NormStats::Batch`) or
/// eval mode (`NormStats::Running`). Fused on CPU; composed elsewhere or when the fast
/// kernels are switched off ([`crate::KernelPolicy`]`::fused`).
///
/// ```
/// use allday_ops::{batch_norm2d, NormStats};
/// use candle_core::{Device, Tensor};
/// let x = Tensor::new(&[1f32, 3.0, 5.0, 7.0], &Device::Cpu)?.reshape((1, 1, 2, 2))?;
/// let (g, b) = (Tensor::new(&[1f32], &Device::Cpu)?, Tensor::new(&[0f32], &Device::Cpu)?);
/// let out = batch_norm2d(&x, &g, &b, NormStats::Batch, 1e-5, true)?;
/// let y = out.y.flatten_all()?.to_vec1::<f32>()?;
/// assert_eq!(y[0], 0.0); // below the mean: rectified
/// let (mean, var) = out.batch_stats.unwrap();
/// assert_eq!(mean.to_vec1::<f32>()?, [4.0]);
/// assert!((var.to_vec1::<f32>()?[0] - 20.0 / 3.0).abs() < 1e-5); // unbiased
/// # Ok::<(), allday_ops::OpsError>(())
/// ```
pub fn batch_norm2d(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    stats: NormStats<'_>,
    eps: f64,
    relu: bool,
) -> Result<BatchNormOutput> {
    validate(x, weight, bias, stats, eps)?;
    if !crate::use_fused_kernels(x.device()) {
        return batch_norm2d_composed(x, weight, bias, stats, eps, relu);
    }
    fused(x, None, weight, bias, stats, eps, relu)
}

/// `max(0, batch_norm(x) + residual)`: a ResNet block's tail (its last batch norm, the skip
/// connection and the ReLU) as one op, so that neither the normalised tensor nor the sum
/// is a separate node whose gradient candle would allocate, zero and accumulate.
/// `residual` has the shape of `x`; otherwise as [`batch_norm2d`].
///
/// ```
/// use allday_ops::{batch_norm2d_add_relu, NormStats};
/// use candle_core::{Device, Tensor};
/// let x = Tensor::new(&[1f32, 3.0, 5.0, 7.0], &Device::Cpu)?.reshape((1, 1, 2, 2))?;
/// let skip = Tensor::new(&[2f32, 0.0, 0.0, -9.0], &Device::Cpu)?.reshape((1, 1, 2, 2))?;
/// let (g, b) = (Tensor::new(&[1f32], &Device::Cpu)?, Tensor::new(&[0f32], &Device::Cpu)?);
/// let y = batch_norm2d_add_relu(&x, &skip, &g, &b, NormStats::Batch, 1e-5)?.y;
/// let y = y.flatten_all()?.to_vec1::<f32>()?;
/// assert!((y[0] - (2.0 - 3.0 / 5f32.sqrt())).abs() < 1e-4); // x̂ = -3 / sqrt(5), plus 2
/// assert_eq!(y[3], 0.0); // 3 / sqrt(5) - 9: rectified
/// # Ok::<(), allday_ops::OpsError>(())
/// ```
pub fn batch_norm2d_add_relu(
    x: &Tensor,
    residual: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    stats: NormStats<'_>,
    eps: f64,
) -> Result<BatchNormOutput> {
    validate(x, weight, bias, stats, eps)?;
    check_residual(x, residual)?;
    if !crate::use_fused_kernels(x.device()) {
        return batch_norm2d_add_relu_composed(x, residual, weight, bias, stats, eps);
    }
    fused(x, Some(residual), weight, bias, stats, eps, true)
}

/// Reference for [`batch_norm2d_add_relu`] from candle's own ops (any device).
pub fn batch_norm2d_add_relu_composed(
    x: &Tensor,
    residual: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    stats: NormStats<'_>,
    eps: f64,
) -> Result<BatchNormOutput> {
    check_residual(x, residual)?;
    let out = batch_norm2d_composed(x, weight, bias, stats, eps, false)?;
    Ok(BatchNormOutput { y: (out.y + residual)?.relu()?, batch_stats: out.batch_stats })
}

fn check_residual(x: &Tensor, residual: &Tensor) -> Result<()> {
    if residual.dims() != x.dims() {
        return Err(OpsError::Shape {
            arg: "residual",
            expected: format!("{:?} (the shape of `x`)", x.dims()),
            got: residual.dims().to_vec(),
        });
    }
    check::same_dtype(x, residual, "residual")
}

/// The fused op on validated arguments.
fn fused(
    x: &Tensor,
    residual: Option<&Tensor>,
    weight: &Tensor,
    bias: &Tensor,
    stats: NormStats<'_>,
    eps: f64,
    relu: bool,
) -> Result<BatchNormOutput> {
    let op = BatchNormOp::new(stats, eps, relu, residual.is_some())?;
    let x = x.contiguous()?;
    let y = match residual {
        // (x, residual, [weight | bias]): a custom op takes at most three inputs.
        Some(r) => x.apply_op3(&r.contiguous()?, &Tensor::cat(&[weight, bias], 0)?, op.clone())?,
        None => x.apply_op3(&weight.contiguous()?, &bias.contiguous()?, op.clone())?,
    };
    Ok(BatchNormOutput { y, batch_stats: op.batch_stats(&x)? })
}

/// `v` in f64 (the statistics and reductions accumulate in f64).
#[inline]
fn wide<T: Real>(v: T) -> f64 {
    num_traits::AsPrimitive::<f64>::as_(v)
}

/// Independent accumulators of a plane reduction, in the element type, so that it
/// vectorises; flushed into f64 every `BLOCK` elements, so that f32 rounding stays at the
/// level of a `BLOCK / LANES`-term sum.
const LANES: usize = 16;
const BLOCK: usize = 1024;

/// `(Σ_i f(x_i, y_i, g_i).0, Σ_i f(x_i, y_i, g_i).1)` over three equal-length slices, in
/// f64. One pass for both sums; callers that need fewer inputs pass one slice twice.
#[inline(always)]
fn plane_sums<T: Real>(x: &[T], y: &[T], g: &[T], f: impl Fn(T, T, T) -> (T, T)) -> (f64, f64) {
    let (mut s0, mut s1) = (0.0, 0.0);
    for ((xb, yb), gb) in x.chunks(BLOCK).zip(y.chunks(BLOCK)).zip(g.chunks(BLOCK)) {
        let (mut a0, mut a1) = ([T::zero(); LANES], [T::zero(); LANES]);
        let ((xc, xr), (yc, yr), (gc, gr)) =
            (xb.as_chunks::<LANES>(), yb.as_chunks::<LANES>(), gb.as_chunks::<LANES>());
        for ((xv, yv), gv) in xc.iter().zip(yc).zip(gc) {
            for l in 0..LANES {
                let (u, v) = f(xv[l], yv[l], gv[l]);
                a0[l] += u;
                a1[l] += v;
            }
        }
        for ((&xv, &yv), &gv) in xr.iter().zip(yr).zip(gr) {
            let (u, v) = f(xv, yv, gv);
            a0[0] += u;
            a1[0] += v;
        }
        s0 += a0.iter().map(|&v| wide(v)).sum::<f64>();
        s1 += a1.iter().map(|&v| wide(v)).sum::<f64>();
    }
    (s0, s1)
}

/// `Σ x` over one plane.
#[inline(always)]
fn sum_impl<T: Real>(p: &[T]) -> f64 {
    plane_sums(p, p, p, |v, _, _| (v, T::zero())).0
}

/// `Σ (x - m)²` over one plane.
#[inline(always)]
fn squared_deviation_impl<T: Real>(p: &[T], m: T) -> f64 {
    plane_sums(p, p, p, |v, _, _| {
        let d = v - m;
        (d * d, T::zero())
    })
    .0
}

/// `out = rect(x · scale + shift (+ residual))` over one plane (every element of `out`
/// written: it may be uninitialised).
#[inline(always)]
fn normalise_impl<T: Real>(
    x: &[T],
    residual: Option<&[T]>,
    out: &mut [MaybeUninit<T>],
    scale: T,
    shift: T,
    relu: bool,
) {
    let zero = T::zero();
    let rect = |t: T| if relu && t < zero { zero } else { t };
    match residual {
        Some(r) => {
            for ((o, &v), &rv) in out.iter_mut().zip(x).zip(r) {
                o.write(rect(v * scale + shift + rv));
            }
        }
        None => {
            for (o, &v) in out.iter_mut().zip(x) {
                o.write(rect(v * scale + shift));
            }
        }
    }
}

/// The upstream gradient through the ReLU: zero where the output was clamped.
#[inline(always)]
fn through_relu<T: Real>(relu: bool, y: T, g: T) -> T {
    if relu && y <= T::zero() { T::zero() } else { g }
}

/// `(Σ g', Σ g' (x - m))` over one plane, `g'` the gradient through the ReLU.
#[inline(always)]
fn grad_sums_impl<T: Real>(x: &[T], y: &[T], g: &[T], m: T, relu: bool) -> (f64, f64) {
    plane_sums(x, y, g, |xv, yv, gv| {
        let d = through_relu(relu, yv, gv);
        (d, d * (xv - m))
    })
}

/// `dx = a g' + bx x + c0` over one plane, and `dres = g'` when given (the skip
/// connection's gradient), in one pass (every element of `dx` and `dres` written: they
/// may be uninitialised).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn input_grad_impl<T: Real>(
    x: &[T],
    y: &[T],
    g: &[T],
    dx: &mut [MaybeUninit<T>],
    dres: Option<&mut [MaybeUninit<T>]>,
    (a, bx, c0): (T, T, T),
    relu: bool,
) {
    match dres {
        Some(dr) => {
            for ((((d, r), &xv), &yv), &gv) in dx.iter_mut().zip(dr).zip(x).zip(y).zip(g) {
                let gp = through_relu(relu, yv, gv);
                r.write(gp);
                d.write(a * gp + bx * xv + c0);
            }
        }
        None => {
            for (((d, &xv), &yv), &gv) in dx.iter_mut().zip(x).zip(y).zip(g) {
                d.write(a * through_relu(relu, yv, gv) + bx * xv + c0);
            }
        }
    }
}

simd_dispatch!(fn plane_sum<T>(p: &[T]) -> f64 => sum_impl);
simd_dispatch!(fn squared_deviation<T>(p: &[T], m: T) -> f64 => squared_deviation_impl);
simd_dispatch!(
    fn normalise<T>(x: &[T], residual: Option<&[T]>, out: &mut [MaybeUninit<T>], scale: T, shift: T, relu: bool)
        => normalise_impl
);
simd_dispatch!(fn grad_sums<T>(x: &[T], y: &[T], g: &[T], m: T, relu: bool) -> (f64, f64) => grad_sums_impl);
simd_dispatch!(
    #[allow(clippy::too_many_arguments)]
    fn input_grad<T>(
        x: &[T], y: &[T], g: &[T], dx: &mut [MaybeUninit<T>], dres: Option<&mut [MaybeUninit<T>]>, coef: (T, T, T),
        relu: bool
    )
        => input_grad_impl
);

fn host_vec(t: &Tensor) -> Result<Vec<f64>> {
    Ok(t.to_dtype(DType::F64)?.to_vec1::<f64>()?)
}

/// Reference batch norm from candle's own ops (any device): the same contract as
/// [`batch_norm2d`].
pub fn batch_norm2d_composed(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    stats: NormStats<'_>,
    eps: f64,
    relu: bool,
) -> Result<BatchNormOutput> {
    let c = validate(x, weight, bias, stats, eps)?;
    let per_channel = |t: &Tensor| t.reshape((1, c, 1, 1));
    let (mean, var, batch_stats) = match stats {
        NormStats::Batch => {
            let mean = x.mean_keepdim((0, 2, 3))?;
            let centred = x.broadcast_sub(&mean)?;
            let var = centred.sqr()?.mean_keepdim((0, 2, 3))?;
            let n = (x.elem_count() / c) as f64;
            let unbiased = (var.detach().flatten_all()? * (n / (n - 1.0)))?;
            (mean.clone(), var, Some((mean.detach().flatten_all()?, unbiased)))
        }
        NormStats::Running { mean, var } => (per_channel(mean)?, per_channel(var)?, None),
    };
    let xhat = x.broadcast_sub(&mean)?.broadcast_div(&(var + eps)?.sqrt()?)?;
    let y = xhat.broadcast_mul(&per_channel(weight)?)?.broadcast_add(&per_channel(bias)?)?;
    Ok(BatchNormOutput { y: if relu { y.relu()? } else { y }, batch_stats })
}

/// Per-channel mean and 1 / sqrt(var + eps), in f64.
struct Stats {
    mean: Vec<f64>,
    inv_std: Vec<f64>,
}

/// `(x, weight, bias) -> y`, or `(x, residual, [weight | bias]) -> y` when `residual`; the
/// statistics it normalised with are kept for the backward.
#[derive(Clone)]
pub(crate) struct BatchNormOp {
    eps: f64,
    relu: bool,
    residual: bool,
    /// Given (mean, var), or None for batch statistics.
    given: Option<(Vec<f64>, Vec<f64>)>,
    /// Set by the forward pass (shared with the caller, who reads the batch statistics).
    stats: Arc<OnceLock<Stats>>,
}

/// `(x, y, dy) -> [dx (B C H W), dresidual (B C H W, when `residual`), dweight (C),
/// dbias (C)]`, flattened into one tensor.
struct BatchNormBwd {
    relu: bool,
    residual: bool,
    batch: bool,
    weight: Vec<f64>,
    mean: Vec<f64>,
    inv_std: Vec<f64>,
}

/// `(B, C, H W)` of a `[B,C,H,W]` layout.
fn planes_of(l: &Layout, op: &str) -> candle_core::Result<(usize, usize, usize)> {
    let [b, c, h, w] = dims4(l, "x", op)?;
    Ok((b, c, h * w))
}

/// The `b` planes of channel `ci` in a `[B, C, HW]` buffer.
fn planes<T: Copy>(data: &[T], b: usize, c: usize, hw: usize, ci: usize) -> impl Iterator<Item = &[T]> {
    (0..b).map(move |bi| &data[(bi * c + ci) * hw..][..hw])
}

impl BatchNormOp {
    /// The op normalising with `stats` (copied to the host when given).
    pub(crate) fn new(stats: NormStats<'_>, eps: f64, relu: bool, residual: bool) -> Result<Self> {
        let given = match stats {
            NormStats::Batch => None,
            NormStats::Running { mean, var } => Some((host_vec(mean)?, host_vec(var)?)),
        };
        Ok(BatchNormOp { eps, relu, residual, given, stats: Arc::new(OnceLock::new()) })
    }

    /// With batch statistics, once the op has run forward on `x`: the batch mean and the
    /// unbiased batch variance, `[C]` each, in the dtype of `x` (for the running update).
    pub(crate) fn batch_stats(&self, x: &Tensor) -> Result<Option<(Tensor, Tensor)>> {
        if self.given.is_some() {
            return Ok(None);
        }
        let Some(s) = self.stats.get() else {
            return Err(OpsError::invalid("x", "batch statistics were not computed"));
        };
        let n = (x.elem_count() / s.mean.len()) as f64;
        let var: Vec<f64> = s.inv_std.iter().map(|is| (1.0 / (is * is) - self.eps) * n / (n - 1.0)).collect();
        let to = |v: &[f64]| Tensor::new(v, x.device())?.to_dtype(x.dtype());
        Ok(Some((to(&s.mean)?, to(&var)?)))
    }

    /// `y` of the planes `(b, c, hw)` of `x` (plus `residual`), with `gamma` / `beta`;
    /// sets the statistics it normalised with.
    pub(crate) fn normalise_planes<T: Real>(
        &self,
        x: &[T],
        residual: Option<&[T]>,
        gamma: &[T],
        beta: &[T],
        (b, c, hw): (usize, usize, usize),
    ) -> candle_core::Result<Vec<T>> {
        if x.len() != b * c * hw || residual.is_some_and(|r| r.len() != x.len()) || gamma.len() != c || beta.len() != c
        {
            bail!(
                "batch-norm2d: {} values (residual {:?}) for planes {:?}",
                x.len(),
                residual.map(<[T]>::len),
                (b, c, hw)
            )
        }
        // Per channel, in one task: the statistics, then its planes normalised while
        // they are still in cache (the channel's `b` planes are at most a few hundred
        // KB here).
        let mut y = Vec::with_capacity(x.len());
        let y_out = SharedMut::new(&mut y.spare_capacity_mut()[..x.len()]);
        let n = (b * hw) as f64;
        let (mean, inv_std): (Vec<f64>, Vec<f64>) = (0..c)
            .into_par_iter()
            .map(|ci| -> candle_core::Result<(f64, f64)> {
                let (mean, inv_std) = match &self.given {
                    Some((mean, var)) => (mean[ci], 1.0 / (var[ci] + self.eps).sqrt()),
                    None => {
                        let mean = planes(x, b, c, hw, ci).map(plane_sum).sum::<f64>() / n;
                        // Two passes (deviations from the mean), as a one-pass Σx² loses
                        // the variance of large-mean channels to cancellation.
                        let m = T::from_f64(mean);
                        let ss: f64 = planes(x, b, c, hw, ci).map(|p| squared_deviation(p, m)).sum();
                        (mean, 1.0 / (ss / n + self.eps).sqrt())
                    }
                };
                let scale = wide(gamma[ci]) * inv_std;
                let (scale, shift) = (T::from_f64(scale), T::from_f64(wide(beta[ci]) - mean * scale));
                for bi in 0..b {
                    let o = (bi * c + ci) * hw;
                    // SAFETY: plane (bi, ci) is written by this task alone, and only here.
                    #[allow(unsafe_code)]
                    let out = unsafe { y_out.segment(o, hw)? };
                    normalise(&x[o..][..hw], residual.map(|r| &r[o..][..hw]), out, scale, shift, self.relu);
                }
                Ok((mean, inv_std))
            })
            .collect::<candle_core::Result<Vec<_>>>()?
            .into_iter()
            .unzip();
        let stats = Stats { mean, inv_std };
        // SAFETY: the tasks wrote every plane (`b c` planes of `hw`, `normalise` writes
        // every element), all `x.len()` elements, within the reserved capacity.
        #[allow(unsafe_code)]
        unsafe {
            y.set_len(x.len())
        };
        // The first forward of this op value sets the statistics; an op is applied once.
        let _ = self.stats.set(stats);
        Ok(y)
    }

    /// The gradients of the op's input `x` (the tensor it normalised), of the residual
    /// (when `residual`) and of the packed `[weight | bias]`, from its output `res`, its
    /// upstream gradient and its `weight`.
    pub(crate) fn grads(
        &self,
        x: &Tensor,
        weight: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Tensor, Option<Tensor>, Tensor)> {
        let Some(stats) = self.stats.get() else { bail!("batch-norm2d: backward before forward") };
        let c = stats.mean.len();
        let bwd = BatchNormBwd {
            relu: self.relu,
            residual: self.residual,
            batch: self.given.is_none(),
            weight: weight.to_dtype(DType::F64)?.to_vec1::<f64>()?,
            mean: stats.mean.clone(),
            inv_std: stats.inv_std.clone(),
        };
        let all = x.apply_op3_no_bwd(res, &grad.contiguous()?, &bwd)?;
        let n = x.elem_count();
        let dx = all.narrow(0, 0, n)?.reshape(x.shape())?;
        let (dres, params) = if self.residual {
            (Some(all.narrow(0, n, n)?.reshape(x.shape())?), all.narrow(0, 2 * n, 2 * c)?)
        } else {
            (None, all.narrow(0, n, 2 * c)?)
        };
        Ok((dx, dres, params))
    }
}

impl CustomOp3 for BatchNormOp {
    fn name(&self) -> &'static str {
        "batch-norm2d"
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
        let (b, c, hw) = planes_of(l_x, self.name())?;
        with_real!(s_x, self.name(), |T| {
            let x = slice::<T>(s_x, l_x, self.name())?;
            let (residual, gamma, beta) = if self.residual {
                let params = slice::<T>(s_b, l_b, self.name())?;
                if l_w.dims() != l_x.dims() || params.len() != 2 * c {
                    bail!(
                        "{}: residual {:?} or parameters {:?} do not fit {:?}",
                        self.name(),
                        l_w.dims(),
                        l_b.dims(),
                        l_x.dims()
                    )
                }
                (Some(slice::<T>(s_w, l_w, self.name())?), &params[..c], &params[c..])
            } else {
                (None, slice::<T>(s_w, l_w, self.name())?, slice::<T>(s_b, l_b, self.name())?)
            };
            let y = self.normalise_planes(x, residual, gamma, beta, (b, c, hw))?;
            Ok((T::to_cpu_storage_owned(y), l_x.shape().clone()))
        })
    }

    fn bwd(
        &self,
        x: &Tensor,
        second: &Tensor,
        third: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        // The weight: the second input, or the first half of the packed parameters.
        let weight = if self.residual { third.narrow(0, 0, third.dim(0)? / 2)? } else { second.clone() };
        let c = weight.dim(0)?;
        let (dx, dres, params) = self.grads(x, &weight, res, grad)?;
        if self.residual {
            return Ok((Some(dx), dres, Some(params)));
        }
        Ok((Some(dx), Some(params.narrow(0, 0, c)?), Some(params.narrow(0, c, c)?)))
    }
}

impl CustomOp3 for BatchNormBwd {
    fn name(&self) -> &'static str {
        "batch-norm2d-bwd"
    }

    fn cpu_fwd(
        &self,
        s_x: &CpuStorage,
        l_x: &Layout,
        s_y: &CpuStorage,
        l_y: &Layout,
        s_g: &CpuStorage,
        l_g: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, c, hw) = planes_of(l_x, self.name())?;
        if l_g.dims() != l_x.dims() || l_y.dims() != l_x.dims() {
            bail!("{}: gradient shape {:?} does not match {:?}", self.name(), l_g.dims(), l_x.dims())
        }
        with_real!(s_x, self.name(), |T| {
            let x = slice::<T>(s_x, l_x, self.name())?;
            let y = slice::<T>(s_y, l_y, self.name())?;
            let dy = slice::<T>(s_g, l_g, self.name())?;
            let n = x.len();
            let extra = if self.residual { n } else { 0 };
            let total = n + extra + 2 * c;
            let count = (b * hw) as f64;
            // `[dx, dres (residual only), Σ dy' x̂, Σ dy']`, written in full (the kernel
            // writes every element of its planes): not zero-filled first.
            let mut out = Vec::with_capacity(total);
            let (dx, rest) = out.spare_capacity_mut()[..total].split_at_mut(n);
            let (dres, rest) = rest.split_at_mut(extra);
            let (dx, dres) = (SharedMut::new(dx), SharedMut::new(dres));
            // Per channel, in one task: Σ dy' and Σ dy' (x - mean) (then x̂ = (x - mean)
            // inv_std), then the channel's `dx` while its planes are still in cache.
            let sums: Vec<(f64, f64)> = (0..c)
                .into_par_iter()
                .map(|ci| -> candle_core::Result<(f64, f64)> {
                    let (m, is) = (self.mean[ci], self.inv_std[ci]);
                    let (mut sd, mut sdx) = (0.0, 0.0);
                    for bi in 0..b {
                        let o = (bi * c + ci) * hw;
                        let (u, v) = grad_sums(&x[o..o + hw], &y[o..o + hw], &dy[o..o + hw], T::from_f64(m), self.relu);
                        sd += u;
                        sdx += v;
                    }
                    let sdx = sdx * is;
                    let k = self.weight[ci] * is;
                    // dx = k (dy' - Σdy'/N - x̂ Σdy'x̂/N) = a dy' + b x + c0 (train), k dy' (eval).
                    let (a, bx, c0) = if self.batch {
                        let bx = -k * is * sdx / count;
                        (k, bx, -k * sd / count - bx * m)
                    } else {
                        (k, 0.0, 0.0)
                    };
                    let coef = (T::from_f64(a), T::from_f64(bx), T::from_f64(c0));
                    for bi in 0..b {
                        let o = (bi * c + ci) * hw;
                        // SAFETY: plane (bi, ci) of `dx` (and of `dres`) is written by this
                        // task alone, and only here.
                        #[allow(unsafe_code)]
                        let (dxp, dr) = unsafe {
                            (dx.segment(o, hw)?, if self.residual { Some(dres.segment(o, hw)?) } else { None })
                        };
                        input_grad(&x[o..o + hw], &y[o..o + hw], &dy[o..o + hw], dxp, dr, coef, self.relu);
                    }
                    Ok((sd, sdx))
                })
                .collect::<candle_core::Result<_>>()?;
            for (ci, &(sd, sdx)) in sums.iter().enumerate() {
                rest[ci].write(T::from_f64(sdx));
                rest[c + ci].write(T::from_f64(sd));
            }
            // SAFETY: the tasks wrote every plane of `dx` (and `dres`), `b c` planes of `hw`
            // each written in full, and the loop wrote the `2 c` sums: all `total`
            // elements, within the reserved capacity.
            #[allow(unsafe_code)]
            unsafe {
                out.set_len(total)
            };
            Ok((T::to_cpu_storage_owned(out), Shape::from(n + extra + 2 * c)))
        })
    }
}
