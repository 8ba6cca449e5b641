//! The paper's identifiability results and simulation study, and the solver's guarantees:
//! uncertainty that matches a Monte Carlo, outliers named and excluded, bad input refused.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use nalgebra::{Rotation3, Vector3};
use truepose_identify::{IdentifyError, Options, PerAxis, Problem, identify};
use truepose_model::params::{ParamId, ParamKind};
use truepose_model::{CellDescription, ErrorParams, Measurement, NominalFrames, RobotDescription, builtin};
use truepose_sim::{NoiseModel, VirtualCell, paper_errors, random_configurations, rng, with_tilts};

fn names(ids: &[ParamId]) -> Vec<String> {
    ids.iter().map(|p| p.to_string()).collect()
}

struct Run {
    data: Vec<Measurement<6>>,
    truth: VirtualCell<6>,
    cell: CellDescription,
}

fn simulate(
    truth_robot: &RobotDescription,
    errors: &ErrorParams,
    noise: NoiseModel,
    seed: u64,
    n: usize,
    position_only: bool,
) -> Run {
    let cell = builtin::paper_cell();
    let frames = NominalFrames::from_cell(&cell, NominalFrames::paper().tracker_from_base);
    let truth = VirtualCell::<6>::new(truth_robot, &frames, errors, noise).expect("cell");
    let mut r = rng(seed);
    let qs = random_configurations(truth.truth.limits(), n, &mut r);
    let data = qs
        .iter()
        .map(|q| if position_only { truth.measure_position(q, &mut r) } else { truth.measure(q, &mut r) })
        .collect();
    Run { data, truth, cell }
}

fn held_out(run: &Run, model: &truepose_model::Kinematics<6>, seed: u64) -> PerAxis {
    let qs = random_configurations(run.truth.truth.limits(), 200, &mut rng(seed ^ 0xabcdef));
    PerAxis::against_model(model, &run.truth.truth, &qs)
}

fn group_labels(a: &truepose_identify::Identifiability) -> Vec<String> {
    a.groups.iter().flat_map(|g| g.combinations.iter().map(|c| c.label())).collect()
}

#[test]
fn paper_model_has_rank_28_and_exactly_the_papers_seven_groups() {
    let robot = builtin::ur10_paper();
    let run = simulate(&robot, &paper_errors(6), NoiseModel::PAPER, 1, 30, false);
    let id =
        identify(&Problem { robot: &robot, cell: &run.cell, data: &run.data }, &Options::default()).expect("identify");
    let a = &id.analysis;
    assert_eq!((a.candidates.len(), a.rank, a.model_rank), (36, 28, 28));
    assert_eq!(
        group_labels(a),
        [
            "base.x + j1.a",
            "base.z + j1.d",
            "base.alpha + j1.alpha",
            "base.gamma + j1.theta",
            "j2.d + j3.d + j4.d",
            "j6.d + marker.z",
            "j6.theta + marker.gamma"
        ]
    );
    assert!(a.groups.iter().all(|g| g.combinations.iter().all(|c| c.is_sum())));
    assert!(a.unobservable.is_empty());
    assert_eq!(a.estimated.len(), 28);
    // Every estimate (a group sum where grouped) lies within 4σ of the injected truth.
    let truth = paper_errors(6);
    for e in &id.estimates {
        let injected = a.combination_of(e.id).map_or(truth.get(e.id), |c| c.value(&truth));
        assert!((e.value - injected).abs() < 4.0 * e.sigma, "{}: {} vs {} ± {}", e.id, e.value, injected, e.sigma);
    }
    assert!((0.5..2.0).contains(&id.fit.variance_factor), "variance factor {}", id.fit.variance_factor);
    assert!(id.fit.outliers.is_empty());
}

#[test]
fn default_ur10_model_has_rank_30_and_separates_the_parallel_offsets() {
    let robot = builtin::ur10();
    let run = simulate(&robot, &paper_errors(6), NoiseModel::PAPER, 2, 30, false);
    let id =
        identify(&Problem { robot: &robot, cell: &run.cell, data: &run.data }, &Options::default()).expect("identify");
    let a = &id.analysis;
    assert_eq!((a.candidates.len(), a.rank), (36, 30));
    assert_eq!(a.groups.len(), 6);
    assert!(!group_labels(a).iter().any(|l| l.contains("j2.d")));
    for p in ["j2.d", "j3.beta", "j4.beta"] {
        assert!(names(&a.estimated).contains(&p.to_string()), "{p} estimated");
    }
}

#[test]
fn position_only_data_cannot_see_marker_orientation_or_the_last_joint_offset() {
    let robot = builtin::ur10_paper();
    let run = simulate(&robot, &paper_errors(6), NoiseModel::PAPER, 3, 60, true);
    let id =
        identify(&Problem { robot: &robot, cell: &run.cell, data: &run.data }, &Options::default()).expect("identify");
    let a = &id.analysis;
    assert_eq!(names(&a.unobservable), ["j6.theta", "marker.alpha", "marker.beta", "marker.gamma"]);
    assert_eq!(a.rank, a.model_rank);
    assert!(a.rank < 28);
    assert!(id.fit.after.orientation_deg.is_none());
    assert!(held_out(&run, &id.model(&robot).expect("model"), 3).position_mean_mm() < 0.05);
}

#[test]
fn reported_sigma_matches_the_monte_carlo_spread() {
    // Same poses and truth, 300 noise draws: the empirical standard deviation of every estimate
    // must match the σ the solver reports (its own std-of-std is ~4 % at 300 draws).
    let robot = builtin::ur10_paper();
    let cell = builtin::paper_cell();
    let frames = NominalFrames::from_cell(&cell, NominalFrames::paper().tracker_from_base);
    let truth = VirtualCell::<6>::new(&robot, &frames, &paper_errors(6), NoiseModel::PAPER).expect("cell");
    let qs = random_configurations(truth.truth.limits(), 30, &mut rng(11));
    let draws = 300;
    let mut values: Vec<Vec<f64>> = Vec::new();
    let mut sigmas = Vec::new();
    for d in 0..draws {
        let mut r = rng(1000 + d);
        let data: Vec<_> = qs.iter().map(|q| truth.measure(q, &mut r)).collect();
        let id = identify(&Problem { robot: &robot, cell: &cell, data: &data }, &Options::default()).expect("identify");
        if sigmas.is_empty() {
            sigmas = id.estimates.iter().map(|e| (e.id, e.sigma)).collect();
            values = vec![Vec::new(); sigmas.len()];
        }
        for (k, e) in id.estimates.iter().enumerate() {
            values[k].push(e.value);
        }
    }
    for ((id, sigma), v) in sigmas.iter().zip(&values) {
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt();
        let ratio = sd / sigma;
        assert!(
            (0.85..1.15).contains(&ratio),
            "{id}: Monte Carlo sd {sd:.3e} vs reported σ {sigma:.3e} (ratio {ratio:.3})"
        );
    }
}

#[test]
fn tilted_parallel_axes_are_recovered_by_the_default_model_and_not_by_the_papers() {
    let tilts = with_tilts(paper_errors(6), &[(3, 0.2), (4, -0.12)]);
    let run = simulate(&builtin::ur10(), &tilts, NoiseModel::PAPER, 4, 30, false);
    let fit = |robot: &RobotDescription| {
        let id = identify(&Problem { robot, cell: &run.cell, data: &run.data }, &Options::default()).expect("identify");
        held_out(&run, &id.model(robot).expect("model"), 4)
    };
    let good = fit(&builtin::ur10());
    let paper = fit(&builtin::ur10_paper());
    assert!(good.position_mean_mm() < 0.035 && good.orientation_mean_deg().unwrap_or(1.0) < 0.015, "{good:?}");
    assert!(paper.position_mean_mm() > 0.3, "{paper:?}");
}

#[test]
fn an_outlier_pose_is_named_and_excluded() {
    let robot = builtin::ur10();
    let mut run = simulate(&robot, &paper_errors(6), NoiseModel::PAPER, 5, 40, false);
    run.data[17].position += Vector3::new(5.0, 0.0, 0.0);
    run.data[23].rotation = run.data[23].rotation.map(|r| Rotation3::from_axis_angle(&Vector3::y_axis(), 0.02) * r);
    let id =
        identify(&Problem { robot: &robot, cell: &run.cell, data: &run.data }, &Options::default()).expect("identify");
    let flagged: Vec<usize> = id.fit.outliers.iter().map(|o| o.index).collect();
    assert_eq!(flagged, [17, 23]);
    assert!((id.fit.outliers[0].position_error_mm - 5.0).abs() < 0.5);
    assert_eq!(id.fit.poses_used, 38);
    assert!(held_out(&run, &id.model(&robot).expect("model"), 5).position_mean_mm() < 0.04);
    // Without the robust loss and exclusion the 5 mm error spoils the fit.
    let plain = Options { robust: false, exclude_outliers: false, ..Options::default() };
    let id = identify(&Problem { robot: &robot, cell: &run.cell, data: &run.data }, &plain).expect("identify");
    assert!(held_out(&run, &id.model(&robot).expect("model"), 5).position_mean_mm() > 0.1);
}

#[test]
fn too_few_poses_are_refused_with_the_number_needed() {
    let robot = builtin::ur10_paper();
    let run = simulate(&robot, &paper_errors(6), NoiseModel::PAPER, 6, 4, false);
    let err = identify(&Problem { robot: &robot, cell: &run.cell, data: &run.data }, &Options::default())
        .expect_err("4 poses");
    assert_eq!(err, IdentifyError::NotEnoughPoses { poses: 4, equations: 24, identifiable: 28, needed: 5 });
    let mut nan = simulate(&robot, &paper_errors(6), NoiseModel::PAPER, 6, 30, false);
    nan.data[3].q[2] = f64::NAN;
    let err =
        identify(&Problem { robot: &robot, cell: &nan.cell, data: &nan.data }, &Options::default()).expect_err("NaN");
    assert_eq!(err, IdentifyError::NonFinite { index: 3 });
}

#[test]
fn nominal_base_is_estimated_when_the_cell_does_not_give_it() {
    let robot = builtin::ur10();
    for position_only in [false, true] {
        let mut run = simulate(&robot, &paper_errors(6), NoiseModel::PAPER, 7, 60, position_only);
        run.cell.tracker_from_base = None;
        let id = identify(&Problem { robot: &robot, cell: &run.cell, data: &run.data }, &Options::default())
            .expect("identify");
        let e = held_out(&run, &id.model(&robot).expect("model"), 7);
        assert!(e.position_mean_mm() < 0.04, "position_only={position_only}: {e:?}");
    }
}

#[test]
fn a_misstated_noise_figure_shows_in_the_variance_factor_not_as_outliers() {
    let robot = builtin::ur10();
    let mut run = simulate(&robot, &paper_errors(6), NoiseModel::PAPER, 8, 30, false);
    run.cell.tracker.position_sigma_mm /= 10.0;
    run.cell.tracker.orientation_sigma_deg /= 10.0;
    let id =
        identify(&Problem { robot: &robot, cell: &run.cell, data: &run.data }, &Options::default()).expect("identify");
    assert!(id.fit.outliers.is_empty(), "{:?}", id.fit.outliers);
    assert!(id.fit.variance_factor > 50.0, "{}", id.fit.variance_factor);
    assert!(held_out(&run, &id.model(&robot).expect("model"), 8).position_mean_mm() < 0.035);
    let _ = ParamKind::X;
}
