//! The per-pixel minimum over the channels of `[B,N,H,W]` and which channel won: the
//! minimum reprojection of Monodepth2 (`torch.min(errors, dim=1)`).
//!
//! candle's `min_keepdim` and `argmin_keepdim` are two single-threaded passes, and the
//! minimum's backward is four full-size ops that give the gradient to every tied channel.
//! Here each is one multi-threaded pass, and the gradient goes to the first winning channel
//! only, as PyTorch's does.

use crate::cpu::{View4, simd_dispatch, slice, with_real, zeroed};
use crate::error::Result;
use crate::real::Real;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Tensor, WithDType, bail};
use rayon::prelude::*;

/// Pixels per parallel task.
const CHUNK: usize = 4096;

/// The minimum over dim 1 of `x` `[B,N,H,W]` (N >= 1) -> `[B,1,H,W]`, differentiable w.r.t.
/// `x` (the gradient goes to the first channel holding the minimum), and the index of that
/// channel, `[B,1,H,W]` u32. One fused pass each on the CPU (unless
/// the [`crate::KernelPolicy`] says composed), [`min_over_channels_composed`] elsewhere.
///
/// ```
/// use candle_core::{Device, Tensor};
/// let x = Tensor::new(&[[[[3f32]], [[1.]], [[2.]]]], &Device::Cpu)?; // [1,3,1,1]
/// let (min, winner) = allday_ops::min_over_channels(&x)?;
/// assert_eq!(min.flatten_all()?.to_vec1::<f32>()?, [1.0]);
/// assert_eq!(winner.flatten_all()?.to_vec1::<u32>()?, [1]);
/// # Ok::<(), allday_ops::OpsError>(())
/// ```
pub fn min_over_channels(x: &Tensor) -> Result<(Tensor, Tensor)> {
    // Rejects empty tensors, so N >= 1.
    crate::check::tensor(x, "x", 4, "[B,N,H,W]")?;
    if !crate::use_fused_kernels(x.device()) {
        return min_over_channels_composed(x);
    }
    let x = x.contiguous()?;
    Ok((x.apply_op1(ChannelMin)?, x.apply_op1_no_bwd(&ChannelArgmin)?))
}

/// Reference of [`min_over_channels`] from candle's ops (any device); at a tie candle gives
/// the gradient to every tied channel.
pub fn min_over_channels_composed(x: &Tensor) -> Result<(Tensor, Tensor)> {
    crate::check::tensor(x, "x", 4, "[B,N,H,W]")?;
    Ok((x.min_keepdim(1)?, x.argmin_keepdim(1)?))
}

struct ChannelMin;
struct ChannelArgmin;
struct ChannelMinBwd;

fn dims(l: &Layout, op: &str) -> candle_core::Result<(usize, usize, usize)> {
    match l.dims() {
        &[b, n, h, w] if n >= 1 => Ok((b, n, h * w)),
        d => bail!("{op}: expected [B,N,H,W] with N >= 1, got {d:?}"),
    }
}

/// The minimum over the `n` planes of `item` (`[n, hw]`) of pixels `p0..p0 + best.len()`
/// into `best`, and the first channel holding it into `winner`: plane by plane, so that
/// the compares and selects vectorise.
#[inline(always)]
fn min_and_winner_impl<T: Real>(item: &[T], n: usize, hw: usize, p0: usize, best: &mut [T], winner: &mut [u32]) {
    let len = best.len();
    best.copy_from_slice(&item[p0..p0 + len]);
    winner.fill(0);
    for c in 1..n {
        let plane = &item[c * hw + p0..][..len];
        for ((b, w), &v) in best.iter_mut().zip(winner.iter_mut()).zip(plane) {
            let less = v < *b;
            *b = if less { v } else { *b };
            *w = if less { c as u32 } else { *w };
        }
    }
}

simd_dispatch!(
    fn min_and_winner<T>(item: &[T], n: usize, hw: usize, p0: usize, best: &mut [T], winner: &mut [u32])
        => min_and_winner_impl
);

/// Runs `f(item index, item, first pixel, out chunk)` over chunks of each item's `[1, P]`
/// output.
fn per_pixel<T: Real, U: Send>(
    x: &[T],
    (n, hw): (usize, usize),
    out: &mut [U],
    f: impl Fn(usize, &[T], usize, &mut [U]) + Sync,
) {
    out.par_chunks_mut(hw).zip(x.par_chunks(n * hw)).enumerate().for_each(|(bi, (o, item))| {
        o.par_chunks_mut(CHUNK).enumerate().for_each(|(k, oc)| f(bi, item, k * CHUNK, oc));
    });
}

impl CustomOp1 for ChannelMin {
    fn name(&self) -> &'static str {
        "channel-min"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, n, hw) = dims(l, self.name())?;
        with_real!(s, self.name(), |T| {
            let x = slice::<T>(s, l, self.name())?;
            let mut out = zeroed::<T>(b * hw);
            per_pixel(x, (n, hw), &mut out, |_, item, p0, oc| {
                min_and_winner(item, n, hw, p0, oc, &mut vec![0; oc.len()]);
            });
            let d = l.dims();
            Ok((T::to_cpu_storage_owned(out), Shape::from((d[0], 1, d[2], d[3]))))
        })
    }

    fn bwd(&self, x: &Tensor, _res: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(x.apply_op2_no_bwd(grad, &ChannelMinBwd)?))
    }
}

impl CustomOp1 for ChannelArgmin {
    fn name(&self) -> &'static str {
        "channel-argmin"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, n, hw) = dims(l, self.name())?;
        with_real!(s, self.name(), |T| {
            let x = slice::<T>(s, l, self.name())?;
            let mut out = vec![0u32; b * hw];
            per_pixel(x, (n, hw), &mut out, |_, item, p0, oc| {
                min_and_winner(item, n, hw, p0, &mut vec![T::from_f64(0.0); oc.len()], oc);
            });
            let d = l.dims();
            Ok((u32::to_cpu_storage_owned(out), Shape::from((d[0], 1, d[2], d[3]))))
        })
    }
}

impl CustomOp2 for ChannelMinBwd {
    fn name(&self) -> &'static str {
        "channel-min-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (_, n, hw) = dims(l1, self.name())?;
        let d = l1.dims();
        with_real!(s1, self.name(), |T| {
            let x = slice::<T>(s1, l1, self.name())?;
            let g = View4::<T>::new(s2, l2, [d[0], 1, d[2], d[3]], self.name())?;
            let (h, w) = (d[2], d[3]);
            let mut dx = zeroed::<T>(x.len());
            // Per item and row: the winners of the row, then the row's gradient to them.
            dx.par_chunks_mut(n * hw).zip(x.par_chunks(n * hw)).enumerate().for_each(|(bi, (di, item))| {
                let (mut g_row, mut best, mut won) =
                    (vec![T::from_f64(0.0); w], vec![T::from_f64(0.0); w], vec![0u32; w]);
                for r in 0..h {
                    g.row_into(bi, 0, r, &mut g_row);
                    min_and_winner(item, n, hw, r * w, &mut best, &mut won);
                    for (j, (&gv, &c)) in g_row.iter().zip(&won).enumerate() {
                        di[c as usize * hw + r * w + j] = gv;
                    }
                }
            });
            Ok((T::to_cpu_storage_owned(dx), l1.shape().clone()))
        })
    }
}
