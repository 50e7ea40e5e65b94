//! How a training process tunes glibc's malloc, once, before any other thread exists:
//! the `mastavn` binary and the learner's profiling example call the same function.

/// Tells glibc's malloc to serve every allocation below 1 GiB from one heap, shared by
/// all threads, and never to hand freed memory back to the kernel.
///
/// The tape allocates each op's value and gradient afresh (a few hundred KiB to tens
/// of MiB per minibatch), and the learner's minibatch threads are new threads. With
/// glibc's defaults large blocks are fresh `mmap`s, unmapped on free; with the
/// threshold raised but a heap per thread ("arena"), each minibatch thread's heaps
/// (64 MiB at most each, larger blocks mapped on their own) are unmapped once empty.
/// Either way every minibatch faults its memory in again as zeroed pages, and two
/// threads faulting at once serialise on the kernel's page-table lock. One arena whose
/// top is never trimmed keeps the peak heap mapped and reuses it. Measured with `mastavn
/// bench e2e --config replica --standalone --seconds 45 --actors 1` (2-core AVX2 EPYC,
/// interleaved, an unrelated run sharing the machine): a heap per thread 1.52 M and
/// 1.36 M minor faults, learner 850 and 785 agent-steps/s; one arena 0.42 M and 0.42 M,
/// 1,042 and 1,039 (BENCHMARKS.md, "malloc is kept from unmapping, in one arena").
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes malloc's tuning parameters; the caller calls it
    // before any other thread exists.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 1);
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}
