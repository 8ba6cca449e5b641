//! Pose planning and predicted accuracy against Monte Carlo: a planned set beats a random one on
//! held-out accuracy, and the pose uncertainty propagated from the covariance matches the spread
//! of repeated calibrations.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use nalgebra::{SVector, Vector3};
use truepose_identify::{Criterion, Options, Planner, Problem, Propagator, identify};
use truepose_model::{Kinematics, NominalFrames, Point, builtin};
use truepose_sim::{NoiseModel, VirtualCell, paper_errors, random_configurations, rng};

struct Cell {
    robot: truepose_model::RobotDescription,
    cell: truepose_model::CellDescription,
    truth: VirtualCell<6>,
}

fn cell(noise: NoiseModel) -> Cell {
    let robot = builtin::ur10();
    let cell = builtin::paper_cell();
    let frames = NominalFrames::from_cell(&cell, NominalFrames::paper().tracker_from_base);
    let truth = VirtualCell::<6>::new(&robot, &frames, &paper_errors(6), noise).expect("cell");
    Cell { robot, cell, truth }
}

fn held_out_mm(model: &Kinematics<6>, truth: &Kinematics<6>, qs: &[SVector<f64, 6>]) -> f64 {
    qs.iter()
        .map(|q| {
            (model.tracker_from_marker(q).translation.vector - truth.tracker_from_marker(q).translation.vector).norm()
        })
        .sum::<f64>()
        / qs.len() as f64
}

#[test]
fn planned_poses_beat_random_ones_on_held_out_accuracy() {
    let c = cell(NoiseModel::PAPER);
    let limits = *c.truth.truth.limits();
    let (mut planned, mut random) = (0.0, 0.0);
    let seeds = 8;
    for seed in 0..seeds {
        let pool = random_configurations(&limits, 1500, &mut rng(seed));
        let held = random_configurations(&limits, 200, &mut rng(seed + 100));
        let planner = Planner::new(&c.robot, &c.cell, *c.truth.truth.nominal_frames(), &pool, true).unwrap();
        let plan = planner.plan(15, Criterion::Prediction).unwrap();
        assert_eq!(plan.chosen.len(), 15);
        let mut dedup = plan.chosen.clone();
        dedup.sort_unstable();
        dedup.dedup();
        assert_eq!(dedup.len(), 15, "a pose chosen twice");
        let mut r = rng(seed + 200);
        let random_set: Vec<usize> = (0..15).map(|k| k * 100 + (seed as usize % 100)).collect();
        // The planner's own figure of merit agrees with what it chose.
        let (qp, qr) = (planner.quality(&plan.chosen).unwrap(), planner.quality(&random_set).unwrap());
        assert!(qp.mean_position_sigma_mm < qr.mean_position_sigma_mm);
        for (k, set) in [&plan.chosen, &random_set].into_iter().enumerate() {
            let data: Vec<_> = set.iter().map(|&i| c.truth.measure(&pool[i], &mut r)).collect();
            let id = identify(&Problem { robot: &c.robot, cell: &c.cell, data: &data }, &Options::default()).unwrap();
            let e = held_out_mm(&id.model(&c.robot).unwrap(), &c.truth.truth, &held);
            if k == 0 { planned += e } else { random += e }
        }
    }
    let (planned, random) = (planned / seeds as f64, random / seeds as f64);
    assert!(planned < 0.75 * random, "held-out error planned {planned:.4} mm, random {random:.4} mm");
}

#[test]
fn every_index_improves_on_a_random_choice_and_refuses_impossible_counts() {
    let c = cell(NoiseModel::PAPER);
    let pool = random_configurations(c.truth.truth.limits(), 800, &mut rng(7));
    let planner = Planner::new(&c.robot, &c.cell, *c.truth.truth.nominal_frames(), &pool, true).unwrap();
    let random: Vec<usize> = (0..12).map(|k| k * 60).collect();
    let qr = planner.quality(&random).unwrap();
    for (criterion, pick) in [
        (Criterion::O1, (|q: &truepose_identify::DesignQuality| q.o1) as fn(&_) -> f64),
        (Criterion::O3, |q| q.o3),
        (Criterion::O4, |q| q.o4),
        (Criterion::Prediction, |q| 1.0 / q.mean_position_sigma_mm),
    ] {
        let p = planner.plan(12, criterion).unwrap();
        assert!(pick(&p.quality) > pick(&qr), "{criterion:?}: {} vs random {}", pick(&p.quality), pick(&qr));
    }
    // 30 parameters need more than 5 full poses; a pool smaller than the count is refused.
    assert!(planner.plan(5, Criterion::O1).is_err());
    assert!(planner.plan(801, Criterion::O1).is_err());
    // Too few poses to determine the parameters: infinite σ, zero indices — not a panic.
    let q = planner.quality(&[0, 1]).unwrap();
    assert!(q.sigma.iter().all(|s| s.is_infinite()) && q.o1 == 0.0);
}

#[test]
fn predicted_position_uncertainty_matches_the_monte_carlo_spread() {
    // Gaussian noise at the cell's stated figures: the a priori covariance is then exact to first order.
    let mut c = cell(NoiseModel::PAPER);
    c.truth = VirtualCell::<6>::new(
        &c.robot,
        c.truth.truth.nominal_frames(),
        &paper_errors(6),
        NoiseModel::parse(&format!(
            "gaussian:{},{}",
            c.cell.tracker.position_sigma_mm, c.cell.tracker.orientation_sigma_deg
        ))
        .unwrap(),
    )
    .unwrap();
    let limits = *c.truth.truth.limits();
    let poses = random_configurations(&limits, 30, &mut rng(11));
    let tests = random_configurations(&limits, 20, &mut rng(12));
    let runs = 60;
    let mut predictions: Vec<Vec<Vector3<f64>>> = vec![Vec::new(); tests.len()];
    let mut predicted = Vec::new();
    for run in 0..runs {
        let mut r = rng(1000 + run);
        let data: Vec<_> = poses.iter().map(|q| c.truth.measure(q, &mut r)).collect();
        let options = Options { robust: false, exclude_outliers: false, ..Options::default() };
        let id = identify(&Problem { robot: &c.robot, cell: &c.cell, data: &data }, &options).unwrap();
        let model = id.model(&c.robot).unwrap();
        for (k, q) in tests.iter().enumerate() {
            predictions[k].push(model.tracker_from(Point::Tool, q).translation.vector);
        }
        if run == 0 {
            let ids: Vec<_> = id.estimates.iter().map(|e| e.id).collect();
            let mut prop = Propagator::new(6, &ids, &id.covariance).unwrap();
            predicted = tests.iter().map(|q| prop.at(&model, Point::Tool, q)).collect();
        }
    }
    for (k, u) in predicted.iter().enumerate() {
        let mean = predictions[k].iter().sum::<Vector3<f64>>() / runs as f64;
        let spread = (predictions[k].iter().map(|p| (p - mean).norm_squared()).sum::<f64>() / (runs - 1) as f64).sqrt();
        let ratio = u.position_mm / spread;
        assert!(
            (0.75..=1.25).contains(&ratio),
            "config {k}: predicted {:.5} mm, Monte Carlo {spread:.5} mm",
            u.position_mm
        );
        assert!(u.position_95_mm > u.position_mm * 1.0 && u.orientation_deg > 0.0);
    }
    // A covariance that is not one is refused.
    assert!(Propagator::new(6, &[], &[1.0]).is_err());
}
