//! Profiling helper: identifies one dataset of N poses repeatedly (for `perf record`).
//! Run: `cargo run --release -p truepose-bench --bin identify_profile -- 3000 20`

#![allow(clippy::expect_used)]

use truepose_identify::{Options, Problem, identify};
use truepose_model::{NominalFrames, builtin};
use truepose_sim::{NoiseModel, VirtualCell, paper_errors, random_configurations, rng};

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let (poses, reps) = (args.first().copied().unwrap_or(3000), args.get(1).copied().unwrap_or(20));
    let robot = builtin::ur10();
    let cell = builtin::paper_cell();
    let frames = NominalFrames::from_cell(&cell, NominalFrames::paper().tracker_from_base);
    let truth = VirtualCell::<6>::new(&robot, &frames, &paper_errors(6), NoiseModel::PAPER).expect("cell");
    let mut r = rng(poses as u64);
    let qs = random_configurations(truth.truth.limits(), poses, &mut r);
    let data: Vec<_> = qs.iter().map(|q| truth.measure(q, &mut r)).collect();
    for _ in 0..reps {
        let id = identify(&Problem { robot: &robot, cell: &cell, data: &data }, &Options::default()).expect("identify");
        std::hint::black_box(&id);
        eprintln!("iterations {} rounds {} outliers {}", id.fit.iterations, id.fit.rounds, id.fit.outliers.len());
    }
}
