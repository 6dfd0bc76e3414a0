//! Nearest-neighbour upsampling by an integer factor and bilinear resizing
//! (`align_corners = false`, as PyTorch's `F.interpolate`), both with correct gradients.

use crate::check;
use crate::error::{OpsError, Result};
use crate::plane::{self, PlaneKernel};
use crate::real::Real;
use allday_base::{Tap, bilinear_taps, resize_plane_with_taps};
use candle_core::{DType, Device, Tensor};

#[derive(Clone)]
struct UpsampleNearest {
    factor: usize,
}

impl PlaneKernel for UpsampleNearest {
    const NAME: &'static str = "upsample-nearest";
    const BWD_NAME: &'static str = "upsample-nearest-bwd";

    fn out_hw(&self, h: usize, w: usize) -> (usize, usize) {
        (h * self.factor, w * self.factor)
    }

    fn forward<T: Real>(&self, src: &[T], _h: usize, w: usize, dst: &mut [T]) {
        let f = self.factor;
        for (i, row) in dst.chunks_exact_mut(w * f).enumerate() {
            let s = &src[(i / f) * w..][..w];
            for (d, &v) in row.chunks_exact_mut(f).zip(s) {
                d.fill(v);
            }
        }
    }

    fn backward<T: Real>(&self, _src: &[T], _h: usize, w: usize, grad_dst: &[T], grad_src: &mut [T]) {
        let f = self.factor;
        for (i, row) in grad_dst.chunks_exact(w * f).enumerate() {
            let g = &mut grad_src[(i / f) * w..][..w];
            for (gs, d) in g.iter_mut().zip(row.chunks_exact(f)) {
                *gs += d.iter().copied().sum::<T>();
            }
        }
    }
}

/// Nearest-neighbour upsampling of `x` `[B,C,H,W]` by an integer `factor` (2 in the
/// decoders) -> `[B,C,fH,fW]`. The backward sums each `f x f` block and, unlike candle
/// 0.11's, accumulates into the gradient. Fused on CPU, [`upsample_nearest_composed`]
/// elsewhere.
pub fn upsample_nearest(x: &Tensor, factor: usize) -> Result<Tensor> {
    check::tensor(x, "x", 4, "[B,C,H,W]")?;
    if factor == 0 {
        return Err(OpsError::invalid("factor", "must be positive"));
    }
    if crate::use_fused_kernels(x.device()) {
        Ok(plane::apply(x, UpsampleNearest { factor })?)
    } else {
        upsample_nearest_composed(x, factor)
    }
}

/// Reference nearest upsampling by reshape and broadcast (any device).
pub fn upsample_nearest_composed(x: &Tensor, factor: usize) -> Result<Tensor> {
    check::tensor(x, "x", 4, "[B,C,H,W]")?;
    let (b, c, h, w) = x.dims4()?;
    if factor == 0 {
        return Err(OpsError::invalid("factor", "must be positive"));
    }
    let f = factor;
    Ok(x.reshape((b, c, h, 1, w, 1))?.broadcast_as((b, c, h, f, w, f))?.contiguous()?.reshape((b, c, h * f, w * f))?)
}

#[derive(Clone)]
struct ResizeBilinear {
    rows: Vec<Tap>,
    cols: Vec<Tap>,
}

impl ResizeBilinear {
    fn new(h: usize, w: usize, ho: usize, wo: usize) -> Self {
        ResizeBilinear { rows: bilinear_taps(h, ho), cols: bilinear_taps(w, wo) }
    }
}

impl PlaneKernel for ResizeBilinear {
    const NAME: &'static str = "resize-bilinear";
    const BWD_NAME: &'static str = "resize-bilinear-bwd";

    fn out_hw(&self, _h: usize, _w: usize) -> (usize, usize) {
        (self.rows.len(), self.cols.len())
    }

    fn forward<T: Real>(&self, src: &[T], _h: usize, w: usize, dst: &mut [T]) {
        resize_plane_with_taps(src, w, dst, &self.rows, &self.cols);
    }

    fn backward<T: Real>(&self, _src: &[T], _h: usize, w: usize, grad_dst: &[T], grad_src: &mut [T]) {
        let wo = self.cols.len();
        let cols: Vec<(usize, usize, T, T)> =
            self.cols.iter().map(|t| (t.i0, t.i1, T::from_f64(t.w0), T::from_f64(t.w1))).collect();
        for (r, g) in self.rows.iter().zip(grad_dst.chunks_exact(wo)) {
            let (wy0, wy1) = (T::from_f64(r.w0), T::from_f64(r.w1));
            for (&(c0, c1, wx0, wx1), &gv) in cols.iter().zip(g) {
                grad_src[r.i0 * w + c0] += gv * wy0 * wx0;
                grad_src[r.i0 * w + c1] += gv * wy0 * wx1;
                grad_src[r.i1 * w + c0] += gv * wy1 * wx0;
                grad_src[r.i1 * w + c1] += gv * wy1 * wx1;
            }
        }
    }
}

fn validate_resize(x: &Tensor, h_out: usize, w_out: usize) -> Result<(usize, usize)> {
    let d = check::tensor(x, "x", 4, "[B,C,H,W]")?;
    if h_out == 0 || w_out == 0 {
        return Err(OpsError::invalid("size", format!("output size {h_out}x{w_out} must be positive")));
    }
    Ok((d[2], d[3]))
}

/// Bilinear resize of `x` `[B,C,H,W]` to `[B,C,h_out,w_out]`, up or down, as PyTorch's
/// `F.interpolate(mode="bilinear", align_corners=False)` without antialiasing.
/// Fused on CPU with its adjoint as backward; [`resize_bilinear_composed`] elsewhere.
///
/// ```
/// use candle_core::{Device, Tensor};
/// let x = Tensor::new(&[[[[0f32, 1.], [2., 3.]]]], &Device::Cpu)?;
/// let y = allday_ops::resize_bilinear(&x, 4, 4)?;
/// assert_eq!(y.get(0)?.get(0)?.get(0)?.to_vec1::<f32>()?, [0., 0.25, 0.75, 1.]);
/// # Ok::<(), allday_ops::OpsError>(())
/// ```
pub fn resize_bilinear(x: &Tensor, h_out: usize, w_out: usize) -> Result<Tensor> {
    let (h, w) = validate_resize(x, h_out, w_out)?;
    if (h, w) == (h_out, w_out) {
        return Ok(x.clone());
    }
    if crate::use_fused_kernels(x.device()) {
        Ok(plane::apply(x, ResizeBilinear::new(h, w, h_out, w_out))?)
    } else {
        resize_bilinear_composed(x, h_out, w_out)
    }
}

/// The `[n_out, n_in]` interpolation matrix of [`bilinear_taps`].
fn interpolation_matrix(n_in: usize, n_out: usize, dtype: DType, device: &Device) -> Result<Tensor> {
    let mut m = vec![0f64; n_out * n_in];
    for (o, t) in bilinear_taps(n_in, n_out).iter().enumerate() {
        m[o * n_in + t.i0] += t.w0;
        m[o * n_in + t.i1] += t.w1;
    }
    Ok(Tensor::from_vec(m, (n_out, n_in), device)?.to_dtype(dtype)?)
}

/// Reference bilinear resize as two matrix products `A_h X A_w^T` (any device,
/// differentiable through matmul).
pub fn resize_bilinear_composed(x: &Tensor, h_out: usize, w_out: usize) -> Result<Tensor> {
    let (h, w) = validate_resize(x, h_out, w_out)?;
    let a_h = interpolation_matrix(h, h_out, x.dtype(), x.device())?;
    let a_w_t = interpolation_matrix(w, w_out, x.dtype(), x.device())?.t()?;
    let y = x.broadcast_matmul(&a_w_t)?;
    Ok(a_h.broadcast_matmul(&y)?)
}
