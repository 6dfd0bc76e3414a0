//! The CPU kernels of the fused convolution: tiled im2col + GEMM for the forward pass,
//! GEMM + col2im for the input gradient, and one GEMM-accumulation over the batch for the
//! weight (and bias) gradient.
//!
//! Work is cut into tiles — bands of whole output rows of one batch item — small enough
//! that a tile's patch matrix stays in the core's L2 cache. The patch matrix is never
//! built at full size (it was up to 140 MB per decoder layer), nothing but the input is
//! kept for the backward pass, and each tile's GEMM runs single-threaded while rayon runs
//! tiles in parallel; when there are too few tiles for the threads, tiles run in turn and
//! the GEMM itself is split. Operand layouts are the ones measured fastest here with
//! `gemm` 0.19 + AVX-512 on single-threaded tiles: patches `[C k k, pixels]` for the
//! forward and input gradient, patches transposed to `[pixels, C k k]` for the weight
//! gradient (`docs/benchmarks.md`).

use crate::conv::{ConvPadding, ConvSpec};
use crate::cpu::{SharedMut, threads, zeroed};
use crate::matmul::{Mat, Threads, gemm};
use crate::pad::reflect_signed;
use crate::real::Real;
use candle_core::Result;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Target number of elements of one tile's patch matrix (512 KiB of f32: well inside L2).
static TILE_ELEMS: AtomicUsize = AtomicUsize::new(128 * 1024);

/// Tiles narrower than this many pixels make the GEMM inefficient; tiles grow to reach it.
static MIN_TILE_PIXELS: AtomicUsize = AtomicUsize::new(64);

/// Sets the tile-size target (elements of a tile's patch matrix) and the least pixels of a
/// tile. Results do not depend on them; tests shrink them to exercise many-tile schedules
/// on small inputs.
#[doc(hidden)]
pub fn set_conv_tiling(elems: usize, min_pixels: usize) {
    TILE_ELEMS.store(elems.max(1), Ordering::Relaxed);
    MIN_TILE_PIXELS.store(min_pixels.max(1), Ordering::Relaxed);
}

/// Shapes of one convolution.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ConvShape {
    pub b: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub cout: usize,
    pub k: usize,
    pub spec: ConvSpec,
}

impl ConvShape {
    fn ho(&self) -> usize {
        (self.h + 2 * self.spec.padding - self.k) / self.spec.stride + 1
    }

    fn wo(&self) -> usize {
        (self.w + 2 * self.spec.padding - self.k) / self.spec.stride + 1
    }

    /// Rows of the patch matrix (= columns of the flattened weight).
    pub fn kf(&self) -> usize {
        self.c * self.k * self.k
    }
}

/// For each padded position along one axis, the source index it reads (`None` = a zero),
/// and the tiling of the output rows.
struct Geometry {
    h: usize,
    w: usize,
    ho: usize,
    wo: usize,
    /// For kernel row i and output row oh: the source row, at `i * ho + oh`.
    rows: Vec<Option<usize>>,
    /// For kernel column j and output column ow: the source column, at `j * wo + ow`.
    cols: Vec<Option<usize>>,
    /// Per kernel column j (stride 1 only): the run of output columns whose sources are
    /// consecutive in-bounds columns, `(first output column, length, first source)`.
    runs: Vec<Option<(usize, usize, usize)>>,
}

impl Geometry {
    fn new(s: &ConvShape) -> Self {
        let (k, stride, p) = (s.k, s.spec.stride, s.spec.padding as isize);
        let (ho, wo) = (s.ho(), s.wo());
        let map = |n: usize, out: usize| -> Vec<Option<usize>> {
            let mut v = Vec::with_capacity(k * out);
            for i in 0..k {
                for o in 0..out {
                    let src = (o * stride + i) as isize - p;
                    v.push(if src >= 0 && (src as usize) < n {
                        Some(src as usize)
                    } else if s.spec.mode == ConvPadding::Reflect {
                        Some(reflect_signed(src, n))
                    } else {
                        None
                    });
                }
            }
            v
        };
        let cols = map(s.w, wo);
        let runs = (0..k).map(|j| if stride == 1 { contiguous_run(&cols[j * wo..][..wo]) } else { None }).collect();
        Geometry { h: s.h, w: s.w, ho, wo, rows: map(s.h, ho), cols, runs }
    }

    /// The first and last input rows that output rows `r0..r1` read (None: only zeros).
    fn input_rows(&self, k: usize, r0: usize, r1: usize) -> Option<(usize, usize)> {
        let touched = (0..k).flat_map(|i| self.rows[i * self.ho + r0..i * self.ho + r1].iter().flatten());
        touched.fold(None, |acc, &r| Some(acc.map_or((r, r), |(lo, hi): (usize, usize)| (lo.min(r), hi.max(r)))))
    }
}

fn contiguous_run(cols: &[Option<usize>]) -> Option<(usize, usize, usize)> {
    let f = cols.iter().position(Option::is_some)?;
    let c0 = cols[f]?;
    let len = cols[f..].iter().enumerate().take_while(|(t, c)| **c == Some(c0 + t)).count();
    Some((f, len, c0))
}

/// One tile: output rows `r0..r1` of batch item `item`.
#[derive(Clone, Copy, Debug)]
struct Tile {
    item: usize,
    r0: usize,
    r1: usize,
    /// Index of the band within its item (its parity schedules the input gradient).
    band: usize,
}

/// How a convolution's output is cut into tiles and run.
struct Plan {
    tiles: Vec<Tile>,
    /// Tiles in parallel with single-threaded GEMMs (else in turn, GEMMs split).
    parallel: bool,
}

impl Plan {
    /// Bands of at least `min_rows` output rows sized to the tile target.
    fn new(s: &ConvShape, g: &Geometry, min_rows: usize) -> Self {
        let target_pixels = TILE_ELEMS.load(Ordering::Relaxed) / s.kf().max(1);
        let rows = (target_pixels / g.wo)
            .max(MIN_TILE_PIXELS.load(Ordering::Relaxed).div_ceil(g.wo))
            .max(min_rows)
            .clamp(1, g.ho);
        let bands = g.ho.div_ceil(rows);
        let tiles: Vec<Tile> = (0..s.b)
            .flat_map(|item| {
                (0..bands).map(move |band| Tile { item, r0: band * rows, r1: ((band + 1) * rows).min(g.ho), band })
            })
            .collect();
        let parallel = tiles.len() >= 2 * threads();
        Plan { tiles, parallel }
    }

    fn gemm_threads(&self) -> Threads {
        if self.parallel { Threads::One } else { Threads::All }
    }
}

impl Tile {
    fn pixels(&self, wo: usize) -> usize {
        (self.r1 - self.r0) * wo
    }
}

/// The patch matrix of one tile: row `(ci, i, j)`, column `(oh - r0, ow)` =
/// `x[ci, rows(i, oh), cols(j, ow)]`; `patches` is `[C k k, pixels]`.
fn gather_tile<T: Real>(item: &[T], s: &ConvShape, g: &Geometry, t: Tile, patches: &mut [T]) {
    let (k, wo, pt) = (s.k, g.wo, t.pixels(g.wo));
    let read = |src: &[T], d: &mut [T], cols: &[Option<usize>]| {
        for (dv, cv) in d.iter_mut().zip(cols) {
            *dv = cv.map_or(T::zero(), |c| src[c]);
        }
    };
    for ci in 0..s.c {
        let plane = &item[ci * g.h * g.w..][..g.h * g.w];
        for i in 0..k {
            for j in 0..k {
                let dst = &mut patches[((ci * k + i) * k + j) * pt..][..pt];
                let cols = &g.cols[j * wo..][..wo];
                for oh in t.r0..t.r1 {
                    let d = &mut dst[(oh - t.r0) * wo..][..wo];
                    let Some(r) = g.rows[i * g.ho + oh] else {
                        d.fill(T::zero());
                        continue;
                    };
                    let src = &plane[r * g.w..][..g.w];
                    match g.runs[j] {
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
}

/// The adjoint of [`gather_tile`] for one channel: adds the `k k` rows of `dpatches`
/// belonging to channel `ci` into `rows`, input rows `lo..` of that channel's gradient plane.
fn scatter_channel<T: Real>(
    dpatches: &[T],
    ci: usize,
    s: &ConvShape,
    g: &Geometry,
    t: Tile,
    lo: usize,
    rows: &mut [T],
) {
    let (k, wo, pt) = (s.k, g.wo, t.pixels(g.wo));
    for i in 0..k {
        for j in 0..k {
            let src = &dpatches[((ci * k + i) * k + j) * pt..][..pt];
            let cols = &g.cols[j * wo..][..wo];
            for oh in t.r0..t.r1 {
                let Some(r) = g.rows[i * g.ho + oh] else { continue };
                let dst = &mut rows[(r - lo) * g.w..][..g.w];
                let sv = &src[(oh - t.r0) * wo..][..wo];
                match g.runs[j] {
                    Some((f, len, c0)) => {
                        for (dv, gv) in dst[c0..c0 + len].iter_mut().zip(&sv[f..f + len]) {
                            *dv += *gv;
                        }
                        for (gv, cv) in sv[..f].iter().zip(&cols[..f]).chain(sv[f + len..].iter().zip(&cols[f + len..]))
                        {
                            if let Some(cc) = cv {
                                dst[*cc] += *gv;
                            }
                        }
                    }
                    None => {
                        for (gv, cv) in sv.iter().zip(cols) {
                            if let Some(cc) = cv {
                                dst[*cc] += *gv;
                            }
                        }
                    }
                }
            }
        }
    }
}

/// `y = W · patches(x) (+ bias)`: `x` `[B,C,H,W]`, `weight` `[Cout, C k k]` -> `[B,Cout,Ho,Wo]`.
pub(crate) fn forward<T: Real>(x: &[T], weight: &[T], bias: Option<&[T]>, s: &ConvShape) -> Result<Vec<T>> {
    let g = Geometry::new(s);
    let plan = Plan::new(s, &g, 1);
    let (kf, p) = (s.kf(), g.ho * g.wo);
    let mut out = zeroed::<T>(s.b * s.cout * p);
    let shared = SharedMut::new(&mut out);
    let w = Mat::rows(weight, s.cout, kf, kf);
    let run = |bufs: &mut (Vec<T>, Vec<T>), t: &Tile| -> Result<()> {
        let pt = t.pixels(g.wo);
        let (patches, y) = bufs;
        patches.resize(kf * pt, T::zero());
        y.resize(s.cout * pt, T::zero());
        gather_tile(&x[t.item * s.c * s.h * s.w..][..s.c * s.h * s.w], s, &g, *t, patches);
        if let Some(bias) = bias {
            for (row, &bv) in y.chunks_mut(pt).zip(bias) {
                row.fill(bv);
            }
        }
        gemm(y, pt, w, Mat::rows(patches, kf, pt, pt), bias.is_some(), plan.gemm_threads())?;
        for (co, row) in y.chunks(pt).enumerate() {
            // SAFETY: tiles cover disjoint (item, output row) ranges, so the segments of
            // live tasks never overlap.
            #[allow(unsafe_code)]
            let dst = unsafe { shared.segment((t.item * s.cout + co) * p + t.r0 * g.wo, pt)? };
            dst.copy_from_slice(row);
        }
        Ok(())
    };
    if plan.parallel {
        plan.tiles.par_iter().try_for_each_init(|| (Vec::new(), Vec::new()), run)?;
    } else {
        let mut bufs = (Vec::new(), Vec::new());
        plan.tiles.iter().try_for_each(|t| run(&mut bufs, t))?;
    }
    Ok(out)
}

/// `dx = col2im(Wᵀ · dy)`: `weight` `[Cout, C k k]`, `dy` `[B,Cout,Ho,Wo]` -> `[B,C,H,W]`.
pub(crate) fn input_grad<T: Real>(weight: &[T], dy: &[T], s: &ConvShape) -> Result<Vec<T>> {
    let g = Geometry::new(s);
    // Bands of same parity must touch disjoint input rows: a band at least k / stride
    // rows high guarantees it for every band but the last, and the check below for all.
    let plan = Plan::new(s, &g, s.k.div_ceil(s.spec.stride));
    let (kf, p, hw) = (s.kf(), g.ho * g.wo, s.h * s.w);
    let mut dx = zeroed::<T>(s.b * s.c * hw);
    let shared = SharedMut::new(&mut dx);
    let wt = Mat::rows(weight, s.cout, kf, kf).t();
    let run = |dpatches: &mut Vec<T>, t: &Tile| -> Result<()> {
        let pt = t.pixels(g.wo);
        dpatches.resize(kf * pt, T::zero());
        let dyt = Mat::rows(&dy[t.item * s.cout * p + t.r0 * g.wo..], s.cout, pt, p);
        gemm(dpatches, pt, wt, dyt, false, plan.gemm_threads())?;
        let Some((lo, hi)) = g.input_rows(s.k, t.r0, t.r1) else { return Ok(()) };
        for ci in 0..s.c {
            // SAFETY: tasks running at the same time are bands of the same parity, whose
            // input rows are disjoint (checked in `disjoint_parities`), or of different items.
            #[allow(unsafe_code)]
            let rows = unsafe { shared.segment((t.item * s.c + ci) * hw + lo * s.w, (hi + 1 - lo) * s.w)? };
            scatter_channel(dpatches, ci, s, &g, *t, lo, rows);
        }
        Ok(())
    };
    if plan.parallel && disjoint_parities(&plan.tiles, &g, s.k) {
        for parity in 0..2 {
            plan.tiles.par_iter().filter(|t| t.band % 2 == parity).try_for_each_init(Vec::new, run)?;
        }
    } else {
        let mut buf = Vec::new();
        plan.tiles.iter().try_for_each(|t| run(&mut buf, t))?;
    }
    Ok(dx)
}

/// Whether, within each item, bands two apart read disjoint input rows (then all bands of
/// one parity do, their row ranges being increasing).
fn disjoint_parities(tiles: &[Tile], g: &Geometry, k: usize) -> bool {
    tiles.windows(3).all(|w| {
        w[0].item != w[2].item
            || match (g.input_rows(k, w[0].r0, w[0].r1), g.input_rows(k, w[2].r0, w[2].r1)) {
                (Some((_, hi)), Some((lo, _))) => hi < lo,
                _ => true,
            }
    })
}

/// Output channels from which the weight gradient is accumulated transposed (`dWᵀ =
/// patches · dyᵀ`, no transposed copy of the patches); below it, the patches are
/// transposed and `dW = dy · patchesᵀ` is faster (measured with `gemm` 0.19 on tiles:
/// 157-174 vs 115-143 GFLOP/s at 64-256 channels, 89 vs 171 at 16).
const TRANSPOSED_WGRAD_MIN_COUT: usize = 32;

/// `[dW | db] = Σ_tiles dy_tile · patches_tileᵀ` (and the bias gradient `Σ dy`):
/// `x` `[B,C,H,W]`, `dy` `[B,Cout,Ho,Wo]` -> `[Cout, C k k (+1)]`.
pub(crate) fn weight_grad<T: Real>(x: &[T], dy: &[T], s: &ConvShape, with_bias: bool) -> Result<Vec<T>> {
    let g = Geometry::new(s);
    let plan = Plan::new(s, &g, 1);
    let (kf, p) = (s.kf(), g.ho * g.wo);
    let transposed = s.cout >= TRANSPOSED_WGRAD_MIN_COUT;
    let chunks = if plan.parallel { threads().min(plan.tiles.len()) } else { 1 };
    let per_chunk = plan.tiles.len().div_ceil(chunks);
    // Per chunk of tiles: dW (`[Cout, kf]`, or `[kf, Cout]` when `transposed`) and db.
    let partial = |tiles: &[Tile]| -> Result<(Vec<T>, Vec<T>)> {
        let (mut dw, mut db) = (zeroed::<T>(s.cout * kf), zeroed::<T>(s.cout));
        let (mut patches, mut patches_t) = (Vec::new(), Vec::new());
        for t in tiles {
            let pt = t.pixels(g.wo);
            patches.resize(kf * pt, T::zero());
            gather_tile(&x[t.item * s.c * s.h * s.w..][..s.c * s.h * s.w], s, &g, *t, &mut patches);
            let dyt = Mat::rows(&dy[t.item * s.cout * p + t.r0 * g.wo..], s.cout, pt, p);
            if transposed {
                gemm(&mut dw, s.cout, Mat::rows(&patches, kf, pt, pt), dyt.t(), true, plan.gemm_threads())?;
            } else {
                patches_t.resize(kf * pt, T::zero());
                transpose(&patches, kf, pt, &mut patches_t);
                gemm(&mut dw, kf, dyt, Mat::rows(&patches_t, pt, kf, kf), true, plan.gemm_threads())?;
            }
            if with_bias {
                for (co, acc) in db.iter_mut().enumerate() {
                    *acc += dy[(t.item * s.cout + co) * p + t.r0 * g.wo..][..pt].iter().copied().sum::<T>();
                }
            }
        }
        Ok((dw, db))
    };
    let mut parts = plan.tiles.par_chunks(per_chunk.max(1)).map(partial).collect::<Result<Vec<_>>>()?.into_iter();
    let Some((mut dw, mut db)) = parts.next() else { return Ok(zeroed(s.cout * (kf + usize::from(with_bias)))) };
    for (dw_part, db_part) in parts {
        dw.par_chunks_mut(4096).zip(dw_part.par_chunks(4096)).for_each(|(a, b)| {
            for (x, y) in a.iter_mut().zip(b) {
                *x += *y;
            }
        });
        for (x, y) in db.iter_mut().zip(&db_part) {
            *x += *y;
        }
    }
    if transposed {
        let mut t = zeroed::<T>(s.cout * kf);
        transpose(&dw, kf, s.cout, &mut t);
        dw = t;
    }
    if !with_bias {
        return Ok(dw);
    }
    let mut out = Vec::with_capacity(s.cout * (kf + 1));
    for (row, b) in dw.chunks(kf).zip(&db) {
        out.extend_from_slice(row);
        out.push(*b);
    }
    Ok(out)
}

/// `dst[c][r] = src[r][c]` for a `rows x cols` row-major `src`, in cache-sized blocks.
fn transpose<T: Real>(src: &[T], rows: usize, cols: usize, dst: &mut [T]) {
    const B: usize = 16;
    for r0 in (0..rows).step_by(B) {
        for c0 in (0..cols).step_by(B) {
            for r in r0..(r0 + B).min(rows) {
                for c in c0..(c0 + B).min(cols) {
                    dst[c * rows + r] = src[r * cols + c];
                }
            }
        }
    }
}
