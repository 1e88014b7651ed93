//! The C allocator's settings for training: keep freed memory instead of handing it back to the
//! operating system.
//!
//! A training step allocates and frees the same few hundred buffers of up to tens of megabytes
//! (activations, attention scores, gradients) every step. With glibc's defaults each one is a
//! fresh mapping: a buffer above the mmap threshold is `mmap`ed and `munmap`ed, rayon's threads
//! allocate from per-thread heaps that are trimmed back as soon as their top is free, and every
//! first write to a page of the new mapping is a page fault that zeroes it. Measured on a CTIN
//! `cpu` training step (`perf record`), a third of the time went to those faults and `munmap`;
//! the kernel time of a benchmark child fell from 9–10 s to 0.5 s with the settings below, and
//! training ran 1.4–1.6× faster (the closing note of issue 10 has the figures).
//!
//! The settings: one arena (all threads share the main heap, which only grows), no mmap for any
//! size below 2 GiB, no trimming of the heap's free top, and 64 MiB of padding whenever it does
//! grow. The cost is that the process keeps its peak heap for its lifetime, which is what a
//! training process needs anyway; PyTorch's caching allocators make the same trade.

/// Applies the settings above to glibc's allocator. Call it first thing in `main`, before any
/// thread is started: the arena limit only binds threads that have not allocated yet. Returns
/// whether glibc reported every setting accepted (false on other C libraries, where it does
/// nothing). glibc reports success even for a parameter it does not know, so the true answer is
/// the behaviour: `kernels::freed_memory_is_reused_without_page_faults` counts the page faults.
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        const NEVER: libc::c_int = libc::c_int::MAX;
        const TOP_PAD: libc::c_int = 64 << 20;
        let settings = [
            (libc::M_ARENA_MAX, 1),
            (libc::M_MMAP_THRESHOLD, NEVER),
            (libc::M_TRIM_THRESHOLD, NEVER),
            (libc::M_TOP_PAD, TOP_PAD),
        ];
        settings.iter().all(|&(parameter, value)| {
            // `mallopt` only changes the allocator's tuning parameters; it takes no pointers and
            // is safe to call at any time.
            #[allow(unsafe_code)]
            let accepted = unsafe { libc::mallopt(parameter, value) };
            accepted == 1
        })
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}
