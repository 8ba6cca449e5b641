//! Acceptance of the paper's simulation study: held-out accuracy against the noise-free truth at
//! the statistical limit of a correctly weighted fit, over 100 seeds, and the tilted-axis truth
//! recovered by the complete model but not by the paper's.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use truepose_cli::scenario::Scenario;

/// The floor for 30 poses and the paper's noise, per axis, mean over 100 seeds.
const FLOOR_MM: f64 = 0.035;
const FLOOR_DEG: f64 = 0.015;

#[test]
fn paper_study_reaches_the_statistical_floor_over_100_seeds() {
    let sw = Scenario::paper().sweep(1, 100).expect("sweep");
    eprintln!("{sw:?}");
    assert_eq!(sw.ranks, [28]);
    for k in 0..3 {
        assert!(sw.position_mean_mm[k] <= FLOOR_MM, "axis {k}: {} mm", sw.position_mean_mm[k]);
        assert!(sw.orientation_mean_deg[k] <= FLOOR_DEG, "axis {k}: {} deg", sw.orientation_mean_deg[k]);
    }
    assert_eq!(sw.seeds_with_outliers, 0);
}

#[test]
fn tilted_truth_is_recovered_by_ur10_toml_and_not_by_the_paper_model() {
    let complete = Scenario::tilted([0.2, -0.12], truepose_model::builtin::ur10()).sweep(1, 30).expect("sweep");
    let paper = Scenario::tilted([0.2, -0.12], truepose_model::builtin::ur10_paper()).sweep(1, 30).expect("sweep");
    eprintln!("complete {complete:?}\npaper {paper:?}");
    assert_eq!(complete.ranks, [30]);
    for k in 0..3 {
        assert!(complete.position_mean_mm[k] <= FLOOR_MM);
        assert!(complete.orientation_mean_deg[k] <= FLOOR_DEG);
    }
    // The paper's model cannot represent the tilt: about a millimetre of 3-D error stays.
    assert!(paper.position_norm_mean_mm > 0.7, "{}", paper.position_norm_mean_mm);
    // Smallest tilts of the range still leave well above the noise floor.
    let small = Scenario::tilted([0.05, 0.05], truepose_model::builtin::ur10_paper()).sweep(1, 10).expect("sweep");
    assert!(small.position_norm_mean_mm > 0.15, "{}", small.position_norm_mean_mm);
}
