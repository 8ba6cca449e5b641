//! Counts heap allocations around 10 000 IK solves (closed-form seeded and warm-started): none.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use nalgebra::SVector;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use truepose_ik::{Solver, UrGeometry};
use truepose_model::{Kinematics, NominalFrames, Point, builtin};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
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
fn ten_thousand_solves_do_not_allocate() {
    let robot = builtin::ur10();
    let errors = truepose_sim::with_tilts(truepose_sim::paper_errors(6), &[(3, 0.1), (4, -0.1)]);
    let k = Kinematics::<6>::new(&robot, &NominalFrames::paper(), &errors).unwrap();
    let solver = Solver::new(&k, Point::Tool, UrGeometry::from_robot(&robot));
    let q0 = SVector::<f64, 6>::from([0.4, -1.2, 1.3, -1.6, 1.2, 0.3]);
    let branch = solver.branch_of(&q0).unwrap();
    let targets: Vec<_> = (0..5000).map(|i| k.tracker_from_tool(&(q0 + SVector::repeat(i as f64 * 1e-4)))).collect();
    let mut prev = q0;
    let mut ok = 0;
    ARMED.with(|a| a.set(true));
    let before = ALLOCS.load(Ordering::Relaxed);
    for t in &targets {
        if let Ok(s) = solver.solve_branch(t, branch) {
            ok += 1;
            prev = s.q;
        }
        if let Ok(s) = solver.solve_near(t, &prev) {
            ok += 1;
            prev = s.q;
        }
    }
    let after = ALLOCS.load(Ordering::Relaxed);
    ARMED.with(|a| a.set(false));
    assert_eq!(ok, 10_000);
    assert_eq!(after - before, 0, "allocations in 10 000 solves");
    ARMED.with(|a| a.set(true));
    let v = std::hint::black_box(vec![0u8; 8]);
    ARMED.with(|a| a.set(false));
    assert!(ALLOCS.load(Ordering::Relaxed) > after && v.len() == 8, "the counter counts");
}
