//! Identification time for 30, 3 000 and 100 000 poses (the paper's model and noise), end to end:
//! identifiability analysis, robust LM, outlier check, covariance, statistics.
//! Run: `cargo run --release -p truepose-bench --bin identify`

#![allow(clippy::expect_used)]

use std::time::Instant;
use truepose_bench::{histogram, machine, percentiles};
use truepose_identify::{Options, Problem, identify};
use truepose_model::{NominalFrames, builtin};
use truepose_sim::{NoiseModel, VirtualCell, paper_errors, random_configurations, rng};

fn main() {
    let robot = builtin::ur10();
    let cell = builtin::paper_cell();
    let frames = NominalFrames::from_cell(&cell, NominalFrames::paper().tracker_from_base);
    let truth = VirtualCell::<6>::new(&robot, &frames, &paper_errors(6), NoiseModel::PAPER).expect("cell");
    println!("truepose bench identify — {} — model config/robots/ur10.toml (36 parameters)", machine());
    for (poses, reps) in [(30usize, 2000usize), (3_000, 60), (100_000, 5)] {
        let mut r = rng(poses as u64);
        let qs = random_configurations(truth.truth.limits(), poses, &mut r);
        let data: Vec<_> = qs.iter().map(|q| truth.measure(q, &mut r)).collect();
        let mut h = histogram();
        let mut iters = 0;
        for _ in 0..reps {
            let t = Instant::now();
            let id =
                identify(&Problem { robot: &robot, cell: &cell, data: &data }, &Options::default()).expect("identify");
            h.saturating_record(t.elapsed().as_nanos() as u64);
            iters = id.fit.iterations;
        }
        println!("  {poses:>7} poses ({iters} LM iterations)  {}", percentiles(&h, 1e6, "ms"));
    }
}
