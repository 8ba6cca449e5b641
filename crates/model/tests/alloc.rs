//! Counts heap allocations around the real-time evaluation functions: there must be none.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use nalgebra::SVector;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use truepose_model::{ErrorParams, Kinematics, NominalFrames, ParamJacobian, Point, builtin};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Only allocations of the thread under test count (the harness allocates on its own threads).
    static ARMED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

// SAFETY: forwards to the system allocator; only counts.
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

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn forward_kinematics_and_jacobians_do_not_allocate() {
    let k = Kinematics::<6>::new(&builtin::ur10(), &NominalFrames::paper(), &ErrorParams::zeros(6)).expect("model");
    let mut ws = ParamJacobian::new(6);
    let mut acc = 0.0;
    ARMED.with(|a| a.set(true));
    let before = ALLOCS.load(Ordering::Relaxed);
    for i in 0..10_000 {
        let q = SVector::<f64, 6>::repeat(i as f64 * 1e-3);
        acc += k.tracker_from_marker(&q).translation.x;
        acc += k.jacobian_joints(Point::Tool, &q).1[(0, 0)];
        acc += k.jacobian_params(&q, &mut ws).translation.y;
    }
    let after = ALLOCS.load(Ordering::Relaxed);
    ARMED.with(|a| a.set(false));
    assert!(acc.is_finite());
    assert_eq!(after - before, 0, "allocations in 10 000 evaluations");
    // The counter itself works: an allocation while armed is seen.
    ARMED.with(|a| a.set(true));
    let v = std::hint::black_box(vec![1u8; 16]);
    ARMED.with(|a| a.set(false));
    assert!(ALLOCS.load(Ordering::Relaxed) > after && v.len() == 16);
}
