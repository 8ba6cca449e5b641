//! A counting global allocator for the zero-allocation tests: only allocations made while the
//! current thread is armed count (the test harness allocates on its own threads).
//! Included by each crate's `tests/alloc.rs` with `#[path]`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Forwards to the system allocator and counts armed allocations.
pub struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static ARMED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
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

/// Allocations counted so far.
pub fn count() -> usize {
    ALLOCS.load(Ordering::Relaxed)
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
