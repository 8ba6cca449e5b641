//! Planned against random poses: held-out accuracy of the calibration over Monte Carlo seeds, and
//! the time to plan. The paper's model, errors and noise; the candidate pool of `plan-poses`
//! (the built-in UR10 in the paper's cell).
//! Run: `cargo run --release -p truepose-bench --bin plan [-- SEEDS]`

#![allow(clippy::expect_used)]

use nalgebra::SVector;
use std::time::Instant;
use truepose_bench::{histogram, machine, percentiles};
use truepose_cli::poses;
use truepose_identify::{Criterion, Options, Planner, Problem, identify};
use truepose_model::{Kinematics, NominalFrames, builtin};
use truepose_sim::{NoiseModel, VirtualCell, paper_errors, rng};

fn held_out_mm(model: &Kinematics<6>, truth: &Kinematics<6>, qs: &[SVector<f64, 6>]) -> f64 {
    qs.iter()
        .map(|q| {
            (model.tracker_from_marker(q).translation.vector - truth.tracker_from_marker(q).translation.vector).norm()
        })
        .sum::<f64>()
        / qs.len() as f64
}

fn main() {
    let seeds: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(50);
    let criterion = match std::env::args().nth(2).as_deref() {
        Some("o3") => Criterion::O3,
        Some("o4") => Criterion::O4,
        Some("prediction") => Criterion::Prediction,
        _ => Criterion::O1,
    };
    let pool_size: usize = std::env::args().nth(3).and_then(|s| s.parse().ok()).unwrap_or(poses::DEFAULT_POOL);
    let robot = builtin::ur10();
    let cell = builtin::paper_cell();
    let frames = NominalFrames::from_cell(&cell, NominalFrames::paper().tracker_from_base);
    let truth = VirtualCell::<6>::new(&robot, &frames, &paper_errors(6), NoiseModel::PAPER).expect("cell");
    println!(
        "truepose bench plan — {} — {seeds} seeds, index {}, pool {} candidates, held-out error on 300 other candidates",
        machine(),
        criterion.name(),
        pool_size
    );
    let mut plan_time = histogram();
    for n in [15usize, 30] {
        let (mut sum_p, mut sum_r, mut wins, mut fails) = (0.0, 0.0, 0, 0);
        // The planner's own prediction of the mean position 1σ, for both sets.
        let (mut pred_p, mut pred_r) = (0.0, 0.0);
        for seed in 0..seeds {
            let pool = poses::pool(&robot, &cell, pool_size, seed).expect("pool");
            let held = poses::pool(&robot, &cell, 300, seed ^ 0x00c0_ffee).expect("held-out pool");
            let t = Instant::now();
            let planner =
                Planner::new(&robot, &cell, *truth.truth.nominal_frames(), &pool.configs, true).expect("planner");
            let plan = planner.plan(n, criterion).expect("plan");
            if n == 30 {
                plan_time.saturating_record(t.elapsed().as_nanos() as u64);
            }
            let mut r = rng(seed ^ 0x5eed);
            let random = rand::seq::index::sample(&mut r, pool.configs.len(), n).into_vec();
            pred_p += plan.quality.mean_position_sigma_mm;
            pred_r += planner.quality(&random).map_or(f64::NAN, |q| q.mean_position_sigma_mm);
            let mut errs = [0.0; 2];
            for (k, set) in [&plan.chosen, &random].into_iter().enumerate() {
                let data: Vec<_> = set.iter().map(|&i| truth.measure(&pool.configs[i], &mut r)).collect();
                match identify(&Problem { robot: &robot, cell: &cell, data: &data }, &Options::default()) {
                    Ok(id) => errs[k] = held_out_mm(&id.model(&robot).expect("model"), &truth.truth, &held.configs),
                    Err(_) => {
                        errs[k] = f64::NAN;
                        fails += 1;
                    }
                }
            }
            if errs[0] < errs[1] {
                wins += 1;
            }
            sum_p += errs[0];
            sum_r += errs[1];
        }
        let (p, r) = (sum_p / seeds as f64, sum_r / seeds as f64);
        println!(
            "  N = {n:>2}: held-out mean position error planned {p:.4} mm, random {r:.4} mm: {:.0} % lower; planned better in {wins}/{seeds} seeds; failed fits {fails}; predicted 1σ {:.4} / {:.4} mm ({:.0} % lower)",
            100.0 * (1.0 - p / r),
            pred_p / seeds as f64,
            pred_r / seeds as f64,
            100.0 * (1.0 - pred_p / pred_r)
        );
    }
    println!(
        "  planning 30 of {pool_size} (Jacobian blocks, analysis, DETMAX)  {}",
        percentiles(&plan_time, 1e6, "ms")
    );
}
