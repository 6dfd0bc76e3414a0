//! Direct convolution for wide layers (f32, AVX-512 or AVX2 + FMA): no patch matrix, no GEMM.
//!
//! im2col + GEMM gathers `C k k` patch rows per output pixel and runs a GEMM whose `M` is
//! the output channel count. With few channels (the depth decoder's full-resolution
//! levels, 16-32 channels, its 1-channel disparity heads, the 3- or 6-channel stem) the
//! gather dominates and the GEMM's micro-kernel runs mostly empty, and the input
//! gradient's col2im scatter costs twice the forward. Here the output is computed in
//! register tiles of 8 output channels x 3 rows x 16 columns (AVX-512): per kernel tap, 3
//! row vectors of a padded input band are loaded and each is multiplied by 8 broadcast
//! weights (24 independent FMA chains, 11 loads per 24 FMAs). With AVX2's 16 registers of
//! 8 lanes the tile is 4 channels x 2 rows x 8 columns (8 chains, 6 loads per 8 FMAs). The
//! padded band (the input rows a few output rows read, padded by zeros or reflection, each
//! row a whole number of vectors wide) is built per task in an L2-sized scratch buffer, so
//! no padded copy of the whole input exists. At stride 2 each band row is stored as two
//! phases (even and odd columns), so that a tap of a vector of neighbouring outputs is
//! still one contiguous load.
//!
//! The input gradient of a stride-1 convolution is itself a stride-1 convolution: of `dy`
//! zero-padded by `k - 1 - p` with the weight transposed and flipped. With reflection
//! padding the gradient reaching the padded input (`dy` padded by `k - 1`) is folded back
//! onto the positions the padding reflected.
//!
//! Runs for f32 on CPUs with AVX-512F or AVX2 + FMA (others take im2col + GEMM, the
//! portable path), for the shapes where it measured faster ([`applies`]; with AVX2 only,
//! that is the disparity heads). The weight gradient stays on im2col + GEMM: a direct
//! version measured 2x slower (docs/benchmarks.md, round 5).
#![allow(unsafe_code)]

use crate::conv::ConvPadding;
use crate::conv_kernels::ConvShape;
use crate::cpu::{SharedMut, threads, zeroed};
use crate::pad::{pad_row, reflect_signed, reflection_pad_adjoint};
use crate::policy::{CpuFeatures, DirectIsa, KernelPolicy, Preference};
use crate::real::is_f32;
use candle_core::{Result, bail};
use rayon::prelude::*;

/// Output columns from which the direct kernel measured faster than im2col + GEMM.
const MIN_COLUMNS: usize = 64;
/// Output channels up to which the AVX2 tiles measured faster than im2col + GEMM.
const AVX2_MAX_COUT: usize = 4;
/// Output channels of a channel block (an AVX-512 tile; AVX2 runs it as tiles of 4).
const MAX_CO: usize = 8;
/// Target elements of one task's padded input band (384 KiB of f32: inside L2).
const BAND_ELEMS: usize = 96 * 1024;

/// The vector instruction set a register tile runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Isa {
    /// 16 lanes, tiles of up to 8 channels.
    Avx512,
    /// AVX2 + FMA: 8 lanes, tiles of up to 4 channels.
    Avx2,
}

impl Isa {
    /// f32 lanes of one vector.
    fn lanes(self) -> usize {
        match self {
            Isa::Avx512 => 16,
            Isa::Avx2 => 8,
        }
    }

    /// Output rows of a register tile: 3 with 32 registers; 2 with AVX2's 16 (at 3, the
    /// 12 accumulators, 3 row vectors and a broadcast left the compiler no register
    /// spare: it spilled an accumulator and shuffled the rest every tap).
    fn rows(self) -> usize {
        match self {
            Isa::Avx512 => 3,
            Isa::Avx2 => 2,
        }
    }
}

/// The instruction set the kernel runs on under `policy`: the widest the CPU has, or the
/// one the policy asks for; None where the CPU lacks it, or has neither.
fn isa(policy: DirectIsa) -> Option<Isa> {
    let cpu = CpuFeatures::detect();
    match policy {
        DirectIsa::Widest if cpu.avx512 => Some(Isa::Avx512),
        DirectIsa::Widest if cpu.avx2_fma => Some(Isa::Avx2),
        DirectIsa::Avx512 if cpu.avx512 => Some(Isa::Avx512),
        DirectIsa::Avx2 if cpu.avx2_fma => Some(Isa::Avx2),
        _ => None,
    }
}

/// [`isa`], or an error where the CPU has neither AVX-512F nor AVX2 + FMA.
fn the_isa() -> Result<Isa> {
    match isa(KernelPolicy::current().direct_isa) {
        Some(isa) => Ok(isa),
        None => bail!("direct conv: the CPU lacks the instruction set (AVX-512F, or AVX2 + FMA) it needs"),
    }
}

/// Which pass of a convolution is asked about.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Pass {
    Forward,
    InputGrad,
}

/// Whether `pass` of `s` (element type `T`) takes this path.
///
/// Measured against im2col + GEMM per layer (`examples/conv_shapes`, docs/benchmarks.md):
/// the direct forward wins from 64 output columns up (4 or more AVX-512 vectors a row; the
/// narrower layers, ResNet's layers 2-4 and the decoder's deep levels, have 128-512
/// channels, where im2col + GEMM measured faster), for kernels of 3x3 and up, and at
/// stride 2 only for the 7x7 stem (ResNet's 3x3/2 and 1x1/2 layers were faster on the
/// GEMM: a 1x1 kernel has no taps to share a load, and dealing a band into phases costs
/// more than a small kernel saves). The direct input gradient wins where, in addition,
/// the output has at most 64 channels (the transposed convolution's input channels; at
/// 128, GEMM + col2im was faster).
///
/// The AVX2 tiles, timed on an AVX-512 CPU against its GEMM (`DirectIsa::Avx2`),
/// won clearly only on the disparity heads (1 output channel, where the GEMM runs
/// emptiest), were level with it on the 7x7 stems and up to 32 % slower on the 16-96
/// channel layers, so with AVX2 the rule adds: at most [`AVX2_MAX_COUT`] output channels.
pub(crate) fn applies<T: 'static>(s: &ConvShape, pass: Pass) -> bool {
    let policy = KernelPolicy::current();
    if policy.direct_conv == Preference::Never || !is_f32::<T>() {
        return false;
    }
    let Some(isa) = isa(policy.direct_isa) else {
        return false;
    };
    let stride = s.spec.stride;
    if s.spec.padding >= s.k || s.k > 7 || stride > 2 || (pass == Pass::InputGrad && stride != 1) {
        return false;
    }
    let wo = (s.w + 2 * s.spec.padding - s.k) / stride + 1;
    let measured_faster =
        wo >= MIN_COLUMNS && s.k >= 3 && (stride == 1 || s.k >= 5) && (pass == Pass::Forward || s.cout <= 64);
    let measured_faster = measured_faster && (isa == Isa::Avx512 || s.cout <= AVX2_MAX_COUT);
    policy.direct_conv.resolve(measured_faster)
}

/// A source of a direct convolution: `[B, C, H, W]`, padded by `pad` on every side.
#[derive(Clone, Copy)]
struct Source<'a> {
    data: &'a [f32],
    c: usize,
    h: usize,
    w: usize,
    pad: usize,
    reflect: bool,
}

/// A planned direct convolution of a [`Source`] with a `k x k` kernel at stride `stride`
/// into `cout` planes.
///
/// A band row holds one padded input row as `stride` phases of `wph` columns, phase `q`
/// holding the padded columns `q, q + stride, ..`: the taps of a vector of neighbouring
/// outputs, `stride` columns apart in the row, are then neighbours in one phase.
struct Direct {
    isa: Isa,
    k: usize,
    stride: usize,
    cout: usize,
    ho: usize,
    wo: usize,
    /// Width of a phase: whole vectors of outputs plus the kernel's reach in the phase.
    wph: usize,
}

impl Direct {
    fn new(isa: Isa, src: &Source<'_>, k: usize, stride: usize, cout: usize) -> Result<Self> {
        let (hp, wpad) = (src.h + 2 * src.pad, src.w + 2 * src.pad);
        if hp < k || wpad < k || stride == 0 {
            bail!("direct conv: {}x{} padded by {} is smaller than the kernel {k}", src.h, src.w, src.pad)
        }
        let (ho, wo) = ((hp - k) / stride + 1, (wpad - k) / stride + 1);
        let wph = wo.next_multiple_of(isa.lanes()) + (k - 1) / stride;
        Ok(Direct { isa, k, stride, cout, ho, wo, wph })
    }

    /// Elements of one band row (all phases).
    fn row_len(&self) -> usize {
        self.stride * self.wph
    }

    /// Output rows per band — a multiple of the tile's rows sized to the band target — and
    /// the number of bands.
    fn bands(&self, src: &Source<'_>) -> (usize, usize) {
        let per_row = (src.c * self.row_len() * self.stride).max(1);
        let tile_rows = self.isa.rows();
        let rows =
            (BAND_ELEMS / per_row).saturating_sub(self.k.div_ceil(self.stride)).max(tile_rows) / tile_rows * tile_rows;
        let rows = rows.clamp(1, self.ho);
        (rows, self.ho.div_ceil(rows))
    }

    /// Padded input rows that output rows `y0..y1` read.
    fn band_rows(&self, y0: usize, y1: usize) -> usize {
        (y1 - y0 - 1) * self.stride + self.k
    }
}

/// The output-channel blocks of a register tile: `(first channel, channels)`, 8 at a time
/// and the rest as 4, 2, 1.
fn co_blocks(cout: usize) -> Vec<(usize, usize)> {
    let mut blocks = Vec::new();
    let mut co = 0;
    while co < cout {
        let n = [MAX_CO, 4, 2, 1].into_iter().find(|&n| n <= cout - co).unwrap_or(1);
        blocks.push((co, n));
        co += n;
    }
    blocks
}

/// The weight `[cout][cin][k][k]` (element `at(co, ci, i, j)`) blocked for the register
/// tiles: per channel block `(co0, n)`, from offset `co0 cin k k`, `[cin][k][k][n]`.
fn block_weights(cout: usize, cin: usize, k: usize, at: impl Fn(usize, usize, usize, usize) -> f32) -> Vec<f32> {
    let mut out = Vec::with_capacity(cout * cin * k * k);
    for (co0, n) in co_blocks(cout) {
        for ci in 0..cin {
            for i in 0..k {
                for j in 0..k {
                    out.extend((co0..co0 + n).map(|co| at(co, ci, i, j)));
                }
            }
        }
    }
    out
}

/// Builds padded input rows `first..first + rows` (padded coordinates) of item `item` into
/// `band` `[C][rows][stride][wph]` (see [`Direct`]); columns past the padded width are
/// zeros.
fn build_band(src: &Source<'_>, d: &Direct, item: usize, first: usize, rows: usize, band: &mut [f32]) {
    let (p, w, rl) = (src.pad, src.w, d.row_len());
    // The padded row, for dealing into phases (at a stride over 1 its last columns may
    // be read by no output and fall outside the phases).
    let mut line = vec![0.0; if d.stride > 1 { rl.max(w + 2 * p) } else { 0 }];
    for ci in 0..src.c {
        let plane = &src.data[(item * src.c + ci) * src.h * w..][..src.h * w];
        for r in 0..rows {
            let out = &mut band[(ci * rows + r) * rl..][..rl];
            // Stride 1: the row is its one phase. Else built in `line` and dealt into phases.
            let dst = if d.stride == 1 { &mut *out } else { &mut line[..] };
            let sy = (first + r) as isize - p as isize;
            let sy = if sy >= 0 && (sy as usize) < src.h {
                sy as usize
            } else if src.reflect {
                reflect_signed(sy, src.h)
            } else {
                dst.fill(0.0);
                continue;
            };
            pad_row(&plane[sy * w..][..w], p, src.reflect, dst);
            dst[w + 2 * p..].fill(0.0);
            if d.stride == 2 {
                // Column pairs dealt to the two phases (a de-interleave, which vectorises;
                // the general loop divides by the stride per element).
                let (even, odd) = out.split_at_mut(d.wph);
                for ((e, o), pair) in even.iter_mut().zip(odd.iter_mut()).zip(line[..rl].chunks_exact(2)) {
                    (*e, *o) = (pair[0], pair[1]);
                }
            } else if d.stride > 1 {
                for (pc, v) in line[..rl].iter().enumerate() {
                    out[(pc % d.stride) * d.wph + pc / d.stride] = *v;
                }
            }
        }
    }
}

/// One task: output rows `y0..y1` of item `item`, channel blocks `blocks`.
#[derive(Clone, Copy)]
struct Task {
    item: usize,
    y0: usize,
    y1: usize,
    b0: usize,
    b1: usize,
}

/// `out[b][co] = Σ w[co][ci][i][j] src_padded[b][ci][y + i][x + j] (+ bias[co])`, then
/// ELU(alpha) when `elu`; `wb` from [`block_weights`].
fn run(src: Source<'_>, b: usize, wb: &[f32], d: &Direct, bias: Option<&[f32]>, elu: Option<f32>) -> Result<Vec<f32>> {
    let (k, ho, wo) = (d.k, d.ho, d.wo);
    let ckk = src.c * k * k;
    if wb.len() != d.cout * ckk || bias.is_some_and(|bv| bv.len() != d.cout) {
        bail!("direct conv: weight of {} (bias {:?}) for {} x {ckk}", wb.len(), bias.map(<[f32]>::len), d.cout)
    }
    if src.data.len() != b * src.c * src.h * src.w {
        bail!("direct conv: input of {} elements for [{b},{},{},{}]", src.data.len(), src.c, src.h, src.w)
    }
    // Bands, then channel blocks split until there are enough tasks for the threads.
    let (rows, bands) = d.bands(&src);
    let blocks = co_blocks(d.cout);
    let splits = (4 * threads()).div_ceil(b * bands).clamp(1, blocks.len());
    let per_split = blocks.len().div_ceil(splits);
    let nblocks = blocks.len();
    let tasks: Vec<Task> = (0..b)
        .flat_map(|item| (0..bands).map(move |band| (item, band)))
        .flat_map(|(item, band)| {
            (0..nblocks).step_by(per_split).map(move |b0| Task {
                item,
                y0: band * rows,
                y1: ((band + 1) * rows).min(ho),
                b0,
                b1: (b0 + per_split).min(nblocks),
            })
        })
        .collect();
    let mut out = zeroed::<f32>(b * d.cout * ho * wo);
    let shared = SharedMut::new(&mut out);
    tasks.par_iter().try_for_each_init(Vec::new, |band, t| -> Result<()> {
        let band_rows = d.band_rows(t.y0, t.y1);
        band.resize(src.c * band_rows * d.row_len(), 0.0);
        build_band(&src, d, t.item, t.y0 * d.stride, band_rows, band);
        for &(co0, n) in &blocks[t.b0..t.b1] {
            let mut planes: [&mut [f32]; MAX_CO] = Default::default();
            for (l, plane) in planes.iter_mut().take(n).enumerate() {
                // SAFETY: tasks own disjoint (item, rows, channel block) ranges of the output.
                *plane = unsafe { shared.segment(((t.item * d.cout + co0 + l) * ho + t.y0) * wo, (t.y1 - t.y0) * wo)? };
            }
            let init: [f32; MAX_CO] =
                std::array::from_fn(|l| bias.map_or(0.0, |bv| if l < n { bv[co0 + l] } else { 0.0 }));
            let tile = Tile {
                isa: d.isa,
                band,
                band_rows,
                wph: d.wph,
                stride: d.stride,
                c: src.c,
                k,
                w: &wb[co0 * ckk..][..n * ckk],
                wo,
            };
            tile.run(n, t.y1 - t.y0, &init, &mut planes[..n]);
            if let Some(alpha) = elu {
                for plane in &mut planes[..n] {
                    crate::activation::elu_in_place(plane, alpha);
                }
            }
        }
        Ok(())
    })?;
    Ok(out)
}

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64 as simd;

/// Defines a register-tile kernel, a method of [`Tile`], on one instruction set (the two
/// differ only in their vector intrinsics): `$name::<CO, R>(r, x0, lanes, co0, n, ..)`
/// computes channels `co0..co0 + CO` of a block of `n` (weights `[c][k][k][n]`) over `R`
/// output rows from row `r` and one vector of columns from `x0`, of which `lanes` are
/// outputs. Per kernel tap it loads `R` row vectors of the band and multiplies each by
/// `CO` broadcast weights into `CO x R` accumulators.
macro_rules! register_tile {
    ($(#[$doc:meta])* $name:ident, $feature:literal, $zero:ident, $splat:ident, $load:ident, $fmadd:ident,
     $store:ident) => {
        $(#[$doc])*
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        #[allow(clippy::too_many_arguments)]
        unsafe fn $name<const CO: usize, const R: usize>(
            &self,
            r: usize,
            x0: usize,
            lanes: usize,
            co0: usize,
            n: usize,
            init: &[f32; MAX_CO],
            planes: &mut [&mut [f32]],
        ) {
            let mut acc = [[simd::$zero(); R]; CO];
            for (co, a) in acc.iter_mut().enumerate() {
                *a = [simd::$splat(init[co0 + co]); R];
            }
            let (k, s, wph) = (self.k, self.stride, self.wph);
            let (rl, plane) = (s * wph, self.band_rows * s * wph);
            let band = self.band.as_ptr();
            // SAFETY: co0 < n, inside the block's weights.
            let w = unsafe { self.w.as_ptr().add(co0) };
            // Each tap's offset in a band row, computed once (a division in the loop cost
            // more than the loads it addresses).
            let mut taps = [0usize; 7];
            for (j, t) in taps.iter_mut().enumerate().take(k) {
                *t = (j % s) * wph + j / s;
            }
            for ci in 0..self.c {
                for i in 0..k {
                    // SAFETY: inside the band (see `run`).
                    let row = unsafe { band.add(ci * plane + (r * s + i) * rl + x0) };
                    for (j, &tap) in taps[..k].iter().enumerate() {
                        let mut xs = [simd::$zero(); R];
                        for (t, v) in xs.iter_mut().enumerate() {
                            // SAFETY: inside the band (see `run`).
                            *v = unsafe { simd::$load(row.add(t * s * rl + tap)) };
                        }
                        // SAFETY: the block's weights hold `c k k n` values, co0 + CO <= n.
                        let wv = unsafe { w.add(((ci * k + i) * k + j) * n) };
                        for (co, a) in acc.iter_mut().enumerate() {
                            // SAFETY: co < CO, inside the block's weights (above).
                            let b = simd::$splat(unsafe { *wv.add(co) });
                            for t in 0..R {
                                a[t] = simd::$fmadd(b, xs[t], a[t]);
                            }
                        }
                    }
                }
            }
            for (co, a) in acc.iter().enumerate() {
                for (t, v) in a.iter().enumerate() {
                    // SAFETY: lanes < wo - x0 of row r + t < rows of a `rows x wo` plane.
                    unsafe { $store(planes[co0 + co].as_mut_ptr().add((r + t) * self.wo + x0), lanes, *v) };
                }
            }
        }
    };
}

/// The register-tile sweep of one channel block over one band.
struct Tile<'a> {
    isa: Isa,
    band: &'a [f32],
    band_rows: usize,
    wph: usize,
    stride: usize,
    c: usize,
    k: usize,
    /// The block's weights `[c][k][k][n]`.
    w: &'a [f32],
    wo: usize,
}

impl Tile<'_> {
    /// Writes rows `0..rows` of the `n` planes (each `rows x wo`, from the band's first
    /// output row).
    fn run(&self, n: usize, rows: usize, init: &[f32; MAX_CO], planes: &mut [&mut [f32]]) {
        // The kernel's reads stay inside the band and its writes inside the planes: a tile
        // of output rows r..r + R reads band rows < (r + R - 1) stride + k <= band_rows,
        // in each phase the columns < wo.next_multiple_of(lanes) + (k - 1) / stride = wph,
        // and writes the columns < wo of rows r..r + R <= rows.
        // Checked, not debug-asserted: the kernel's accesses are unchecked.
        assert!(self.band.len() >= self.c * self.band_rows * self.stride * self.wph, "direct conv: band too short");
        assert!(
            planes.len() == n
                && planes.iter().all(|p| p.len() == rows * self.wo)
                && self.w.len() >= self.c * self.k * self.k * n,
            "direct conv: output planes or weights do not match the tile"
        );
        assert!((rows - 1) * self.stride + self.k <= self.band_rows, "direct conv: band has too few rows");
        #[cfg(target_arch = "x86_64")]
        {
            let width = self.isa.lanes();
            let mut r = 0;
            while r < rows {
                let rr = self.isa.rows().min(rows - r);
                let mut x0 = 0;
                while x0 < self.wo {
                    let lanes = width.min(self.wo - x0);
                    // SAFETY: `self.isa` came from `isa` (the CPU has it); the
                    // bounds are those above.
                    unsafe { self.dispatch(n, rr, r, x0, lanes, init, planes) };
                    x0 += width;
                }
                r += rr;
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        unreachable!(
            "the direct kernel runs only where `isa` found AVX-512 or AVX2 ({n}, {rows}, {init:?}, {})",
            planes.len()
        );
    }

    /// A block of `n` channels as register tiles of `isa`: one AVX-512 tile, or AVX2 tiles
    /// of up to 4 channels.
    #[cfg(target_arch = "x86_64")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn dispatch(
        &self,
        n: usize,
        rows: usize,
        r: usize,
        x0: usize,
        lanes: usize,
        init: &[f32; MAX_CO],
        planes: &mut [&mut [f32]],
    ) {
        macro_rules! go {
            ($kernel:ident, $width:literal, $co0:expr, $($co:literal, $r:literal);*) => {
                match ((n - $co0).min($width), rows) {
                    // SAFETY: the caller checked the CPU feature the kernel needs, and the
                    // tile (co0 + co <= n, rows r..r+R) lies inside `planes` (see `run`).
                    $(($co, $r) => unsafe { self.$kernel::<$co, $r>(r, x0, lanes, $co0, n, init, planes) },)*
                    _ => unreachable!("tiles of 8, 4, 2 or 1 channels and 1-3 rows"),
                }
            };
        }
        match self.isa {
            Isa::Avx512 => {
                go!(kernel_avx512, 8, 0, 8, 3; 8, 2; 8, 1; 4, 3; 4, 2; 4, 1; 2, 3; 2, 2; 2, 1; 1, 3; 1, 2; 1, 1)
            }
            Isa::Avx2 => {
                for co0 in (0..n).step_by(4) {
                    go!(kernel_avx2, 4, co0, 4, 2; 4, 1; 2, 2; 2, 1; 1, 2; 1, 1)
                }
            }
        }
    }

    register_tile!(
        /// One `CO x R x 16` AVX-512 register tile.
        kernel_avx512, "avx512f", _mm512_setzero_ps, _mm512_set1_ps, _mm512_loadu_ps, _mm512_fmadd_ps, store_avx512
    );

    register_tile!(
        /// One `CO x R x 8` AVX2 register tile.
        kernel_avx2, "avx2,fma", _mm256_setzero_ps, _mm256_set1_ps, _mm256_loadu_ps, _mm256_fmadd_ps, store_avx2
    );
}

/// Stores the first `lanes` of `v` at `dst`.
///
/// # Safety
/// The CPU has AVX-512F, and `dst..dst + lanes` is writable.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn store_avx512(dst: *mut f32, lanes: usize, v: simd::__m512) {
    let mask: simd::__mmask16 = if lanes >= 16 { !0 } else { (1u16 << lanes) - 1 };
    // SAFETY: the caller's.
    unsafe { simd::_mm512_mask_storeu_ps(dst, mask, v) }
}

/// Stores the first `lanes` of `v` at `dst`.
///
/// # Safety
/// The CPU has AVX2, and `dst..dst + lanes` is writable.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn store_avx2(dst: *mut f32, lanes: usize, v: simd::__m256) {
    use simd::*;
    // SAFETY: the caller's.
    unsafe {
        if lanes >= 8 {
            _mm256_storeu_ps(dst, v)
        } else {
            let mask = _mm256_cmpgt_epi32(_mm256_set1_epi32(lanes as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
            _mm256_maskstore_ps(dst, mask, v)
        }
    }
}

/// The forward pass: `x` `[B,C,H,W]`, `weight` `[Cout,C,k,k]` -> `[B,Cout,Ho,Wo]`.
pub(crate) fn forward(
    x: &[f32],
    weight: &[f32],
    bias: Option<&[f32]>,
    elu: Option<f32>,
    s: &ConvShape,
) -> Result<Vec<f32>> {
    forward_with(the_isa()?, x, weight, bias, elu, s)
}

/// [`forward`] on the instruction set `isa`.
fn forward_with(
    isa: Isa,
    x: &[f32],
    weight: &[f32],
    bias: Option<&[f32]>,
    elu: Option<f32>,
    s: &ConvShape,
) -> Result<Vec<f32>> {
    let src =
        Source { data: x, c: s.c, h: s.h, w: s.w, pad: s.spec.padding, reflect: s.spec.mode == ConvPadding::Reflect };
    let d = Direct::new(isa, &src, s.k, s.spec.stride, s.cout)?;
    let (c, k) = (s.c, s.k);
    let wb = block_weights(s.cout, c, k, |co, ci, i, j| weight[((co * c + ci) * k + i) * k + j]);
    run(src, s.b, &wb, &d, bias, elu)
}

/// The input gradient: `weight` `[Cout,C,k,k]`, `dy` `[B,Cout,Ho,Wo]` -> `[B,C,H,W]`.
pub(crate) fn input_grad(weight: &[f32], dy: &[f32], s: &ConvShape) -> Result<Vec<f32>> {
    input_grad_with(the_isa()?, weight, dy, s)
}

/// [`input_grad`] on the instruction set `isa`.
fn input_grad_with(isa: Isa, weight: &[f32], dy: &[f32], s: &ConvShape) -> Result<Vec<f32>> {
    let (k, p, c, cout) = (s.k, s.spec.padding, s.c, s.cout);
    let reflect = s.spec.mode == ConvPadding::Reflect;
    let (ho, wo) = (s.h + 2 * p + 1 - k, s.w + 2 * p + 1 - k);
    // Zeros: the gradient of the unpadded input directly. Reflection: that of the padded
    // input, folded below.
    let pad = if reflect { k - 1 } else { k - 1 - p };
    let src = Source { data: dy, c: cout, h: ho, w: wo, pad, reflect: false };
    let d = Direct::new(isa, &src, k, 1, c)?;
    let wb = block_weights(c, cout, k, |ci, co, i, j| weight[((co * c + ci) * k + (k - 1 - i)) * k + (k - 1 - j)]);
    let g = run(src, s.b, &wb, &d, None, None)?;
    if !reflect {
        return Ok(g);
    }
    let mut dx = zeroed::<f32>(s.b * c * s.h * s.w);
    dx.par_chunks_mut(s.h * s.w)
        .zip(g.par_chunks(d.ho * d.wo))
        .for_each(|(dst, padded)| reflection_pad_adjoint(padded, s.h, s.w, p, dst));
    Ok(dx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conv::ConvSpec;

    /// The scoped policy decides where the direct kernel runs, on the calling thread only.
    #[test]
    fn the_policy_forces_the_direct_kernel_on_and_off() {
        // A 3x3 layer 160 columns wide, 8 channels: measured faster on the direct kernel;
        // a 1x1 layer: never measured faster, but the kernel can run it.
        let wide = ConvShape { b: 1, c: 8, h: 12, w: 160, cout: 8, k: 3, spec: ConvSpec::zeros(1, 1) };
        let one = ConvShape { b: 1, c: 8, h: 12, w: 160, cout: 8, k: 1, spec: ConvSpec::zeros(1, 0) };
        let with = |direct_conv| KernelPolicy { direct_conv, ..KernelPolicy::default() };
        let Some(isa) = isa(DirectIsa::Widest) else {
            // No AVX2 + FMA: the kernel runs nowhere, whatever the policy.
            assert!(!with(Preference::Always).scope(|| applies::<f32>(&wide, Pass::Forward)));
            return;
        };
        let measured_wide = isa == Isa::Avx512;
        assert_eq!(applies::<f32>(&wide, Pass::Forward), measured_wide);
        assert!(!applies::<f32>(&one, Pass::Forward));
        assert!(with(Preference::Always).scope(|| applies::<f32>(&one, Pass::Forward)));
        assert!(!with(Preference::Never).scope(|| applies::<f32>(&wide, Pass::Forward)));
        // f64 never takes it, and another thread keeps the default.
        assert!(!with(Preference::Always).scope(|| applies::<f64>(&one, Pass::Forward)));
        let elsewhere = with(Preference::Always)
            .scope(|| std::thread::spawn(move || applies::<f32>(&one, Pass::Forward)).join().ok());
        assert_eq!(elsewhere, Some(false));
    }

    /// The padded input's source position along an axis of length `n` (None: a zero).
    fn source(pos: isize, n: usize, reflect: bool) -> Option<usize> {
        if (0..n as isize).contains(&pos) {
            Some(pos as usize)
        } else if reflect {
            Some(reflect_signed(pos, n))
        } else {
            None
        }
    }

    /// The convolution and its input gradient as plain loops in f64.
    fn naive(x: &[f32], w: &[f32], bias: &[f32], dy: &[f32], s: &ConvShape) -> (Vec<f64>, Vec<f64>) {
        let (k, st, p, reflect) = (s.k, s.spec.stride, s.spec.padding as isize, s.spec.mode == ConvPadding::Reflect);
        let (ho, wo) = ((s.h + 2 * s.spec.padding - k) / st + 1, (s.w + 2 * s.spec.padding - k) / st + 1);
        let mut y = vec![0.0; s.b * s.cout * ho * wo];
        let mut dx = vec![0.0; x.len()];
        for b in 0..s.b {
            for co in 0..s.cout {
                for oy in 0..ho {
                    for ox in 0..wo {
                        let o = ((b * s.cout + co) * ho + oy) * wo + ox;
                        y[o] = bias[co] as f64;
                        for ci in 0..s.c {
                            for i in 0..k {
                                for j in 0..k {
                                    let sy = source((oy * st + i) as isize - p, s.h, reflect);
                                    let sx = source((ox * st + j) as isize - p, s.w, reflect);
                                    if let (Some(sy), Some(sx)) = (sy, sx) {
                                        let xi = ((b * s.c + ci) * s.h + sy) * s.w + sx;
                                        let wv = w[((co * s.c + ci) * k + i) * k + j] as f64;
                                        y[o] += wv * x[xi] as f64;
                                        dx[xi] += wv * dy[o] as f64;
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        (y, dx)
    }

    fn values(n: usize, seed: u32) -> Vec<f32> {
        (0..n)
            .map(|i| ((i as u32).wrapping_mul(2654435761).wrapping_add(seed) >> 8) as f32 / (1 << 24) as f32 - 0.5)
            .collect()
    }

    fn assert_near(got: &[f32], want: &[f64], what: &str) {
        assert_eq!(got.len(), want.len(), "{what}: length");
        for (n, (g, e)) in got.iter().zip(want).enumerate() {
            assert!((*g as f64 - e).abs() <= 1e-4 * (1.0 + e.abs()), "{what}[{n}]: {g} vs {e}");
        }
    }

    /// Every register-tile shape (8, 4, 2, 1 channels; 1-3 rows; full and partial vectors),
    /// both paddings, strides 1 and 2, kernels 1 to 7, against plain loops, on every
    /// instruction set this CPU has (none on a CPU without AVX2 + FMA: the portable path).
    #[test]
    fn forward_and_input_gradient_equal_plain_loops() {
        for isa in [DirectIsa::Avx512, DirectIsa::Avx2].into_iter().filter_map(isa) {
            forward_and_input_gradient_equal_plain_loops_on(isa);
        }
    }

    fn forward_and_input_gradient_equal_plain_loops_on(isa: Isa) {
        let cases = [
            // (b, c, h, w, cout, k, stride, reflect)
            (2, 3, 7, 37, 15, 3, 1, true),
            (1, 5, 8, 16, 7, 3, 1, false),
            (1, 2, 5, 70, 1, 3, 1, true),
            (3, 1, 4, 9, 2, 1, 1, false),
            (1, 3, 13, 41, 9, 7, 2, false),
            (2, 4, 9, 34, 4, 3, 2, false),
            (1, 2, 11, 23, 3, 5, 1, true),
            (1, 6, 4, 33, 8, 5, 2, true),
        ];
        for (n, &(b, c, h, w, cout, k, stride, reflect)) in cases.iter().enumerate() {
            let p = k / 2;
            let spec = if reflect { ConvSpec { stride, ..ConvSpec::reflect(p) } } else { ConvSpec::zeros(stride, p) };
            let s = ConvShape { b, c, h, w, cout, k, spec };
            let (ho, wo) = ((h + 2 * p - k) / stride + 1, (w + 2 * p - k) / stride + 1);
            let (x, wt, bias) = (values(b * c * h * w, 1), values(cout * c * k * k, 2), values(cout, 3));
            let dy = values(b * cout * ho * wo, 4);
            let (y_want, dx_want) = naive(&x, &wt, &bias, &dy, &s);
            let y = forward_with(isa, &x, &wt, Some(&bias), None, &s).unwrap();
            assert_near(&y, &y_want, &format!("{isa:?} case {n}: y"));
            if stride == 1 {
                let dx = input_grad_with(isa, &wt, &dy, &s).unwrap();
                assert_near(&dx, &dx_want, &format!("{isa:?} case {n}: dx"));
            }
        }
    }

    #[test]
    fn channel_blocks_cover_the_channels_once() {
        for cout in 1..40 {
            let blocks = co_blocks(cout);
            assert_eq!(blocks.iter().map(|b| b.1).sum::<usize>(), cout);
            assert!(blocks.windows(2).all(|w| w[0].0 + w[0].1 == w[1].0) && blocks[0].0 == 0);
            assert!(blocks.iter().all(|b| [8, 4, 2, 1].contains(&b.1)));
        }
    }
}
