//! glibc malloc tuned for libtorch's allocation pattern: tensors of a few MB allocated and freed
//! thousands of times per training iteration.
//!
//! Why: by default glibc serves such blocks with fresh mmap'd pages, or trims the heap after they
//! are freed, so the next tensor of the same size faults its pages in again and the kernel zeroes
//! each one (the README's Measured section has what that cost). Keeping freed memory in the
//! process (up to a 1 GiB trim margin, and blocks below 32 MB, glibc's largest mmap threshold, on
//! the heap) removes that, for a few hundred MB of address space the process would have reused
//! anyway.

/// Applies the setting process-wide; call once, early in `main`. A no-op where malloc is not glibc's.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        const MMAP_THRESHOLD: libc::c_int = 32 << 20;
        const TRIM_THRESHOLD: libc::c_int = 1 << 30;
        // SAFETY: mallopt only changes malloc's tunables; it takes plain integers and is safe to call
        // at any time (before other threads allocate, here).
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD);
            libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD);
        }
    }
}
