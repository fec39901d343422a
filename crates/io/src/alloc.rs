//! The process's allocator setting, shared by the `unigesture` binary and the benchmarks (which
//! use mimalloc as their global allocator too, so their figures are what users get).

/// mimalloc's `mi_option_purge_delay` (index 15 of `mi_option_e` in mimalloc.h, v2 and v3).
#[cfg(not(target_arch = "wasm32"))]
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Keep freed memory in the process (mimalloc purge delay −1: never give pages back to the OS).
/// burn allocates and frees many large temporaries per step; returning them to the kernel and
/// faulting them in again made a paper-size body training step 1.6× slower (measured with
/// `cargo bench -p unigesture-train --bench body_denoiser`, 2026-12-14: train step bs 32
/// 13.3 s with mimalloc's default, 8.5 s with `MIMALLOC_PURGE_DELAY=-1`, 8.3 s with glibc).
/// The resident size stays at the run's peak instead of shrinking between steps. Call it first
/// thing in `main`; it only matters in a process whose global allocator is mimalloc.
/// (No-op in the WebAssembly build, which has no mimalloc.)
pub fn keep_freed_memory() {
    #[cfg(not(target_arch = "wasm32"))]
    // SAFETY: sets one integer option; mimalloc documents option setting as not thread safe,
    // and this runs at the start of `main`, before any other thread exists.
    unsafe {
        libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1)
    };
}
