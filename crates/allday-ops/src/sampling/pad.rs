//! Reflection padding (PyTorch's `ReflectionPad2d`: the edge pixel is not repeated).

use crate::check;
use crate::error::{OpsError, Result};
use crate::plane::{self, PlaneKernel};
use crate::real::Real;
use candle_core::{Device, Tensor};

/// Source index of padded index `i` along an axis of length `n` padded by `pad`.
fn reflect(i: usize, n: usize, pad: usize) -> usize {
    reflect_signed(i as isize - pad as isize, n)
}

/// The in-bounds index that position `i` (possibly negative or past the end, by less
/// than `n`) of an axis of length `n` reflects to, the edge not repeated.
pub(crate) fn reflect_signed(i: isize, n: usize) -> usize {
    let n = n as isize;
    let r = if i < 0 {
        -i
    } else if i >= n {
        2 * (n - 1) - i
    } else {
        i
    };
    r as usize
}

/// `row` (`w` values) padded by `p` on each side into `dst[..w + 2p]`: by reflection, or
/// by zeros when `by_reflection` is false. Shared by the padding op and the direct
/// convolution's input bands.
pub(crate) fn pad_row<T: Real>(row: &[T], p: usize, by_reflection: bool, dst: &mut [T]) {
    let w = row.len();
    dst[p..p + w].copy_from_slice(row);
    for j in 0..p {
        let (left, right) =
            if by_reflection { (row[reflect(j, w, p)], row[reflect(p + w + j, w, p)]) } else { (T::zero(), T::zero()) };
        dst[j] = left;
        dst[p + w + j] = right;
    }
}

/// The adjoint of reflection padding for one plane: adds the gradient of the padded plane
/// `[h + 2p][w + 2p]` onto `grad_src` `[h][w]`, each padded position onto the position it
/// reflects. Shared by the padding op's backward and the direct convolution's input
/// gradient.
pub(crate) fn reflection_pad_adjoint<T: Real>(grad_padded: &[T], h: usize, w: usize, p: usize, grad_src: &mut [T]) {
    let wo = w + 2 * p;
    for (i, row) in grad_padded.chunks_exact(wo).take(h + 2 * p).enumerate() {
        let g = &mut grad_src[reflect(i, h, p) * w..][..w];
        for (gj, &v) in g.iter_mut().zip(&row[p..p + w]) {
            *gj += v;
        }
        for j in (0..p).chain(p + w..wo) {
            g[reflect(j, w, p)] += row[j];
        }
    }
}

#[derive(Clone)]
struct ReflectPad {
    pad: usize,
}

impl PlaneKernel for ReflectPad {
    const NAME: &'static str = "reflection-pad2d";
    const BWD_NAME: &'static str = "reflection-pad2d-bwd";

    fn out_hw(&self, h: usize, w: usize) -> (usize, usize) {
        (h + 2 * self.pad, w + 2 * self.pad)
    }

    fn forward<T: Real>(&self, src: &[T], h: usize, w: usize, dst: &mut [T]) {
        let p = self.pad;
        for (i, row) in dst.chunks_exact_mut(w + 2 * p).enumerate() {
            pad_row(&src[reflect(i, h, p) * w..][..w], p, true, row);
        }
    }

    fn backward<T: Real>(&self, _src: &[T], h: usize, w: usize, grad_dst: &[T], grad_src: &mut [T]) {
        reflection_pad_adjoint(grad_dst, h, w, self.pad, grad_src);
    }
}

fn validate(x: &Tensor, pad: usize) -> Result<()> {
    let d = check::tensor(x, "x", 4, "[B,C,H,W]")?;
    if pad >= d[2] || pad >= d[3] {
        return Err(OpsError::invalid("pad", format!("pad {pad} must be smaller than H and W of {d:?}")));
    }
    Ok(())
}

/// Reflection-pads the last two dims of `x` `[B,C,H,W]` by `pad` on every side
/// -> `[B,C,H+2pad,W+2pad]`, as PyTorch's `ReflectionPad2d(pad)`. Needs `pad < H, W`.
///
/// Fused multi-threaded kernel on CPU, [`reflection_pad2d_composed`] elsewhere.
///
/// ```
/// use candle_core::{Device, Tensor};
/// let x = Tensor::arange(0f32, 3., &Device::Cpu)?.reshape((1, 1, 1, 3))?;
/// let x = x.broadcast_as((1, 1, 2, 3))?.contiguous()?;
/// let y = allday_ops::reflection_pad2d(&x, 1)?;
/// assert_eq!(y.dims(), &[1, 1, 4, 5]);
/// assert_eq!(y.get(0)?.get(0)?.get(0)?.to_vec1::<f32>()?, [1., 0., 1., 2., 1.]);
/// # Ok::<(), allday_ops::OpsError>(())
/// ```
pub fn reflection_pad2d(x: &Tensor, pad: usize) -> Result<Tensor> {
    validate(x, pad)?;
    if pad == 0 {
        return Ok(x.clone());
    }
    if crate::use_fused_kernels(x.device()) {
        Ok(plane::apply(x, ReflectPad { pad })?)
    } else {
        reflection_pad2d_composed(x, pad)
    }
}

fn reflect_index(n: usize, pad: usize, device: &Device) -> Result<Tensor> {
    let idx: Vec<u32> = (0..n + 2 * pad).map(|i| reflect(i, n, pad) as u32).collect();
    Ok(Tensor::new(idx, device)?)
}

/// Reference reflection padding composed from candle's `index_select` (any device,
/// differentiable through `index_add`). Same contract as [`reflection_pad2d`].
pub fn reflection_pad2d_composed(x: &Tensor, pad: usize) -> Result<Tensor> {
    validate(x, pad)?;
    let (_, _, h, w) = x.dims4()?;
    let x = x.index_select(&reflect_index(w, pad, x.device())?, 3)?;
    Ok(x.index_select(&reflect_index(h, pad, x.device())?, 2)?)
}
