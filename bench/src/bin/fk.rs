//! Forward kinematics and Jacobians of the full error model: time per call.
//!
//! Each sample is the mean over a batch of 64 calls on different configurations (a single call
//! is shorter than the clock's own overhead), recorded in picoseconds. The whole measurement runs
//! in five rounds because this shared VM's host noise moves p50 between rounds; each round prints.
//! Run: `cargo run --release -p truepose-bench --bin fk`

#![allow(clippy::expect_used)]

use nalgebra::SVector;
use rand::RngExt;
use std::hint::black_box;
use std::time::Instant;
use truepose_bench::{histogram, machine, percentiles};
use truepose_model::kinematics::Point;
use truepose_model::{Kinematics, NominalFrames, ParamJacobian, builtin};

const BATCH: usize = 64;
const SAMPLES: usize = 20_000;

fn main() {
    let mut rng = truepose_sim::rng(1);
    let errors = truepose_sim::with_tilts(truepose_sim::paper_errors(6), &[(3, 0.1), (4, -0.1)]);
    let k = Kinematics::<6>::new(&builtin::ur10(), &NominalFrames::paper(), &errors).expect("model");
    let qs: Vec<SVector<f64, 6>> =
        (0..BATCH * 16).map(|_| SVector::from_fn(|_, _| rng.random_range(-3.0..3.0))).collect();
    let mut ws = ParamJacobian::new(6);
    println!("truepose bench fk — {} — batches of {BATCH} calls, {SAMPLES} samples", machine());
    let run = |name: &str, f: &mut dyn FnMut(&SVector<f64, 6>) -> f64| {
        let mut h = histogram();
        let mut acc = 0.0;
        for s in 0..SAMPLES + 1000 {
            let base = (s % 16) * BATCH;
            let t = Instant::now();
            for q in &qs[base..base + BATCH] {
                acc += f(black_box(q));
            }
            let ps = t.elapsed().as_nanos() as u64 * 1000 / BATCH as u64;
            if s >= 1000 {
                h.saturating_record(ps.max(1));
            }
        }
        black_box(acc);
        println!("  {name:<44} {}", percentiles(&h, 1000.0, "ns"));
    };
    for round in 1..=5 {
        println!("round {round}");
        run("tracker_from_marker (full error model)", &mut |q| k.tracker_from_marker(q).translation.x);
        run("tracker_from_tool", &mut |q| k.tracker_from_tool(q).translation.x);
        run("jacobian_joints (tool, 6x6, tracker frame)", &mut |q| k.jacobian_joints(Point::Tool, q).1[(0, 0)]);
        run("jacobian_params (marker, 6x42)", &mut |q| k.jacobian_params(q, &mut ws).translation.x);
    }
}
