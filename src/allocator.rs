//! glibc's allocator returns every large freed block to the kernel (`munmap`) and maps it
//! again on the next allocation, so each of a training step's thousands of full-size
//! temporaries page-faults its memory in afresh and the unmaps flush both cores' TLBs; a
//! profile of the quick-start step showed a fifth of its time in page faults. Keeping
//! freed memory in the heap makes the step 7-15 % faster (docs/benchmarks.md). Process-wide
//! state, so the binary and the benches opt in; the library never calls it.

/// Raises glibc's mmap and trim thresholds (to 32 MiB, its maximum, and 1 GiB) so that
/// freed tensors are reused instead of unmapped. No effect off glibc.
pub fn retain_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        const M_TRIM_THRESHOLD: i32 = -1;
        const M_MMAP_THRESHOLD: i32 = -3;
        #[allow(unsafe_code)]
        unsafe extern "C" {
            fn mallopt(param: i32, value: i32) -> i32;
        }
        // SAFETY: mallopt only sets allocator parameters; called before any threads start.
        #[allow(unsafe_code)]
        unsafe {
            mallopt(M_MMAP_THRESHOLD, 32 << 20);
            mallopt(M_TRIM_THRESHOLD, 1 << 30);
        }
    }
}
