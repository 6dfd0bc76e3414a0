//! Max pooling with padding (PyTorch's `max_pool2d`, e.g. the ResNet stem's 3x3 / 2 / 1).

use crate::check;
use crate::error::{OpsError, Result};
use crate::plane::{self, PlaneKernel};
use crate::real::Real;
use candle_core::Tensor;

/// Pooling window: square `kernel`, `stride`, implicit `-inf` padding (`ceil_mode = false`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MaxPool2d {
    /// Window side.
    pub kernel: usize,
    /// Step between windows.
    pub stride: usize,
    /// Implicit padding on every side, at most `kernel / 2`.
    pub padding: usize,
}

impl MaxPool2d {
    /// The ResNet stem's pool: 3x3 window, stride 2, padding 1.
    pub const RESNET_STEM: MaxPool2d = MaxPool2d { kernel: 3, stride: 2, padding: 1 };

    fn out_len(&self, n: usize) -> usize {
        (n + 2 * self.padding - self.kernel) / self.stride + 1
    }

    /// Window rows (or columns) `[start, end)` of output index `o` in an axis of length `n`.
    fn window(&self, o: usize, n: usize) -> (usize, usize) {
        let start = (o * self.stride) as isize - self.padding as isize;
        let end = (start + self.kernel as isize).min(n as isize);
        (start.max(0) as usize, end as usize)
    }

    /// Flat index of the maximum of output `(oi, oj)`, PyTorch's rule: the first maximum
    /// in row-major order wins, and a NaN wins over everything.
    fn argmax<T: Real>(&self, src: &[T], h: usize, w: usize, oi: usize, oj: usize) -> usize {
        let (r0, r1) = self.window(oi, h);
        let (c0, c1) = self.window(oj, w);
        let mut best = r0 * w + c0;
        let mut best_v = T::neg_infinity();
        for r in r0..r1 {
            for c in c0..c1 {
                let v = src[r * w + c];
                if v > best_v || v.is_nan() {
                    best_v = v;
                    best = r * w + c;
                    if v.is_nan() {
                        return best;
                    }
                }
            }
        }
        best
    }
}

impl PlaneKernel for MaxPool2d {
    const NAME: &'static str = "max-pool2d";
    const BWD_NAME: &'static str = "max-pool2d-bwd";

    fn out_hw(&self, h: usize, w: usize) -> (usize, usize) {
        (self.out_len(h), self.out_len(w))
    }

    fn forward<T: Real>(&self, src: &[T], h: usize, w: usize, dst: &mut [T]) {
        let wo = self.out_len(w);
        for (oi, row) in dst.chunks_exact_mut(wo).enumerate() {
            for (oj, d) in row.iter_mut().enumerate() {
                *d = src[self.argmax(src, h, w, oi, oj)];
            }
        }
    }

    fn backward<T: Real>(&self, src: &[T], h: usize, w: usize, grad_dst: &[T], grad_src: &mut [T]) {
        let wo = self.out_len(w);
        for (oi, row) in grad_dst.chunks_exact(wo).enumerate() {
            for (oj, &g) in row.iter().enumerate() {
                grad_src[self.argmax(src, h, w, oi, oj)] += g;
            }
        }
    }
}

fn validate(x: &Tensor, p: MaxPool2d) -> Result<()> {
    let d = check::tensor(x, "x", 4, "[B,C,H,W]")?;
    if p.kernel == 0 || p.stride == 0 {
        return Err(OpsError::invalid("pool", format!("kernel and stride must be positive, got {p:?}")));
    }
    if 2 * p.padding > p.kernel {
        return Err(OpsError::invalid("pool", format!("padding must be at most kernel / 2, got {p:?}")));
    }
    if d[2] + 2 * p.padding < p.kernel || d[3] + 2 * p.padding < p.kernel {
        return Err(OpsError::invalid("x", format!("{d:?} is smaller than the pooling window {p:?}")));
    }
    Ok(())
}

/// Max pooling of `x` `[B,C,H,W]` as PyTorch's `max_pool2d(kernel, stride, padding)`;
/// the gradient goes to the first maximum of each window. Fused on CPU,
/// [`max_pool2d_composed`] elsewhere.
///
/// ```
/// use allday_ops::{max_pool2d, MaxPool2d};
/// use candle_core::{Device, Tensor};
/// let x = Tensor::arange(0f32, 16., &Device::Cpu)?.reshape((1, 1, 4, 4))?;
/// let y = max_pool2d(&x, MaxPool2d::RESNET_STEM)?;
/// assert_eq!(y.flatten_all()?.to_vec1::<f32>()?, [5., 7., 13., 15.]);
/// # Ok::<(), allday_ops::OpsError>(())
/// ```
pub fn max_pool2d(x: &Tensor, pool: MaxPool2d) -> Result<Tensor> {
    validate(x, pool)?;
    if x.device().is_cpu() { Ok(plane::apply(x, pool)?) } else { max_pool2d_composed(x, pool) }
}

/// Reference max pooling composed from candle primitives (any device): pad with `-inf`,
/// then the element-wise maximum of the `kernel^2` strided views (`index_select`).
/// Ties between views split the gradient, unlike the fused op; inputs without ties agree.
pub fn max_pool2d_composed(x: &Tensor, pool: MaxPool2d) -> Result<Tensor> {
    validate(x, pool)?;
    let (b, c, h, w) = x.dims4()?;
    let p = pool.padding;
    let (ho, wo) = pool.out_hw(h, w);
    let mut padded = x.clone();
    if p > 0 {
        let neg = |shape: (usize, usize, usize, usize)| {
            Tensor::full(f64::NEG_INFINITY, shape, x.device())?.to_dtype(x.dtype())
        };
        padded = Tensor::cat(&[neg((b, c, h, p))?, padded, neg((b, c, h, p))?], 3)?;
        padded = Tensor::cat(&[neg((b, c, p, w + 2 * p))?, padded, neg((b, c, p, w + 2 * p))?], 2)?;
    }
    let strided = |start: usize, n: usize| -> Result<Tensor> {
        let idx: Vec<u32> = (0..n).map(|o| (start + o * pool.stride) as u32).collect();
        Ok(Tensor::new(idx, x.device())?)
    };
    let mut out: Option<Tensor> = None;
    for a in 0..pool.kernel {
        let rows = padded.index_select(&strided(a, ho)?, 2)?;
        for bb in 0..pool.kernel {
            let view = rows.index_select(&strided(bb, wo)?, 3)?;
            out = Some(match out {
                None => view,
                Some(m) => m.maximum(&view)?,
            });
        }
    }
    out.ok_or_else(|| OpsError::invalid("pool", "empty window"))
}
