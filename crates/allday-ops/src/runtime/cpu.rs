//! Helpers shared by the fused CPU kernels: typed views of candle's CPU storage.

use crate::real::Real;
use candle_core::{CpuStorage, Layout, Result, bail};
use rayon::prelude::*;

/// The contiguous data of `storage` under `layout`, typed as `T`.
///
/// Public functions make their inputs contiguous before applying an op, so a strided
/// layout here is an internal error, reported rather than silently mis-read.
pub(crate) fn slice<'a, T: Real>(storage: &'a CpuStorage, layout: &Layout, op: &str) -> Result<&'a [T]> {
    let data = T::cpu_storage_as_slice(storage)?;
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => bail!("{op}: input must be contiguous (got strides {:?})", layout.stride()),
    }
}

/// The dims of a rank-4 `layout` (`what` names the operand in the error of op `op`).
pub(crate) fn dims4(layout: &Layout, what: &str, op: &str) -> Result<[usize; 4]> {
    match layout.dims() {
        &[a, b, c, d] => Ok([a, b, c, d]),
        d => bail!("{op}: expected {what} of rank 4, got {d:?}"),
    }
}

/// Runs `$body` with `$T` bound to the element type of `$storage` (f32 or f64).
macro_rules! with_real {
    ($storage:expr, $op:expr, |$T:ident| $body:expr) => {
        match $storage {
            candle_core::CpuStorage::F32(_) => {
                type $T = f32;
                $body
            }
            candle_core::CpuStorage::F64(_) => {
                type $T = f64;
                $body
            }
            other => candle_core::bail!(
                "{}: unsupported dtype {:?}",
                $op,
                candle_core::backend::BackendStorage::dtype(other)
            ),
        }
    };
}
pub(crate) use with_real;

/// Defines `fn $name<T: Real>(args)` that runs the `#[inline(always)]` function `$body`
/// compiled for AVX-512 (or else AVX2 + FMA) where the CPU has it, and as built otherwise:
/// the crate targets baseline x86-64, whose auto-vectorisation is SSE2, four f32 lanes.
macro_rules! simd_dispatch {
    ($(#[$m:meta])* $vis:vis fn $name:ident<T>($($a:ident: $t:ty),* $(,)?) $(-> $r:ty)? => $body:ident) => {
        $(#[$m])*
        $vis fn $name<T: $crate::real::Real>($($a: $t),*) $(-> $r)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
                fn avx512<T: $crate::real::Real>($($a: $t),*) $(-> $r)? {
                    $body($($a),*)
                }
                #[target_feature(enable = "avx2,fma")]
                fn avx2<T: $crate::real::Real>($($a: $t),*) $(-> $r)? {
                    $body($($a),*)
                }
                let features = $crate::CpuFeatures::detect();
                if features.avx512 {
                    // SAFETY: the CPU has the features `avx512` was compiled for.
                    #[allow(unsafe_code)]
                    return unsafe { avx512::<T>($($a),*) };
                }
                if features.avx2_fma {
                    // SAFETY: the CPU has the features `avx2` was compiled for.
                    #[allow(unsafe_code)]
                    return unsafe { avx2::<T>($($a),*) };
                }
            }
            $body($($a),*)
        }
    };
}
pub(crate) use simd_dispatch;

/// Number of rayon threads, at least 1.
pub(crate) fn threads() -> usize {
    rayon::current_num_threads().max(1)
}

/// A zero-filled buffer whose pages are written at allocation.
///
/// `vec![0.0; n]` becomes `calloc`, whose fresh pages are mapped to the shared zero page
/// until first written; a kernel that reads before it writes (`+=`) then takes a
/// copy-on-write fault per 4 KiB page, each with a TLB-shootdown interrupt to every core,
/// which measured as most of the SSIM backward's time on this 2-core VM. Writing the
/// zeros up front takes the cheap first-touch fault instead. Large buffers are written by
/// all threads: on one thread, this `memset` (the convolutions' outputs and input
/// gradients, most of it) was 5 % of a training step's samples with the other core idle.
pub(crate) fn zeroed<T: Real>(n: usize) -> Vec<T> {
    /// Below this many elements (1 MiB of f32) one thread writes the zeros.
    const PARALLEL_FROM: usize = 1 << 18;
    let mut v = Vec::with_capacity(n);
    if n < PARALLEL_FROM || threads() == 1 {
        v.resize(n, T::zero());
        return v;
    }
    let chunk = n.div_ceil(threads());
    v.spare_capacity_mut()[..n].par_chunks_mut(chunk).for_each(|c| {
        for e in c {
            e.write(T::zero());
        }
    });
    // SAFETY: the loop above initialised all `n` elements, within the capacity.
    #[allow(unsafe_code)]
    unsafe {
        v.set_len(n)
    };
    v
}

/// A read-only view of rank-4 CPU storage with any strides (e.g. the stride-0 broadcast
/// gradient that `sum().backward()` produces), read a row at a time, so that a kernel
/// need not materialise a contiguous copy of its upstream gradient.
pub(crate) struct View4<'a, T> {
    data: &'a [T],
    offset: usize,
    strides: [usize; 4],
}

impl<'a, T: Real> View4<'a, T> {
    /// A view of `storage` under `layout`, which must have exactly `expect` dims.
    pub(crate) fn new(storage: &'a CpuStorage, layout: &Layout, expect: [usize; 4], op: &str) -> Result<Self> {
        let data = T::cpu_storage_as_slice(storage)?;
        let (dims, strides) = match (layout.dims(), layout.stride()) {
            (&[a, b, c, d], &[sa, sb, sc, sd]) => ([a, b, c, d], [sa, sb, sc, sd]),
            (d, _) => bail!("{op}: expected a rank-4 gradient, got {d:?}"),
        };
        let last = layout.start_offset() + (0..4).map(|k| (dims[k].max(1) - 1) * strides[k]).sum::<usize>();
        if last >= data.len() {
            bail!("{op}: gradient layout exceeds its storage")
        }
        if dims != expect {
            bail!("{op}: gradient shape {dims:?} does not match {expect:?}")
        }
        Ok(View4 { data, offset: layout.start_offset(), strides })
    }

    /// Copies row `(b, c, h, ..)` into `out` (length = last dim).
    #[inline]
    pub(crate) fn row_into(&self, b: usize, c: usize, h: usize, out: &mut [T]) {
        let s = self.strides;
        let base = self.offset + b * s[0] + c * s[1] + h * s[2];
        if s[3] == 1 {
            out.copy_from_slice(&self.data[base..base + out.len()]);
        } else {
            for (j, o) in out.iter_mut().enumerate() {
                *o = self.data[base + j * s[3]];
            }
        }
    }
}

/// A buffer that parallel tasks fill in disjoint pieces which are not contiguous chunks
/// (e.g. the rows of one output tile in every channel plane), handed out as segments.
pub(crate) struct SharedMut<'a, T> {
    ptr: *mut T,
    len: usize,
    _borrow: std::marker::PhantomData<&'a mut [T]>,
}

// SAFETY: a `SharedMut` only hands out segments through the `unsafe` `segment`, whose
// callers guarantee that no two live segments overlap; `T: Send` makes moving the
// elements' access to another thread sound.
#[allow(unsafe_code)]
unsafe impl<T: Send> Send for SharedMut<'_, T> {}
// SAFETY: as for `Send`: shared references to a `SharedMut` only reach the elements
// through non-overlapping segments.
#[allow(unsafe_code)]
unsafe impl<T: Send> Sync for SharedMut<'_, T> {}

impl<'a, T> SharedMut<'a, T> {
    /// Shares `data` (mutably borrowed for the sharing's lifetime).
    pub(crate) fn new(data: &'a mut [T]) -> Self {
        SharedMut { ptr: data.as_mut_ptr(), len: data.len(), _borrow: std::marker::PhantomData }
    }

    /// Shares the first `len` elements of `v`'s spare capacity (reserved here), which are
    /// uninitialised, for writes through raw pointers ([`SharedMut::raw_from`]).
    ///
    /// # Safety
    /// No segment may be taken, and no element read, before it has been written; the
    /// caller sets `v`'s length only once all `len` elements have been.
    #[allow(unsafe_code)]
    pub(crate) unsafe fn uninit(v: &'a mut Vec<T>, len: usize) -> Self {
        v.clear();
        v.reserve(len);
        SharedMut { ptr: v.as_mut_ptr(), len, _borrow: std::marker::PhantomData }
    }

    /// The raw pointer to element `start` and the number of elements from there (for a
    /// strided view whose extent the caller checks against it).
    pub(crate) fn raw_from(&self, start: usize) -> Result<(*mut T, usize)> {
        if start > self.len {
            bail!("offset {start} outside a buffer of {}", self.len)
        }
        // SAFETY: `start <= len`, inside (or one past) the borrowed buffer.
        #[allow(unsafe_code)]
        Ok((unsafe { self.ptr.add(start) }, self.len - start))
    }

    /// `len` elements from `start` (bounds-checked: out of range is an error, not UB).
    ///
    /// # Safety
    /// No other segment overlapping this one may be alive at the same time.
    #[allow(unsafe_code, clippy::mut_from_ref)]
    pub(crate) unsafe fn segment(&self, start: usize, len: usize) -> Result<&mut [T]> {
        if start.checked_add(len).is_none_or(|end| end > self.len) {
            bail!("segment {start}+{len} outside a buffer of {}", self.len)
        }
        // SAFETY: in bounds (checked above) of the buffer borrowed for 'a; exclusivity
        // is the caller's guarantee.
        Ok(unsafe { std::slice::from_raw_parts_mut(self.ptr.add(start), len) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zeroed_buffers_are_all_zero_at_every_size() {
        for n in [0, 1, 1000, (1 << 18) - 1, 1 << 18, 3 * (1 << 18) + 7] {
            let v = zeroed::<f32>(n);
            assert_eq!(v.len(), n);
            assert!(v.iter().all(|&x| x == 0.0), "n = {n}");
        }
        assert!(zeroed::<f64>((1 << 18) + 1).iter().all(|&x| x == 0.0));
    }
}
