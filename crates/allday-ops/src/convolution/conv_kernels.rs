//! The CPU kernels of the fused convolution: tiled im2col + GEMM for the forward pass,
//! GEMM + col2im for the input gradient, and GEMM accumulation over the batch for the
//! weight (and bias) gradient.
//!
//! Work is cut into tiles — bands of whole output rows of one batch item, or several whole
//! items when one item's output is too small for an efficient GEMM — small enough that a
//! tile's patch matrix stays in the core's L2 cache. The patch matrix is never built at
//! full size (it was up to 140 MB per decoder layer) and nothing but the input is kept for
//! the backward pass. With many tiles, each tile's GEMM runs single-threaded while rayon
//! runs tiles in parallel; with few, tiles run in turn and each is split across the
//! threads by channel or row blocks (`gemm`'s own threading measured slower). Operand
//! layouts are the ones measured fastest here with `gemm` 0.19 + AVX-512 on
//! single-threaded tiles: patches `[C k k, pixels]` for the forward and input gradient
//! (the input gradient's pixel-major `[pixels, C k k]` where the weight is far larger than
//! L2), `dWᵀ = patches · dyᵀ` for the weight gradient (`docs/benchmarks.md`).

use crate::activation::elu_in_place;
use crate::conv::{ConvPadding, ConvSpec};
use crate::conv_direct;
use crate::cpu::{SharedMut, simd_dispatch, threads, zeroed};
use crate::matmul::{Mat, MatMut, gemm};
use crate::pad::reflect_signed;
use crate::policy::{KernelPolicy, PatchGradLayout};
use crate::real::{Real, as_f32, from_f32_vec};
use candle_core::Result;
use rayon::prelude::*;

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
    /// Per kernel column j: the run of output columns whose sources are in-bounds columns
    /// `stride` apart, `(first output column, length, first source)`.
    runs: Vec<Option<(usize, usize, usize)>>,
    /// Step between the sources of neighbouring output columns.
    stride: usize,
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
        let runs = (0..k).map(|j| interior_run(j, stride, s.spec.padding, s.w, wo)).collect();
        Geometry { h: s.h, w: s.w, ho, wo, rows: map(s.h, ho), cols, runs, stride }
    }

    /// The first and last input rows that output rows `r0..r1` read (None: only zeros).
    fn input_rows(&self, k: usize, r0: usize, r1: usize) -> Option<(usize, usize)> {
        let touched = (0..k).flat_map(|i| self.rows[i * self.ho + r0..i * self.ho + r1].iter().flatten());
        touched.fold(None, |acc, &r| Some(acc.map_or((r, r), |(lo, hi): (usize, usize)| (lo.min(r), hi.max(r)))))
    }
}

/// For kernel column `j`: the output columns whose source `ow * stride + j - padding` is
/// inside the row, `(first output column, length, first source)` — the interior, where the
/// gather is a (strided) copy instead of a per-column lookup of a padded position. Derived
/// from the geometry, not from the lookup table, because reflection makes the padded
/// columns' sources in-bounds too (a run found by scanning the table stopped after one
/// column for every reflection-padded convolution's first kernel column).
fn interior_run(j: usize, stride: usize, padding: usize, w: usize, wo: usize) -> Option<(usize, usize, usize)> {
    let first = padding.saturating_sub(j).div_ceil(stride);
    // The last output column whose source is below w: ow * stride + j - padding <= w - 1.
    let last = ((w - 1 + padding).checked_sub(j)? / stride).min(wo.checked_sub(1)?);
    (first <= last).then(|| (first, last + 1 - first, first * stride + j - padding))
}

/// One tile: output rows `r0..r1` of batch items `i0..i1` — a band of one item, or whole
/// items when an item's output is too small for an efficient GEMM on its own. Its patch
/// matrix has one column per pixel, item after item.
#[derive(Clone, Copy, Debug)]
struct Tile {
    i0: usize,
    i1: usize,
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
    /// Bands of at least `min_rows` output rows sized to the tile target; items whose
    /// whole output is under the least tile width are grouped into one tile.
    fn new(s: &ConvShape, g: &Geometry, min_rows: usize) -> Self {
        Self::with_target(s, g, min_rows, 1)
    }

    /// As [`Plan::new`] with the tile target `scale` times larger (for work split across
    /// threads within a tile).
    fn with_target(s: &ConvShape, g: &Geometry, min_rows: usize, scale: usize) -> Self {
        // The tile target (elements of a tile's patch matrix; 128 Ki f32 is 512 KiB, well
        // inside L2) and the least pixels of a tile (narrower tiles make the GEMM
        // inefficient); results do not depend on them, tests shrink them to exercise
        // many-tile schedules on small inputs.
        let tiling = KernelPolicy::current().conv_tiling;
        let target_pixels = scale * tiling.elems.max(1) / s.kf().max(1);
        let min_pixels = tiling.min_pixels.max(1);
        let rows = (target_pixels / g.wo).max(min_pixels.div_ceil(g.wo)).max(min_rows).clamp(1, g.ho);
        let tiles: Vec<Tile> = if rows == g.ho {
            let per_item = g.ho * g.wo;
            let group = target_pixels.max(min_pixels).div_ceil(per_item).clamp(1, s.b.max(1));
            // As many tiles as that needs, items spread evenly over them.
            let group = s.b.div_ceil(s.b.div_ceil(group).max(1)).max(1);
            (0..s.b.div_ceil(group))
                .map(|t| Tile { i0: t * group, i1: ((t + 1) * group).min(s.b), r0: 0, r1: g.ho, band: 0 })
                .collect()
        } else {
            let bands = g.ho.div_ceil(rows);
            (0..s.b)
                .flat_map(|item| {
                    (0..bands).map(move |band| Tile {
                        i0: item,
                        i1: item + 1,
                        r0: band * rows,
                        r1: ((band + 1) * rows).min(g.ho),
                        band,
                    })
                })
                .collect()
        };
        let parallel = tiles.len() >= 2 * threads();
        Plan { tiles, parallel }
    }
}

impl Tile {
    /// Pixels of one item's part of the tile.
    fn item_pixels(&self, wo: usize) -> usize {
        (self.r1 - self.r0) * wo
    }

    fn pixels(&self, wo: usize) -> usize {
        (self.i1 - self.i0) * self.item_pixels(wo)
    }

    /// `(item, first column of its pixels in the tile's matrices)`.
    fn items(&self, wo: usize) -> impl Iterator<Item = (usize, usize)> {
        let seg = self.item_pixels(wo);
        (self.i0..self.i1).map(move |it| (it, (it - self.i0) * seg))
    }
}

/// The tile's part of `dy` `[B, Cout, P]` as a `[Cout, pixels]` matrix: a view of `dy` for
/// a one-item tile, else copied into `buf`.
fn dy_tile<'a, T: Real>(dy: &'a [T], s: &ConvShape, g: &Geometry, t: &Tile, buf: &'a mut Vec<T>) -> Mat<'a, T> {
    let (p, pt, seg) = (g.ho * g.wo, t.pixels(g.wo), t.item_pixels(g.wo));
    if t.i1 - t.i0 == 1 {
        return Mat::rows(&dy[t.i0 * s.cout * p + t.r0 * g.wo..], s.cout, pt, p);
    }
    buf.clear();
    for co in 0..s.cout {
        for (it, _) in t.items(g.wo) {
            buf.extend_from_slice(&dy[(it * s.cout + co) * p + t.r0 * g.wo..][..seg]);
        }
    }
    Mat::rows(buf, s.cout, pt, pt)
}

/// Rows `first..first + dst.len() / pixels` of a tile's patch matrix: row `(ci, i, j)`,
/// column `(item, oh - r0, ow)` = `x[item, ci, rows(i, oh), cols(j, ow)]`; `x` is
/// `[B,C,H,W]`, the whole matrix `[C k k, pixels]`. Rows are independent, so threads can
/// gather disjoint row blocks of one tile.
#[inline(always)]
fn gather_rows_impl<T: Real>(x: &[T], s: &ConvShape, g: &Geometry, t: Tile, first: usize, dst: &mut [T]) {
    let (k, wo, pt, seg) = (s.k, g.wo, t.pixels(g.wo), t.item_pixels(g.wo));
    let read = |src: &[T], d: &mut [T], cols: &[Option<usize>]| {
        for (dv, cv) in d.iter_mut().zip(cols) {
            *dv = cv.map_or(T::zero(), |c| src[c]);
        }
    };
    for (n, row) in dst.chunks_mut(pt).enumerate() {
        let r = first + n;
        let (ci, i, j) = (r / (k * k), r / k % k, r % k);
        let cols = &g.cols[j * wo..][..wo];
        for (item, col0) in t.items(wo) {
            let plane = &x[(item * s.c + ci) * g.h * g.w..][..g.h * g.w];
            let out = &mut row[col0..][..seg];
            for oh in t.r0..t.r1 {
                let d = &mut out[(oh - t.r0) * wo..][..wo];
                let Some(r) = g.rows[i * g.ho + oh] else {
                    d.fill(T::zero());
                    continue;
                };
                let src = &plane[r * g.w..][..g.w];
                match g.runs[j] {
                    Some((f, len, c0)) => {
                        read(src, &mut d[..f], &cols[..f]);
                        match g.stride {
                            1 => d[f..f + len].copy_from_slice(&src[c0..c0 + len]),
                            // The even elements of pairs (a de-interleave, which vectorises;
                            // `step_by` does not); the last one alone, as its pair may end
                            // past the row.
                            2 => {
                                let (body, last) = d[f..f + len].split_at_mut(len - 1);
                                for (dv, pair) in body.iter_mut().zip(src[c0..].chunks_exact(2)) {
                                    *dv = pair[0];
                                }
                                last[0] = src[c0 + 2 * (len - 1)];
                            }
                            _ => {
                                for (dv, sv) in d[f..f + len].iter_mut().zip(src[c0..].iter().step_by(g.stride)) {
                                    *dv = *sv;
                                }
                            }
                        }
                        read(src, &mut d[f + len..], &cols[f + len..]);
                    }
                    None => read(src, d, cols),
                }
            }
        }
    }
}

/// The adjoint of [`gather_rows`] for one channel of one item: adds `rows_of_channel`, the
/// `k k` rows of a tile's patch gradient belonging to one channel, from the item's first
/// column `col0`, into `dst`, input rows `lo..` of that channel's gradient plane.
#[inline(always)]
fn scatter_channel_impl<T: Real>(
    rows_of_channel: &[T],
    col0: usize,
    s: &ConvShape,
    g: &Geometry,
    t: Tile,
    lo: usize,
    dst: &mut [T],
) {
    let (k, wo, pt) = (s.k, g.wo, t.pixels(g.wo));
    for i in 0..k {
        for j in 0..k {
            let src = &rows_of_channel[(i * k + j) * pt + col0..][..t.item_pixels(wo)];
            let cols = &g.cols[j * wo..][..wo];
            for oh in t.r0..t.r1 {
                let Some(r) = g.rows[i * g.ho + oh] else { continue };
                let drow = &mut dst[(r - lo) * g.w..][..g.w];
                let sv = &src[(oh - t.r0) * wo..][..wo];
                match g.runs[j] {
                    Some((f, len, c0)) => {
                        // Strides 1 and 2 as plain slice zips: `step_by` keeps this loop
                        // scalar. At stride 2 the even elements of pairs, the last alone
                        // (its pair may end past the row).
                        match g.stride {
                            1 => {
                                for (dv, gv) in drow[c0..c0 + len].iter_mut().zip(&sv[f..f + len]) {
                                    *dv += *gv;
                                }
                            }
                            2 => {
                                for (pair, gv) in drow[c0..].chunks_exact_mut(2).zip(&sv[f..f + len - 1]) {
                                    pair[0] += *gv;
                                }
                                drow[c0 + 2 * (len - 1)] += sv[f + len - 1];
                            }
                            _ => {
                                for (dv, gv) in drow[c0..].iter_mut().step_by(g.stride).zip(&sv[f..f + len]) {
                                    *dv += *gv;
                                }
                            }
                        }
                        for (gv, cv) in sv[..f].iter().zip(&cols[..f]).chain(sv[f + len..].iter().zip(&cols[f + len..]))
                        {
                            if let Some(cc) = cv {
                                drow[*cc] += *gv;
                            }
                        }
                    }
                    None => {
                        for (gv, cv) in sv.iter().zip(cols) {
                            if let Some(cc) = cv {
                                drow[*cc] += *gv;
                            }
                        }
                    }
                }
            }
        }
    }
}

simd_dispatch!(fn gather_rows<T>(x: &[T], s: &ConvShape, g: &Geometry, t: Tile, first: usize, dst: &mut [T]) => gather_rows_impl);
simd_dispatch!(
    fn scatter_channel<T>(rows: &[T], col0: usize, s: &ConvShape, g: &Geometry, t: Tile, lo: usize, dst: &mut [T])
        => scatter_channel_impl
);

/// Splits `0..n` into `threads()` near-equal contiguous blocks of whole `unit`s (at least one
/// unit each): the work split of a tile across threads.
fn blocks(n: usize, unit: usize) -> Vec<std::ops::Range<usize>> {
    let units = n / unit.max(1);
    let per = units.div_ceil(threads()).max(1) * unit.max(1);
    (0..n).step_by(per.max(1)).map(|a| a..(a + per).min(n)).collect()
}

/// Copies the `[Cout, pixels]` output rows `co0..` of a tile into `out` `[B, Cout, P]`.
fn write_tile<T: Real>(
    y: &[T],
    co0: usize,
    s: &ConvShape,
    g: &Geometry,
    t: &Tile,
    out: &SharedMut<'_, T>,
) -> Result<()> {
    let (p, pt, seg) = (g.ho * g.wo, t.pixels(g.wo), t.item_pixels(g.wo));
    for (n, row) in y.chunks(pt).enumerate() {
        for (item, col0) in t.items(g.wo) {
            // SAFETY: tiles cover disjoint (item, output row) ranges and, within a tile,
            // callers write disjoint channel blocks, so live segments never overlap.
            #[allow(unsafe_code)]
            let dst = unsafe { out.segment((item * s.cout + co0 + n) * p + t.r0 * g.wo, seg)? };
            dst.copy_from_slice(&row[col0..][..seg]);
        }
    }
    Ok(())
}

/// `y = W · patches(x) (+ bias)`: `x` `[B,C,H,W]`, `weight` `[Cout, C k k]` -> `[B,Cout,Ho,Wo]`.
///
/// Many tiles: tiles in parallel. Few: tiles in turn, each gathered by row blocks in
/// parallel and multiplied by output-channel blocks in parallel (single-threaded GEMMs:
/// `gemm`'s own threading measured slower on these shapes).
/// With `elu = Some(alpha)`, ELU(alpha) is applied to each output tile before it is written.
pub(crate) fn forward<T: Real>(
    x: &[T],
    weight: &[T],
    bias: Option<&[T]>,
    elu: Option<T>,
    s: &ConvShape,
) -> Result<Vec<T>> {
    if let Some(y) = direct_f32(conv_direct::Pass::Forward, s, || {
        let elu = elu.map(|a| num_traits::AsPrimitive::<f64>::as_(a) as f32);
        // `bias.and_then(as_f32)` keeps a bias: `T` is f32 here.
        Some(conv_direct::forward(as_f32(x)?, as_f32(weight)?, bias.and_then(as_f32), elu, s))
    }) {
        return y;
    }
    let g = Geometry::new(s);
    let plan = Plan::new(s, &g, 1);
    let (kf, p) = (s.kf(), g.ho * g.wo);
    let mut out = zeroed::<T>(s.b * s.cout * p);
    let shared = SharedMut::new(&mut out);
    let w = Mat::rows(weight, s.cout, kf, kf);
    // Output channels `co` of a tile whose patches are gathered. A one-item tile's product
    // is written straight into the output rows (row stride P); a several-item tile's goes
    // through `y` `[co.len(), pt]` and is copied out item by item.
    let multiply = |y: &mut Vec<T>, patches: &[T], t: &Tile, co: std::ops::Range<usize>| -> Result<()> {
        let pt = t.pixels(g.wo);
        if t.i1 - t.i0 == 1 {
            let start = (t.i0 * s.cout + co.start) * p + t.r0 * g.wo;
            // SAFETY: tiles cover disjoint (item, output row) ranges and, within a tile,
            // callers write disjoint channel blocks; here one row segment is alive at a
            // time, and none while the product runs.
            #[allow(unsafe_code)]
            let row = |n: usize| unsafe { shared.segment(start + n * p, pt) };
            if let Some(bias) = bias {
                for n in 0..co.len() {
                    row(n)?.fill(bias[co.start + n]);
                }
            }
            // SAFETY: as above.
            #[allow(unsafe_code)]
            let dst = unsafe { MatMut::shared(&shared, start, co.len(), pt, p, 1)? };
            gemm(dst, w.row_block(co.start, co.len()), Mat::rows(patches, kf, pt, pt), bias.is_some())?;
            if let Some(alpha) = elu {
                for n in 0..co.len() {
                    elu_in_place(row(n)?, alpha);
                }
            }
            return Ok(());
        }
        y.resize(co.len() * pt, T::zero());
        if let Some(bias) = bias {
            for (row, &bv) in y.chunks_mut(pt).zip(&bias[co.clone()]) {
                row.fill(bv);
            }
        }
        let dst = MatMut::rows(y, co.len(), pt, pt)?;
        gemm(dst, w.row_block(co.start, co.len()), Mat::rows(patches, kf, pt, pt), bias.is_some())?;
        if let Some(alpha) = elu {
            elu_in_place(y, alpha);
        }
        write_tile(y, co.start, s, &g, t, &shared)
    };
    if plan.parallel {
        plan.tiles.par_iter().try_for_each_init(
            || (Vec::new(), Vec::new()),
            |(patches, y), t| {
                patches.resize(kf * t.pixels(g.wo), T::zero());
                gather_rows(x, s, &g, *t, 0, patches);
                multiply(y, patches, t, 0..s.cout)
            },
        )?;
    } else {
        let mut patches = Vec::new();
        for t in &plan.tiles {
            let pt = t.pixels(g.wo);
            patches.resize(kf * pt, T::zero());
            let rows = blocks(kf, 1);
            let per = rows.first().map_or(1, |r| r.len()) * pt;
            patches.par_chunks_mut(per).zip(&rows).for_each(|(d, r)| gather_rows(x, s, &g, *t, r.start, d));
            blocks(s.cout, 1).into_par_iter().try_for_each_init(Vec::new, |y, co| multiply(y, &patches, t, co))?;
        }
    }
    Ok(out)
}

/// `dx = col2im(Wᵀ · dy)`: `weight` `[Cout, C k k]`, `dy` `[B,Cout,Ho,Wo]` -> `[B,C,H,W]`.
///
/// Many tiles: tiles in parallel, in two phases of bands whose input rows are disjoint.
/// Few: tiles in turn, each split into input-channel blocks across threads (a channel's
/// gradient is written by one thread).
pub(crate) fn input_grad<T: Real>(weight: &[T], dy: &[T], s: &ConvShape) -> Result<Vec<T>> {
    if let Some(dx) =
        direct_f32(conv_direct::Pass::InputGrad, s, || Some(conv_direct::input_grad(as_f32(weight)?, as_f32(dy)?, s)))
    {
        return dx;
    }
    let g = Geometry::new(s);
    // Bands of same parity must touch disjoint input rows: a band at least k / stride
    // rows high guarantees it for every band but the last, and the check below for all.
    let plan = Plan::new(s, &g, s.k.div_ceil(s.spec.stride));
    let (kf, kk, hw) = (s.kf(), s.k * s.k, s.h * s.w);
    let mut dx = zeroed::<T>(s.b * s.c * hw);
    let shared = SharedMut::new(&mut dx);
    let wt = Mat::rows(weight, s.cout, kf, kf).t();
    let pixel_major = pixel_major_patch_grad(s);
    // Input channels `ch` of a tile, from its `[Cout, pt]` upstream gradient `dyt`.
    let channels = |bufs: &mut PatchGradBufs<T>, dyt: Mat<'_, T>, t: &Tile, ch: std::ops::Range<usize>| -> Result<()> {
        let (pt, n_rows) = (t.pixels(g.wo), ch.len() * kk);
        bufs.product.resize(n_rows * pt, T::zero());
        if pixel_major {
            // `dpatchesᵀ [pt, ch k k] = dytᵀ · W[:, ch k k]`, reading the weight by rows.
            let dst = MatMut::rows(&mut bufs.product, pt, n_rows, n_rows)?;
            gemm(dst, dyt.t(), Mat::rows(&weight[ch.start * kk..], s.cout, n_rows, kf), false)?;
        } else {
            let dst = MatMut::rows(&mut bufs.product, n_rows, pt, pt)?;
            gemm(dst, wt.row_block(ch.start * kk, ch.len() * kk), dyt, false)?;
        }
        let Some((lo, hi)) = g.input_rows(s.k, t.r0, t.r1) else { return Ok(()) };
        for (n, ci) in ch.clone().enumerate() {
            let rows_of_channel = if pixel_major {
                bufs.channel.resize(kk * pt, T::zero());
                transpose_columns(&bufs.product, n_rows, n * kk, kk, &mut bufs.channel);
                &bufs.channel[..]
            } else {
                &bufs.product[n * kk * pt..][..kk * pt]
            };
            for (item, col0) in t.items(g.wo) {
                // SAFETY: tasks running at the same time are bands of the same parity, whose
                // input rows are disjoint (checked in `disjoint_parities`), tiles of
                // different items, or disjoint channel blocks of one tile.
                #[allow(unsafe_code)]
                let rows = unsafe { shared.segment((item * s.c + ci) * hw + lo * s.w, (hi + 1 - lo) * s.w)? };
                scatter_channel(rows_of_channel, col0, s, &g, *t, lo, rows);
            }
        }
        Ok(())
    };
    if plan.parallel && disjoint_parities(&plan.tiles, &g, s.k) {
        for parity in 0..2 {
            plan.tiles.par_iter().filter(|t| t.band % 2 == parity).try_for_each_init(
                || (PatchGradBufs::default(), Vec::new()),
                |(bufs, dy_buf), t| channels(bufs, dy_tile(dy, s, &g, t, dy_buf), t, 0..s.c),
            )?;
        }
    } else {
        let mut dy_buf = Vec::new();
        for t in &plan.tiles {
            let dyt = dy_tile(dy, s, &g, t, &mut dy_buf);
            blocks(s.c, 1)
                .into_par_iter()
                .try_for_each_init(PatchGradBufs::default, |bufs, ch| channels(bufs, dyt, t, ch))?;
        }
    }
    Ok(dx)
}

/// One task's scratch for a tile's patch gradient: the GEMM's product and, when that is
/// pixel-major, one channel's `k k` rows of it transposed to channel-major.
struct PatchGradBufs<T> {
    product: Vec<T>,
    channel: Vec<T>,
}

impl<T> Default for PatchGradBufs<T> {
    fn default() -> Self {
        PatchGradBufs { product: Vec::new(), channel: Vec::new() }
    }
}

/// Whether the input gradient's GEMM writes the patch gradient pixel-major (`[pt, C k k]`,
/// reading the weight `[Cout, C k k]` by rows) rather than channel-major (`[C k k, pt]`,
/// reading it by columns). Channel-major feeds the scatter directly; pixel-major costs a
/// transpose per channel, and measured 1.3-1.7x faster where the weight is several times
/// L2 (ResNet's layer-4 3x3, 9.4 MB) and no faster, or slower, below (docs/benchmarks.md).
fn pixel_major_patch_grad(s: &ConvShape) -> bool {
    match KernelPolicy::current().patch_grad_layout {
        PatchGradLayout::Measured => s.cout * s.kf() >= PIXEL_MAJOR_FROM_WEIGHT_ELEMS,
        PatchGradLayout::PixelMajor => true,
        PatchGradLayout::ChannelMajor => false,
    }
}

/// Weight size (elements, 8 MiB of f32) from which [`pixel_major_patch_grad`] holds.
const PIXEL_MAJOR_FROM_WEIGHT_ELEMS: usize = 1 << 21;

/// Copies columns `first..first + n` of the row-major `[rows, cols]` matrix `m` into
/// `dst` as `n` rows of `rows` (a transpose of that column block).
fn transpose_columns<T: Real>(m: &[T], cols: usize, first: usize, n: usize, dst: &mut [T]) {
    let rows = m.len() / cols.max(1);
    for (r, src) in m.chunks_exact(cols).enumerate() {
        for (j, v) in src[first..first + n].iter().enumerate() {
            dst[j * rows + r] = *v;
        }
    }
}

/// The direct kernel's result, as `Vec<T>`, when it runs `pass` of `s` (then `T` is f32
/// and `run`, which casts its operands, returns `Some`).
fn direct_f32<T: Real>(
    pass: conv_direct::Pass,
    s: &ConvShape,
    run: impl FnOnce() -> Option<Result<Vec<f32>>>,
) -> Option<Result<Vec<T>>> {
    if !conv_direct::applies::<T>(s, pass) {
        return None;
    }
    Some(run()?.and_then(|v| from_f32_vec(v).ok_or_else(|| candle_core::Error::Msg("direct conv on a non-f32".into()))))
}

/// Whether, within each item, bands two apart read disjoint input rows (then all bands of
/// one parity do, their row ranges being increasing).
fn disjoint_parities(tiles: &[Tile], g: &Geometry, k: usize) -> bool {
    tiles.windows(3).all(|w| {
        w[0].i0 != w[2].i0
            || match (g.input_rows(k, w[0].r0, w[0].r1), g.input_rows(k, w[2].r0, w[2].r1)) {
                (Some((_, hi)), Some((lo, _))) => hi < lo,
                _ => true,
            }
    })
}

/// `dW = Σ_tiles dy_tile · patches_tileᵀ` and the bias gradient `db = Σ dy`: `x`
/// `[B,C,H,W]`, `dy` `[B,Cout,Ho,Wo]` -> `[Cout · C k k]` (`dW`, row-major) followed by
/// `[Cout]` (`db`) when `with_bias`.
///
/// Computed transposed, `dWᵀ [C k k, Cout] += patches · dyᵀ`. Many tiles: each thread
/// accumulates its share of the tiles into its own row-major `dWᵀ` (the operand layout
/// measured fastest), and one pass adds the partial sums and transposes them (cheap while
/// `dW` is small, as it is where there are many tiles). Few tiles: tiles in turn, each
/// tile's patch rows split in blocks across threads; a thread gathers only its rows and
/// owns the matching rows of `dWᵀ`, written straight into `dW`'s column-major view, so
/// nothing is reduced or transposed.
pub(crate) fn weight_grad<T: Real>(x: &[T], dy: &[T], s: &ConvShape, with_bias: bool) -> Result<Vec<T>> {
    let g = Geometry::new(s);
    let kf = s.kf();
    let plan = Plan::new(s, &g, 1);
    let nb = if with_bias { s.cout } else { 0 };
    if plan.parallel {
        let per_thread = plan.tiles.len().div_ceil(threads());
        let partials = plan
            .tiles
            .par_chunks(per_thread)
            .map(|tiles| -> Result<(Vec<T>, Vec<T>)> {
                let (mut dwt, mut db) = (zeroed::<T>(kf * s.cout), zeroed::<T>(nb));
                let (mut patches, mut dy_buf) = (Vec::new(), Vec::new());
                for t in tiles {
                    let pt = t.pixels(g.wo);
                    patches.resize(kf * pt, T::zero());
                    gather_rows(x, s, &g, *t, 0, &mut patches);
                    let dyt = dy_tile(dy, s, &g, t, &mut dy_buf);
                    bias_grad(&mut db, dyt, pt);
                    let dst = MatMut::rows(&mut dwt, kf, s.cout, s.cout)?;
                    gemm(dst, Mat::rows(&patches, kf, pt, pt), dyt.t(), true)?;
                }
                Ok((dwt, db))
            })
            .collect::<Result<Vec<_>>>()?;
        let mut out = zeroed::<T>(s.cout * kf + nb);
        let (dw, db) = out.split_at_mut(s.cout * kf);
        let parts: Vec<&[T]> = partials.iter().map(|(w, _)| w.as_slice()).collect();
        transpose_sum(&parts, kf, s.cout, dw);
        for (_, pb) in &partials {
            for (a, b) in db.iter_mut().zip(pb) {
                *a += *b;
            }
        }
        return Ok(out);
    }
    // Each thread holds a `threads()`-th of a tile's patches: tiles may be that much wider.
    let tiles = Plan::with_target(s, &g, 1, threads()).tiles;
    let (n_dw, rows) = (s.cout * kf, blocks(kf, 1));
    let mut db = vec![T::zero(); nb];
    let mut dw = Vec::with_capacity(n_dw + nb);
    // The first tile's product is written, not added, over all of `dW`: nothing is zeroed.
    // SAFETY: `dW` is only written through the GEMM's raw destination until every element
    // has been (the first tile covers every row block of dWᵀ and every output channel), and
    // its length is set after that; with no tiles it is zero-filled instead.
    #[allow(unsafe_code)]
    let shared = unsafe { SharedMut::uninit(&mut dw, n_dw) };
    let mut dy_buf = Vec::new();
    for (i, t) in tiles.iter().enumerate() {
        let pt = t.pixels(g.wo);
        let dyt = dy_tile(dy, s, &g, t, &mut dy_buf);
        rows.par_iter().try_for_each_init(Vec::new, |patches, r| {
            patches.resize(r.len() * pt, T::zero());
            gather_rows(x, s, &g, *t, r.start, patches);
            // SAFETY: threads own disjoint row blocks of dWᵀ (columns of dW), and tiles
            // run in turn.
            #[allow(unsafe_code)]
            let dst = unsafe { MatMut::shared(&shared, r.start, r.len(), s.cout, 1, kf)? };
            gemm(dst, Mat::rows(patches, r.len(), pt, pt), dyt.t(), i > 0)
        })?;
        bias_grad(&mut db, dyt, pt);
    }
    if tiles.is_empty() {
        dw.resize(n_dw, T::zero());
    } else {
        // SAFETY: the first tile wrote all `n_dw` elements (see above), within the capacity
        // `SharedMut::uninit` reserved.
        #[allow(unsafe_code)]
        unsafe {
            dw.set_len(n_dw)
        };
    }
    dw.extend_from_slice(&db);
    Ok(dw)
}

/// `db[co] += Σ_pixels dyt[co, ·]` (nothing when `db` is empty: no bias).
fn bias_grad<T: Real>(db: &mut [T], dyt: Mat<'_, T>, pt: usize) {
    for (co, acc) in db.iter_mut().enumerate() {
        *acc += dyt.data[co * dyt.rs..][..pt].iter().copied().sum::<T>();
    }
}

/// `dst[c][r] = Σ_p parts[p][r][c]` for `rows x cols` row-major parts, in cache-sized
/// blocks, bands of `dst` rows in parallel.
fn transpose_sum<T: Real>(parts: &[&[T]], rows: usize, cols: usize, dst: &mut [T]) {
    const B: usize = 32;
    dst.par_chunks_mut(B * rows).enumerate().for_each(|(band, d)| {
        let c0 = band * B;
        let c1 = (c0 + B).min(cols);
        for r0 in (0..rows).step_by(B) {
            for r in r0..(r0 + B).min(rows) {
                for c in c0..c1 {
                    d[(c - c0) * rows + r] = parts.iter().map(|p| p[r * cols + c]).fold(T::zero(), |a, v| a + v);
                }
            }
        }
    });
}
