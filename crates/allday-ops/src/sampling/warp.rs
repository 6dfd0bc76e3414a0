//! The fused rigid warp of the view-synthesis loss: back-projection of a depth map through
//! `K^-1`, transformation by `[M | t] = K T_{3x4}` and perspective division, per pixel:
//! `r = K^-1 [u, v, 1]`, `c = M (d r) + t`, `coords = (c_x, c_y) / (c_z + eps)`.
//!
//! `allday-geometry`'s `backproject` + `project` build it from ten candle ops over
//! `[B,3,H·W]` tensors (a pixel grid, two batched matmuls, broadcasts, a division, a
//! permute and a copy) and twice as many backward nodes, for every source and scale of a
//! step. Here it is one pass; the backward is one pass too, with the per-item sums of the
//! 3x4 and 3x3 matrix gradients accumulated in f64. `allday_geometry::warp_coords`
//! validates the arguments and keeps the composed path as its reference.

use crate::cpu::{slice, with_real};
use crate::real::Real;
use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Tensor, WithDType, bail};
use num_traits::AsPrimitive;
use rayon::prelude::*;

/// Rows per parallel task.
const ROWS: usize = 8;

/// Pixel coordinates `[B,H,W,2]` (x first) of the warp of `depth` `[B,1,H,W]` by
/// `inv_k` `[B,3,3]` and `proj` `[B,3,4]` (= `K T[:3]`), dividing by `z + eps`;
/// differentiable w.r.t. all three. Arguments must be validated and on the CPU.
pub fn warp_coords(depth: &Tensor, inv_k: &Tensor, proj: &Tensor, eps: f64) -> candle_core::Result<Tensor> {
    depth.contiguous()?.apply_op3(&inv_k.contiguous()?, &proj.contiguous()?, Warp { eps })
}

/// The old name of [`warp_coords`] (the kernels are named for what they compute; the unfused
/// version is `_composed` where one exists).
#[deprecated(since = "0.2.0", note = "renamed to `warp_coords`")]
pub fn warp_coords_fused(depth: &Tensor, inv_k: &Tensor, proj: &Tensor, eps: f64) -> candle_core::Result<Tensor> {
    warp_coords(depth, inv_k, proj, eps)
}

struct Warp {
    eps: f64,
}

fn dims(l_d: &Layout, l_k: &Layout, l_p: &Layout, op: &str) -> candle_core::Result<(usize, usize, usize)> {
    match (l_d.dims(), l_k.dims(), l_p.dims()) {
        (&[b, 1, h, w], &[bk, 3, 3], &[bp, 3, 4]) if bk == b && bp == b => Ok((b, h, w)),
        (d, k, p) => bail!("{op}: expected depth [B,1,H,W], inv_k [B,3,3], proj [B,3,4], got {d:?} {k:?} {p:?}"),
    }
}

/// One item's camera point (`d r`) and its transformed point `c` at pixel (u, v).
#[inline(always)]
fn point<T: Real>(inv_k: &[T], proj: &[T], d: T, u: T, v: T) -> ([T; 3], [T; 3], [T; 3]) {
    let r: [T; 3] = std::array::from_fn(|i| inv_k[3 * i] * u + inv_k[3 * i + 1] * v + inv_k[3 * i + 2]);
    let x = r.map(|ri| ri * d);
    let c =
        std::array::from_fn(|i| proj[4 * i] * x[0] + proj[4 * i + 1] * x[1] + proj[4 * i + 2] * x[2] + proj[4 * i + 3]);
    (r, x, c)
}

impl CustomOp3 for Warp {
    fn name(&self) -> &'static str {
        "warp-coords"
    }

    fn cpu_fwd(
        &self,
        s_d: &CpuStorage,
        l_d: &Layout,
        s_k: &CpuStorage,
        l_k: &Layout,
        s_p: &CpuStorage,
        l_p: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, h, w) = dims(l_d, l_k, l_p, self.name())?;
        with_real!(s_d, self.name(), |T| {
            let depth = slice::<T>(s_d, l_d, self.name())?;
            let inv_k = slice::<T>(s_k, l_k, self.name())?;
            let proj = slice::<T>(s_p, l_p, self.name())?;
            let eps = T::from_f64(self.eps);
            let mut out = vec![T::from_f64(0.0); b * h * w * 2];
            out.par_chunks_mut(ROWS * w * 2).enumerate().for_each(|(task, o)| {
                let first = task * ROWS; // global row index over B*H
                for (n, row) in o.chunks_mut(w * 2).enumerate() {
                    let (bi, i) = ((first + n) / h, (first + n) % h);
                    let (ik, pj) = (&inv_k[9 * bi..][..9], &proj[12 * bi..][..12]);
                    let drow = &depth[(bi * h + i) * w..][..w];
                    for (j, (xy, &d)) in row.chunks_exact_mut(2).zip(drow).enumerate() {
                        let (_, _, c) = point(ik, pj, d, T::from_f64(j as f64), T::from_f64(i as f64));
                        let z = c[2] + eps;
                        (xy[0], xy[1]) = (c[0] / z, c[1] / z);
                    }
                }
            });
            Ok((T::to_cpu_storage_owned(out), Shape::from((b, h, w, 2))))
        })
    }

    fn bwd(
        &self,
        depth: &Tensor,
        inv_k: &Tensor,
        proj: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (b, _, h, w) = depth.dims4()?;
        // A custom op takes three inputs: the two small matrices travel packed.
        let matrices = Tensor::cat(&[inv_k.flatten_all()?, proj.flatten_all()?], 0)?;
        let all = depth.apply_op3_no_bwd(&matrices, &grad.contiguous()?, &WarpBwd { eps: self.eps, b, h, w })?;
        let n = b * h * w;
        let dd = depth.track_op().then(|| all.narrow(0, 0, n)?.reshape(depth.shape())).transpose()?;
        let dk = inv_k.track_op().then(|| all.narrow(0, n, 9 * b)?.reshape(inv_k.shape())).transpose()?;
        let dp = proj.track_op().then(|| all.narrow(0, n + 9 * b, 12 * b)?.reshape(proj.shape())).transpose()?;
        Ok((dd, dk, dp))
    }
}

/// The backward: the depth, the matrices packed flat `[inv_k | proj]` and the upstream
/// gradient `[B,H,W,2]`; the output packs `[d depth | d inv_k | d proj]` flat.
struct WarpBwd {
    eps: f64,
    b: usize,
    h: usize,
    w: usize,
}

impl CustomOp3 for WarpBwd {
    fn name(&self) -> &'static str {
        "warp-coords-bwd"
    }

    fn cpu_fwd(
        &self,
        s_d: &CpuStorage,
        l_d: &Layout,
        s_m: &CpuStorage,
        l_m: &Layout,
        s_g: &CpuStorage,
        l_g: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (b, h, w) = (self.b, self.h, self.w);
        let n = b * h * w;
        if l_d.dims() != [b, 1, h, w] || l_m.dims() != [21 * b] || l_g.dims() != [b, h, w, 2] {
            bail!("{}: unexpected shapes {:?} {:?} {:?}", self.name(), l_d.dims(), l_m.dims(), l_g.dims())
        }
        with_real!(s_d, self.name(), |T| {
            let depth = slice::<T>(s_d, l_d, self.name())?;
            let g = slice::<T>(s_g, l_g, self.name())?;
            let (inv_k, proj) = slice::<T>(s_m, l_m, self.name())?.split_at(9 * b);
            let eps = T::from_f64(self.eps);
            let mut out = vec![T::from_f64(0.0); n + 21 * b];
            let (dd, _) = out.split_at_mut(n);
            // Per task: its rows' depth gradients, and its share of each item's matrix
            // gradients (inv_k then proj, 21 per item) in f64.
            let sums: Vec<Vec<f64>> = dd
                .par_chunks_mut(ROWS * w)
                .enumerate()
                .map(|(task, ddc)| {
                    let mut acc = vec![0.0f64; 21 * b];
                    let first = task * ROWS;
                    for (nr, ddrow) in ddc.chunks_mut(w).enumerate() {
                        let (bi, i) = ((first + nr) / h, (first + nr) % h);
                        let (ik, pj) = (&inv_k[9 * bi..][..9], &proj[12 * bi..][..12]);
                        let row = (bi * h + i) * w;
                        let acc = &mut acc[21 * bi..][..21];
                        for (j, ddv) in ddrow.iter_mut().enumerate() {
                            let (u, v) = (T::from_f64(j as f64), T::from_f64(i as f64));
                            let d = depth[row + j];
                            let (r, x, c) = point(ik, pj, d, u, v);
                            let z = c[2] + eps;
                            let (gx, gy) = (g[2 * (row + j)], g[2 * (row + j) + 1]);
                            let dc = [gx / z, gy / z, -(gx * c[0] + gy * c[1]) / (z * z)];
                            // dX = M^T dc; d depth = dX . r; d inv_k = d dX (x) [u, v, 1].
                            let dx: [T; 3] =
                                std::array::from_fn(|k| pj[k] * dc[0] + pj[4 + k] * dc[1] + pj[8 + k] * dc[2]);
                            *ddv = dx[0] * r[0] + dx[1] * r[1] + dx[2] * r[2];
                            let pix = [u, v, T::from_f64(1.0)];
                            for a in 0..3 {
                                let dr: f64 = (d * dx[a]).as_();
                                for (bcol, &p) in pix.iter().enumerate() {
                                    acc[3 * a + bcol] += dr * AsPrimitive::<f64>::as_(p);
                                }
                                // d proj = dc (x) [X, 1].
                                let dca: f64 = dc[a].as_();
                                for (k, &xk) in x.iter().enumerate() {
                                    acc[9 + 4 * a + k] += dca * AsPrimitive::<f64>::as_(xk);
                                }
                                acc[9 + 4 * a + 3] += dca;
                            }
                        }
                    }
                    acc
                })
                .collect();
            for bi in 0..b {
                for k in 0..21 {
                    let total: f64 = sums.iter().map(|s| s[21 * bi + k]).sum();
                    // inv_k's 9 first, then proj's 12, item by item.
                    let at = if k < 9 { n + 9 * bi + k } else { n + 9 * b + 12 * bi + (k - 9) };
                    out[at] = T::from_f64(total);
                }
            }
            Ok((T::to_cpu_storage_owned(out), Shape::from(n + 21 * b)))
        })
    }
}
