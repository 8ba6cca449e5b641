//! A counting global allocator for the zero-allocation tests: only allocations made while the
//! current thread is armed count, and each thread counts its own (tests run in parallel threads).
//! Included by each crate's `tests/alloc.rs` with `#[path]`.

use std::alloc::{GlobalAlloc, Layout, System};

/// Forwards to the system allocator and counts armed allocations.
pub struct Counting;

thread_local! {
    static IN: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    static ARMED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    static ALLOCS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCS.with(|n| n.set(n.get() + 1));
            let n = ALLOCS.with(|n| n.get());
            if (n == 20000 || n == 20001 || n == 20002) && !IN.with(|i| i.get()) {
                IN.with(|i| i.set(true));
                eprintln!("ALLOC {n}: size {}\n{}", layout.size(), std::backtrace::Backtrace::force_capture());
                IN.with(|i| i.set(false));
            }
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Counts the current thread's allocations from now on (`true`) or stops counting (`false`).
pub fn arm(on: bool) {
    ARMED.with(|a| a.set(on));
}

/// Allocations counted so far on this thread.
pub fn count() -> usize {
    ALLOCS.with(|n| n.get())
}

/// Allocations made by `f` on this thread.
pub fn allocations_in<R>(f: impl FnOnce() -> R) -> (usize, R) {
    let before = count();
    arm(true);
    let r = f();
    arm(false);
    (count() - before, r)
}

/// Checks that the counter counts: an allocation while armed is seen.
pub fn self_check() {
    let (n, v) = allocations_in(|| std::hint::black_box(vec![0u8; 8]));
    assert!(n >= 1 && v.len() == 8, "the allocation counter does not count");
}
