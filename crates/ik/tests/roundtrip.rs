//! FK → IK round trips on the requested branch, nominal and calibrated; behaviour at singularities.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use nalgebra::SVector;
use rand::RngExt;
use truepose_ik::solver::{ORIENTATION_TOL_RAD, POSITION_TOL_MM};
use truepose_ik::{Branch, IkError, Solver, UrGeometry};
use truepose_model::{ErrorParams, Kinematics, NominalFrames, Point, builtin};

fn models() -> Vec<(&'static str, Kinematics<6>)> {
    let frames = NominalFrames::paper();
    let robot = builtin::ur10();
    let calibrated = truepose_sim::with_tilts(truepose_sim::paper_errors(6), &[(3, 0.15), (4, -0.1)]);
    vec![
        ("nominal", Kinematics::new(&robot, &frames, &ErrorParams::zeros(6)).unwrap()),
        ("calibrated", Kinematics::new(&robot, &frames, &calibrated).unwrap()),
    ]
}

/// Away from singularities: every branch indicator clearly non-zero — the wrist centre 50 mm off
/// the shoulder singularity, q3 and q5 at least ~3° from 0 and 180°. (The calibrated model here
/// carries the paper's errors, ~15 mm and ~1° from nominal.)
fn well_conditioned(ur: &UrGeometry, q: &SVector<f64, 6>) -> bool {
    let i = ur.indicators(&(*q).into());
    i.shoulder_mm.abs() > 50.0 && i.elbow.abs() > 0.05 && i.wrist.abs() > 0.05
}

#[test]
fn closed_form_reproduces_every_branch_of_the_nominal_geometry() {
    for robot in [builtin::ur10(), builtin::ur10_paper(), builtin::ur10_standard_dh()] {
        let ur = UrGeometry::from_robot(&robot).expect("UR-type");
        let frames = NominalFrames { tracker_from_base: truepose_model::Pose::identity(), ..NominalFrames::paper() };
        let k = Kinematics::<6>::new(&robot, &frames, &ErrorParams::zeros(6)).unwrap();
        let mut rng = truepose_sim::rng(3);
        let mut checked = 0;
        for _ in 0..2000 {
            let q = SVector::<f64, 6>::from_fn(|_, _| rng.random_range(-3.1..3.1));
            if !well_conditioned(&ur, &q) {
                continue;
            }
            let target = k.base_from_flange(&q);
            let branch = ur.indicators(&q.into()).branch(1e-3, 1e-6).unwrap();
            let back = ur.solve(&target, branch).expect("solution on its own branch");
            assert!(!back.clamped);
            let e = truepose_model::pose::pose_error(&target, &k.base_from_flange(&SVector::from(back.q)));
            assert!(e.amax() < 1e-8, "{branch}: {e:?}");
            // All eight branches reach the same pose when the target is well inside the workspace.
            for b in Branch::ALL {
                if let Ok(s) = ur.solve(&target, b).map(|c| c.q) {
                    let e = truepose_model::pose::pose_error(&target, &k.base_from_flange(&SVector::from(s)));
                    if ur.solve(&target, b).is_ok_and(|c| c.clamped) {
                        continue;
                    }
                    assert!(e.amax() < 1e-7, "{b}: {e:?}");
                    let ind = ur.indicators(&s);
                    assert!(ind.compatible(b, 1e-3, 1e-6), "{b}: {ind:?}");
                }
            }
            checked += 1;
        }
        assert!(checked > 500);
    }
}

#[test]
fn round_trip_100_000_configurations_on_their_branch() {
    let ur = UrGeometry::from_robot(&builtin::ur10()).unwrap();
    for (name, k) in models() {
        let solver = Solver::new(&k, Point::Tool, Some(ur));
        let mut rng = truepose_sim::rng(17);
        let (mut n, mut worst_mm, mut worst_rad) = (0, 0.0f64, 0.0f64);
        while n < 100_000 {
            let q = SVector::<f64, 6>::from_fn(|_, _| rng.random_range(-3.1..3.1));
            if !well_conditioned(&ur, &q) {
                continue;
            }
            let branch = solver.branch_of(&q).unwrap();
            let target = k.tracker_from_tool(&q);
            let sol = solver.solve_branch(&target, branch).unwrap_or_else(|e| panic!("{name} {q:?} {branch}: {e}"));
            let e = truepose_model::pose::pose_error(&target, &k.tracker_from_tool(&sol.q));
            let (ep, er) = (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
            assert!(ep <= POSITION_TOL_MM && er <= ORIENTATION_TOL_RAD, "{name}: {ep} mm {er} rad");
            assert_eq!(solver.branch_of(&sol.q), Some(branch));
            worst_mm = worst_mm.max(ep);
            worst_rad = worst_rad.max(er);
            n += 1;
        }
        eprintln!("{name}: 100000/100000, worst {worst_mm:.2e} mm {worst_rad:.2e} rad");
    }
}

#[test]
fn streaming_warm_start_follows_a_path_without_changing_branch() {
    let ur = UrGeometry::from_robot(&builtin::ur10()).unwrap();
    let (_, k) = models().pop().unwrap();
    let solver = Solver::new(&k, Point::Tool, Some(ur));
    let q0 = SVector::<f64, 6>::from([0.4, -1.2, 1.3, -1.6, 1.2, 0.3]);
    let mut prev = q0;
    for i in 1..=500 {
        let s = i as f64 / 500.0;
        let q = q0 + SVector::<f64, 6>::from([0.5 * s, 0.3 * s, -0.4 * s, 0.2 * s, -0.3 * s, 1.0 * s]);
        let target = k.tracker_from_tool(&q);
        let sol = solver.solve_near(&target, &prev).expect("warm start");
        assert!(sol.iterations <= 4, "{} iterations at step {i}", sol.iterations);
        assert!((sol.q - q).amax() < 1e-6, "left the path at step {i}");
        prev = sol.q;
    }
}

#[test]
fn singular_targets_give_a_clear_error_or_a_flagged_solution_never_nan() {
    let ur = UrGeometry::from_robot(&builtin::ur10()).unwrap();
    let mut seen = Vec::new();
    for (name, k) in models() {
        let solver = Solver::new(&k, Point::Tool, Some(ur));
        let cases = [
            ("wrist q5 = 0", SVector::<f64, 6>::from([0.3, -1.2, 1.4, -1.0, 0.0, 0.5])),
            ("wrist q5 = 1e-7", SVector::<f64, 6>::from([0.3, -1.2, 1.4, -1.0, 1e-7, 0.5])),
            ("elbow straight", SVector::<f64, 6>::from([0.3, -1.2, 0.0, -1.0, 1.0, 0.5])),
            (
                "shoulder over the base",
                SVector::<f64, 6>::from([0.0, -std::f64::consts::FRAC_PI_2, 0.0, 0.0, 1.0, 0.0]),
            ),
        ];
        for (what, q) in cases {
            let target = k.tracker_from_tool(&q);
            for b in Branch::ALL {
                let r = solver.solve_branch(&target, b);
                seen.push(format!(
                    "{name} | {what} | {b} | {}",
                    match &r {
                        Ok(s) => format!("ok damped={}", s.damped),
                        Err(IkError::NotConverged { .. }) => "err not_converged".into(),
                        Err(IkError::Singular { .. }) => "err singular".into(),
                        Err(IkError::Unreachable) => "err unreachable".into(),
                        Err(IkError::BranchChanged) => "err branch_changed".into(),
                        Err(IkError::JointLimit { .. }) => "err joint_limit".into(),
                        Err(e) => format!("err {e}"),
                    }
                ));
                match r {
                    Ok(s) => {
                        assert!(s.q.iter().all(|v| v.is_finite()), "{name} {what} {b}: NaN");
                        let e = truepose_model::pose::pose_error(&target, &k.tracker_from_tool(&s.q));
                        assert!(e.fixed_rows::<3>(0).norm() <= POSITION_TOL_MM, "{name} {what} {b}");
                        let ind = ur.indicators(&s.q.into());
                        assert!(ind.compatible(b, 1e-3, 1e-6), "{name} {what} {b}: silent branch change");
                    }
                    Err(IkError::NotConverged { residual_mm, residual_deg, .. }) => {
                        assert!(residual_mm.is_finite() && residual_deg.is_finite());
                    }
                    Err(IkError::Singular { manipulability }) => assert!(manipulability.is_finite()),
                    Err(IkError::Unreachable | IkError::BranchChanged | IkError::JointLimit { .. }) => {}
                    Err(e) => panic!("{name} {what} {b}: unexpected {e}"),
                }
            }
        }
    }
    // The outcome of every case on every branch, as measured: the expected error per case, and
    // where a solution is found, whether damping was active (a wrist exactly at q5 = 0 on the
    // nominal model's left branches). A change here is a change of behaviour.
    let expected = [
        "nominal | wrist q5 = 0 | left,up,noflip | ok damped=true",
        "nominal | wrist q5 = 0 | left,up,flip | ok damped=true",
        "nominal | wrist q5 = 0 | left,down,noflip | ok damped=true",
        "nominal | wrist q5 = 0 | left,down,flip | ok damped=true",
        "nominal | wrist q5 = 0 | right,up,noflip | ok damped=false",
        "nominal | wrist q5 = 0 | right,up,flip | ok damped=false",
        "nominal | wrist q5 = 0 | right,down,noflip | ok damped=false",
        "nominal | wrist q5 = 0 | right,down,flip | ok damped=false",
        "nominal | wrist q5 = 1e-7 | left,up,noflip | ok damped=true",
        "nominal | wrist q5 = 1e-7 | left,up,flip | ok damped=false",
        "nominal | wrist q5 = 1e-7 | left,down,noflip | ok damped=true",
        "nominal | wrist q5 = 1e-7 | left,down,flip | ok damped=false",
        "nominal | wrist q5 = 1e-7 | right,up,noflip | ok damped=false",
        "nominal | wrist q5 = 1e-7 | right,up,flip | ok damped=false",
        "nominal | wrist q5 = 1e-7 | right,down,noflip | ok damped=false",
        "nominal | wrist q5 = 1e-7 | right,down,flip | ok damped=false",
        "nominal | elbow straight | left,up,noflip | ok damped=false",
        "nominal | elbow straight | left,up,flip | err unreachable",
        "nominal | elbow straight | left,down,noflip | ok damped=false",
        "nominal | elbow straight | left,down,flip | err unreachable",
        "nominal | elbow straight | right,up,noflip | err unreachable",
        "nominal | elbow straight | right,up,flip | err unreachable",
        "nominal | elbow straight | right,down,noflip | err unreachable",
        "nominal | elbow straight | right,down,flip | err unreachable",
        "nominal | shoulder over the base | left,up,noflip | ok damped=false",
        "nominal | shoulder over the base | left,up,flip | err unreachable",
        "nominal | shoulder over the base | left,down,noflip | ok damped=false",
        "nominal | shoulder over the base | left,down,flip | err unreachable",
        "nominal | shoulder over the base | right,up,noflip | ok damped=false",
        "nominal | shoulder over the base | right,up,flip | err unreachable",
        "nominal | shoulder over the base | right,down,noflip | ok damped=false",
        "nominal | shoulder over the base | right,down,flip | err unreachable",
        "calibrated | wrist q5 = 0 | left,up,noflip | ok damped=false",
        "calibrated | wrist q5 = 0 | left,up,flip | ok damped=false",
        "calibrated | wrist q5 = 0 | left,down,noflip | err singular",
        "calibrated | wrist q5 = 0 | left,down,flip | err singular",
        "calibrated | wrist q5 = 0 | right,up,noflip | ok damped=false",
        "calibrated | wrist q5 = 0 | right,up,flip | ok damped=false",
        "calibrated | wrist q5 = 0 | right,down,noflip | ok damped=false",
        "calibrated | wrist q5 = 0 | right,down,flip | ok damped=false",
        "calibrated | wrist q5 = 1e-7 | left,up,noflip | ok damped=false",
        "calibrated | wrist q5 = 1e-7 | left,up,flip | ok damped=false",
        "calibrated | wrist q5 = 1e-7 | left,down,noflip | err singular",
        "calibrated | wrist q5 = 1e-7 | left,down,flip | err singular",
        "calibrated | wrist q5 = 1e-7 | right,up,noflip | ok damped=false",
        "calibrated | wrist q5 = 1e-7 | right,up,flip | ok damped=false",
        "calibrated | wrist q5 = 1e-7 | right,down,noflip | ok damped=false",
        "calibrated | wrist q5 = 1e-7 | right,down,flip | ok damped=false",
        "calibrated | elbow straight | left,up,noflip | ok damped=false",
        "calibrated | elbow straight | left,up,flip | err unreachable",
        "calibrated | elbow straight | left,down,noflip | ok damped=false",
        "calibrated | elbow straight | left,down,flip | err unreachable",
        "calibrated | elbow straight | right,up,noflip | err unreachable",
        "calibrated | elbow straight | right,up,flip | err unreachable",
        "calibrated | elbow straight | right,down,noflip | err unreachable",
        "calibrated | elbow straight | right,down,flip | err unreachable",
        "calibrated | shoulder over the base | left,up,noflip | ok damped=false",
        "calibrated | shoulder over the base | left,up,flip | err unreachable",
        "calibrated | shoulder over the base | left,down,noflip | ok damped=false",
        "calibrated | shoulder over the base | left,down,flip | err unreachable",
        "calibrated | shoulder over the base | right,up,noflip | ok damped=false",
        "calibrated | shoulder over the base | right,up,flip | err unreachable",
        "calibrated | shoulder over the base | right,down,noflip | ok damped=false",
        "calibrated | shoulder over the base | right,down,flip | err unreachable",
    ];
    let mut seen_sorted = seen.clone();
    seen_sorted.sort();
    let mut exp: Vec<String> = expected.iter().map(|s| s.to_string()).collect();
    exp.sort();
    assert_eq!(seen_sorted, exp);
}

#[test]
fn unreachable_targets_and_joint_limits_are_errors() {
    let ur = UrGeometry::from_robot(&builtin::ur10()).unwrap();
    let (_, k) = models().pop().unwrap();
    let solver = Solver::new(&k, Point::Tool, Some(ur));
    let far = k.tracker_from_base() * truepose_model::pose::trans(3000.0, 0.0, 500.0);
    for b in Branch::ALL {
        assert_eq!(solver.solve_branch(&far, b), Err(IkError::Unreachable));
    }
    // A robot whose joint 1 may not pass 10°.
    let mut narrow = builtin::ur10();
    narrow.joints[0].min_deg = -10.0;
    narrow.joints[0].max_deg = 10.0;
    let kn = Kinematics::<6>::new(&narrow, &NominalFrames::paper(), &ErrorParams::zeros(6)).unwrap();
    let sn = Solver::new(&kn, Point::Tool, UrGeometry::from_robot(&narrow));
    let q = SVector::<f64, 6>::from([1.0, -1.2, 1.3, -1.6, 1.2, 0.3]);
    let branch = sn.branch_of(&q).unwrap();
    assert!(matches!(sn.solve_branch(&kn.tracker_from_tool(&q), branch), Err(IkError::JointLimit { joint: 1, .. })));
}

proptest::proptest! {
    // A fixed seed: the same 512 configurations every run, so that a failure is a change of
    // behaviour, not the draw.
    #![proptest_config(proptest::prelude::ProptestConfig {
        rng_seed: proptest::test_runner::RngSeed::Fixed(20261215),
        ..proptest::prelude::ProptestConfig::with_cases(512)
    })]
    /// FK then IK on the configuration's own branch returns its pose, on the calibrated model.
    #[test]
    fn fk_then_ik_returns_the_pose(q in proptest::array::uniform6(-3.1f64..3.1)) {
        let ur = UrGeometry::from_robot(&builtin::ur10()).unwrap();
        let q = SVector::<f64, 6>::from(q);
        proptest::prop_assume!(well_conditioned(&ur, &q));
        let (_, k) = models().pop().unwrap();
        let solver = Solver::new(&k, Point::Tool, Some(ur));
        let branch = solver.branch_of(&q).unwrap();
        let target = k.tracker_from_tool(&q);
        let sol = solver.solve_branch(&target, branch).map_err(|e| proptest::test_runner::TestCaseError::fail(e.to_string()))?;
        let e = truepose_model::pose::pose_error(&target, &k.tracker_from_tool(&sol.q));
        proptest::prop_assert!(e.fixed_rows::<3>(0).norm() <= POSITION_TOL_MM);
        proptest::prop_assert!(e.fixed_rows::<3>(3).norm() <= ORIENTATION_TOL_RAD);
        proptest::prop_assert_eq!(solver.branch_of(&sol.q), Some(branch));
        // Warm-started from a nearby configuration, the same target comes back on the same branch
        // and the same joints — where the joints are well determined by the pose: near a
        // singularity (normalised |det J| below 1e-2) the same pose is held by visibly different
        // joints (a draw found a wrist and elbow both within ~4° of straight, 0.05 rad apart).
        proptest::prop_assume!(sol.manipulability > 1e-2);
        let near = solver.solve_near(&target, &(q + SVector::repeat(0.01))).map_err(|e| proptest::test_runner::TestCaseError::fail(e.to_string()))?;
        proptest::prop_assert!((near.q - q).amax() < 1e-6, "joints {} rad off, damped {}, manipulability {}", (near.q - q).amax(), near.damped, near.manipulability);
    }
}
