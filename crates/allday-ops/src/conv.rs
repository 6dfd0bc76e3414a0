//! 2-D convolution through a fast, multi-threaded im2col and candle's GEMM.
//!
//! candle 0.11's CPU `conv2d` spends most of its time in a scalar im2col gather and
//! computes its input gradient with a direct `conv_transpose2d` loop. Here the
//! convolution is `W_aug · cols(x)` per batch item: [`Im2Col`] is a custom op whose
//! forward gathers the (optionally reflection-padded) patches in parallel and whose
//! backward is the matching col2im scatter — skipped when the input needs no gradient,
//! e.g. the image entering the first layer — and the product is candle's `matmul` (the
//! `gemm` crate), whose backward gives the weight gradient. The bias rides in the GEMM as
//! an extra row of ones in `cols`, so no separate broadcast add runs.
//!
//! [`conv2d_composed`] is the reference: candle's own `conv2d` (after the composed
//! reflection padding where asked). [`set_fast_conv`] switches the fast path off.

use crate::check;
use crate::cpu::{slice, with_real, zeroed};
use crate::error::{OpsError, Result};
use crate::real::Real;
use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor, WithDType, bail};
use num_traits::One;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU8, Ordering};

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

    fn out_len(&self, n: usize, k: usize) -> usize {
        (n + 2 * self.padding - k) / self.stride + 1
    }
}

/// 0 = not read yet, 1 = on, 2 = off.
static FAST_CONV: AtomicU8 = AtomicU8::new(0);

/// Turns the fast CPU convolution on or off for the whole process (it is on unless the
/// environment sets `ALLDAY_FAST_CONV=0`); off, [`conv2d`] runs candle's own `conv2d`.
pub fn set_fast_conv(on: bool) {
    FAST_CONV.store(if on { 1 } else { 2 }, Ordering::Relaxed);
}

/// Whether [`conv2d`] uses the fast CPU path.
pub fn fast_conv_enabled() -> bool {
    match FAST_CONV.load(Ordering::Relaxed) {
        0 => {
            let on = std::env::var("ALLDAY_FAST_CONV").map_or(true, |v| v != "0");
            set_fast_conv(on);
            on
        }
        v => v == 1,
    }
}

fn validate(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, spec: ConvSpec) -> Result<(usize, usize)> {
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
    Ok((spec.out_len(d[2], k), spec.out_len(d[3], k)))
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
    let (ho, wo) = validate(x, weight, bias, spec)?;
    if !(x.device().is_cpu() && fast_conv_enabled()) {
        return conv2d_composed(x, weight, bias, spec);
    }
    let (b, _, _, _) = x.dims4()?;
    let (cout, cin, k, _) = weight.dims4()?;
    let cols = x.contiguous()?.apply_op1(Im2Col { k, spec, ones_row: bias.is_some() })?; // [B, K(+1), Ho*Wo]
    let mut w = weight.reshape((cout, cin * k * k))?;
    if let Some(bias) = bias {
        w = Tensor::cat(&[w, bias.reshape((cout, 1))?], 1)?;
    }
    let y = w.unsqueeze(0)?.broadcast_as((b, cout, w.dim(1)?))?.matmul(&cols)?;
    Ok(y.reshape((b, cout, ho, wo))?)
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

/// Gathers the `k x k` patches of `[B,C,H,W]` into `[B, C k k (+1), Ho Wo]` (rows ordered
/// channel, kernel row, kernel column, as the flattened weight); the optional last row is
/// ones (for the bias).
#[derive(Clone, Copy)]
struct Im2Col {
    k: usize,
    spec: ConvSpec,
    ones_row: bool,
}

struct Im2ColBwd(Im2Col);

/// Geometry of one im2col: input plane, output plane, and the source index of each
/// padded position along an axis (`None` = a zero).
struct Geometry {
    w: usize,
    ho: usize,
    wo: usize,
    /// For kernel row i and output row oh: the source row, per (i, oh).
    rows: Vec<Option<usize>>,
    /// For kernel column j and output column ow: the source column, per (j, ow).
    cols: Vec<Option<usize>>,
}

fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    (if i < 0 {
        -i
    } else if i >= n {
        2 * (n - 1) - i
    } else {
        i
    }) as usize
}

impl Im2Col {
    fn geometry(&self, h: usize, w: usize) -> Geometry {
        let (k, s, p) = (self.k, self.spec.stride, self.spec.padding as isize);
        let (ho, wo) = (self.spec.out_len(h, k), self.spec.out_len(w, k));
        let map = |n: usize, out: usize| -> Vec<Option<usize>> {
            let mut v = Vec::with_capacity(k * out);
            for i in 0..k {
                for o in 0..out {
                    let src = (o * s + i) as isize - p;
                    v.push(if src >= 0 && (src as usize) < n {
                        Some(src as usize)
                    } else if self.spec.mode == ConvPadding::Reflect {
                        Some(reflect(src, n))
                    } else {
                        None
                    });
                }
            }
            v
        };
        Geometry { w, ho, wo, rows: map(h, ho), cols: map(w, wo) }
    }

    fn dims(&self, l: &Layout, op: &str) -> candle_core::Result<(usize, usize, usize, usize)> {
        match l.dims() {
            &[b, c, h, w] => Ok((b, c, h, w)),
            d => bail!("{op}: expected [B,C,H,W], got {d:?}"),
        }
    }

    fn rows_per_item(&self, c: usize) -> usize {
        c * self.k * self.k + usize::from(self.ones_row)
    }
}

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, c, h, w) = self.dims(layout, self.name())?;
        let g = self.geometry(h, w);
        let (k, n) = (self.k, g.ho * g.wo);
        let rows = self.rows_per_item(c);
        with_real!(storage, self.name(), |T| {
            let x = slice::<T>(storage, layout, self.name())?;
            let mut out = zeroed::<T>(b * rows * n);
            out.par_chunks_mut(rows * n).enumerate().for_each(|(bi, item)| {
                let (patches, ones) = item.split_at_mut(c * k * k * n);
                ones.fill(T::one());
                patches.par_chunks_mut(k * k * n).enumerate().for_each(|(ci, block)| {
                    let plane = &x[(bi * c + ci) * h * w..][..h * w];
                    gather_channel(plane, &g, k, self.spec.stride, block);
                });
            });
            Ok((T::to_cpu_storage_owned(out), Shape::from((b, rows, n))))
        })
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        if !arg.track_op() {
            return Ok(None);
        }
        Ok(Some(arg.apply_op2_no_bwd(&grad.contiguous()?, &Im2ColBwd(*self))?))
    }
}

/// The run of output columns whose sources are consecutive in-bounds columns, as
/// `(first output column, length, first source column)`: it is copied as one slice.
fn contiguous_run(cols: &[Option<usize>]) -> Option<(usize, usize, usize)> {
    let f = cols.iter().position(Option::is_some)?;
    let c0 = cols[f]?;
    let len = cols[f..].iter().enumerate().take_while(|(t, c)| **c == Some(c0 + t)).count();
    Some((f, len, c0))
}

/// The `k k` rows of one channel: row (i, j), column (oh, ow) = x[rows(i, oh), cols(j, ow)].
fn gather_channel<T: Real>(plane: &[T], g: &Geometry, k: usize, stride: usize, block: &mut [T]) {
    let n = g.ho * g.wo;
    let read = |src: &[T], d: &mut [T], cols: &[Option<usize>]| {
        for (dv, cv) in d.iter_mut().zip(cols) {
            *dv = cv.map_or(T::zero(), |c| src[c]);
        }
    };
    for i in 0..k {
        for j in 0..k {
            let dst = &mut block[(i * k + j) * n..][..n];
            let cols = &g.cols[j * g.wo..][..g.wo];
            let run = if stride == 1 { contiguous_run(cols) } else { None };
            for oh in 0..g.ho {
                let d = &mut dst[oh * g.wo..][..g.wo];
                let Some(r) = g.rows[i * g.ho + oh] else {
                    d.fill(T::zero());
                    continue;
                };
                let src = &plane[r * g.w..][..g.w];
                match run {
                    Some((f, len, c0)) => {
                        read(src, &mut d[..f], &cols[..f]);
                        d[f..f + len].copy_from_slice(&src[c0..c0 + len]);
                        read(src, &mut d[f + len..], &cols[f + len..]);
                    }
                    None => read(src, d, cols),
                }
            }
        }
    }
}

impl candle_core::CustomOp2 for Im2ColBwd {
    fn name(&self) -> &'static str {
        "im2col-bwd"
    }

    fn cpu_fwd(
        &self,
        s_x: &CpuStorage,
        l_x: &Layout,
        s_g: &CpuStorage,
        l_g: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let op = &self.0;
        let (b, c, h, w) = op.dims(l_x, self.name())?;
        let g = op.geometry(h, w);
        let (k, n) = (op.k, g.ho * g.wo);
        let rows = op.rows_per_item(c);
        if l_g.dims() != [b, rows, n] {
            bail!("{}: gradient shape {:?} does not match", self.name(), l_g.dims())
        }
        with_real!(s_x, self.name(), |T| {
            let grad = slice::<T>(s_g, l_g, self.name())?;
            let mut out = zeroed::<T>(b * c * h * w);
            // One task per input plane: its k k gradient rows scatter only into it.
            out.par_chunks_mut(h * w).enumerate().for_each(|(p, gx)| {
                let (bi, ci) = (p / c, p % c);
                let block = &grad[(bi * rows + ci * k * k) * n..][..k * k * n];
                for i in 0..k {
                    for j in 0..k {
                        let src = &block[(i * k + j) * n..][..n];
                        let cols = &g.cols[j * g.wo..][..g.wo];
                        for oh in 0..g.ho {
                            let Some(r) = g.rows[i * g.ho + oh] else { continue };
                            let dst = &mut gx[r * w..][..w];
                            for (gv, cv) in src[oh * g.wo..][..g.wo].iter().zip(cols) {
                                if let Some(cc) = cv {
                                    dst[*cc] += *gv;
                                }
                            }
                        }
                    }
                }
            });
            Ok((T::to_cpu_storage_owned(out), l_x.shape().clone()))
        })
    }
}
