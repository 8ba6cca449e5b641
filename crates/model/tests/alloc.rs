//! Counts heap allocations around the real-time evaluation functions: there must be none.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use nalgebra::SVector;
use truepose_model::{ErrorParams, Kinematics, NominalFrames, ParamJacobian, Point, builtin};

#[path = "../../../tests/support/alloc_counter.rs"]
mod alloc_counter;

#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

#[test]
fn forward_kinematics_and_jacobians_do_not_allocate() {
    let k = Kinematics::<6>::new(&builtin::ur10(), &NominalFrames::paper(), &ErrorParams::zeros(6)).expect("model");
    let mut ws = ParamJacobian::new(6);
    let (allocs, acc) = alloc_counter::allocations_in(|| {
        let mut acc = 0.0;
        for i in 0..10_000 {
            let q = SVector::<f64, 6>::repeat(i as f64 * 1e-3);
            acc += k.tracker_from_marker(&q).translation.x;
            acc += k.jacobian_joints(Point::Tool, &q).1[(0, 0)];
            acc += k.jacobian_params(&q, &mut ws).translation.y;
        }
        acc
    });
    assert!(acc.is_finite());
    assert_eq!(allocs, 0, "allocations in 10 000 evaluations");
    alloc_counter::self_check();
}
