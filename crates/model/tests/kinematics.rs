//! Forward kinematics and analytic Jacobians against independent references: an elementary
//! product of transforms, central finite differences, and the standard-DH table of the same robot.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use approx::assert_relative_eq;
use nalgebra::{SVector, Vector6};
use truepose_model::builtin;
use truepose_model::params::{ParamId, ParamKind, param_count};
use truepose_model::pose::{Pose, error_transform, from_rot, pose_error, rot_x, rot_y, rot_z, trans};
use truepose_model::{Convention, ErrorParams, Kinematics, NominalFrames, ParamJacobian, Point, RobotDescription};

/// Central-difference step (mm or rad): truncation ~h², rounding ~eps·|p|/h, both < 1e-7 here.
const FD_STEP: f64 = 1e-5;
/// Agreement required between analytic and finite-difference columns (mm or rad per unit).
const FD_TOL: f64 = 2e-6;

/// A deterministic pseudo-random sequence (no dev-dependency needed for a handful of numbers).
fn lcg(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

fn random_errors(dof: usize, seed: &mut u64) -> ErrorParams {
    let mut e = ErrorParams::zeros(dof);
    for i in 0..param_count(dof) {
        let id = ParamId::from_index(dof, i).expect("in range");
        let scale = match id.unit() {
            truepose_model::ParamUnit::Length => 0.8,
            truepose_model::ParamUnit::Angle => 0.8_f64.to_radians(),
        };
        e.as_mut_slice()[i] = scale * lcg(seed);
    }
    e
}

fn random_q(seed: &mut u64) -> SVector<f64, 6> {
    SVector::<f64, 6>::from_fn(|_, _| 3.0 * lcg(seed))
}

fn cell_frames() -> NominalFrames {
    let mut f = NominalFrames::paper();
    f.tracker_from_base *= from_rot(rot_z(0.3) * rot_x(-0.1));
    f.flange_from_marker = trans(12.0, -7.0, 100.0) * from_rot(rot_y(0.2));
    f.tool = (truepose_model::ToolParent::Marker, trans(0.0, 5.0, 140.0));
    f
}

/// The chain written out transform by transform, straight from the definitions.
fn reference_marker(robot: &RobotDescription, f: &NominalFrames, e: &ErrorParams, q: &SVector<f64, 6>) -> Pose {
    let v = e.as_slice();
    let mut t = f.tracker_from_base * error_transform(v[0], v[1], v[2], v[3], v[4], v[5]);
    for (i, row) in robot.joints.iter().enumerate() {
        let k = 6 + 5 * i;
        let alpha = row.alpha_deg.to_radians() + v[k];
        let a = row.a_mm + v[k + 1];
        let d = row.d_mm + v[k + 2];
        let theta = row.theta_deg.to_radians() + v[k + 3] + q[i];
        let beta = row.beta_deg.to_radians() + v[k + 4];
        t *= match robot.convention {
            Convention::ModifiedDh => {
                from_rot(rot_x(alpha))
                    * trans(a, 0.0, 0.0)
                    * from_rot(rot_y(beta))
                    * from_rot(rot_z(theta))
                    * trans(0.0, 0.0, d)
            }
            Convention::StandardDh => {
                from_rot(rot_z(theta))
                    * trans(0.0, 0.0, d)
                    * trans(a, 0.0, 0.0)
                    * from_rot(rot_x(alpha))
                    * from_rot(rot_y(beta))
            }
        };
    }
    let m = &v[v.len() - 6..];
    t * f.flange_from_marker * error_transform(m[0], m[1], m[2], m[3], m[4], m[5])
}

fn robots() -> Vec<RobotDescription> {
    let mut tilted = builtin::ur10();
    tilted.joints[2].beta_deg = 0.7;
    vec![builtin::ur10(), builtin::ur10_paper(), builtin::ur10_standard_dh(), tilted]
}

#[test]
fn fast_forward_kinematics_matches_the_elementary_product() {
    let mut seed = 1;
    let f = cell_frames();
    for robot in robots() {
        for _ in 0..50 {
            let e = random_errors(6, &mut seed);
            let q = random_q(&mut seed);
            let k = Kinematics::<6>::new(&robot, &f, &e).expect("model");
            let reference = reference_marker(&robot, &f, &e, &q);
            assert_relative_eq!(k.tracker_from_marker(&q), reference, epsilon = 1e-9);
            let mut ws = ParamJacobian::new(6);
            assert_relative_eq!(k.jacobian_params(&q, &mut ws), reference, epsilon = 1e-9);
            let (flange, _) = k.joint_frames(&q);
            assert_relative_eq!(flange, k.tracker_from_flange(&q), epsilon = 1e-12);
            assert_relative_eq!(
                k.tracker_from(Point::Tool, &q),
                k.tracker_from_marker(&q) * trans(0.0, 5.0, 140.0),
                epsilon = 1e-9
            );
        }
    }
}

#[test]
fn standard_and_modified_dh_tables_describe_the_same_ur10() {
    let f = NominalFrames::paper();
    let zero = ErrorParams::zeros(6);
    let modified = Kinematics::<6>::new(&builtin::ur10_paper(), &f, &zero).expect("model");
    let standard = Kinematics::<6>::new(&builtin::ur10_standard_dh(), &f, &zero).expect("model");
    let mut seed = 7;
    for _ in 0..100 {
        let q = random_q(&mut seed);
        let a = modified.tracker_from_flange(&q);
        let b = standard.tracker_from_flange(&q);
        assert_relative_eq!(a.translation.vector, b.translation.vector, epsilon = 1e-9);
        // Same flange axis z; the DH conventions may differ only by a fixed turn about it.
        assert_relative_eq!(a.rotation.matrix().column(2), b.rotation.matrix().column(2), epsilon = 1e-12);
    }
}

fn fd_column(k_of: impl Fn(f64) -> Pose) -> Vector6<f64> {
    let plus = k_of(FD_STEP);
    let minus = k_of(-FD_STEP);
    pose_error(&plus, &minus) / (2.0 * FD_STEP)
}

#[test]
fn parameter_jacobian_matches_central_differences() {
    let f = cell_frames();
    let mut seed = 3;
    let mut ws = ParamJacobian::new(6);
    for robot in robots() {
        for _ in 0..10 {
            let e = random_errors(6, &mut seed);
            let q = random_q(&mut seed);
            let k = Kinematics::<6>::new(&robot, &f, &e).expect("model");
            k.jacobian_params(&q, &mut ws);
            for i in 0..param_count(6) {
                let col = fd_column(|h| {
                    let mut e2 = e.clone();
                    e2.as_mut_slice()[i] += h;
                    Kinematics::<6>::new(&robot, &f, &e2).expect("model").tracker_from_marker(&q)
                });
                let id = ParamId::from_index(6, i).expect("in range");
                assert!(
                    (ws.cols[i] - col).amax() < FD_TOL * (1.0 + col.amax()),
                    "{} ({:?}): analytic {:?} vs fd {:?}",
                    id,
                    robot.convention,
                    ws.cols[i].transpose(),
                    col.transpose()
                );
            }
        }
    }
}

#[test]
fn joint_jacobian_matches_central_differences_and_theta_columns() {
    let f = cell_frames();
    let mut seed = 11;
    let mut ws = ParamJacobian::new(6);
    for robot in robots() {
        let e = random_errors(6, &mut seed);
        let k = Kinematics::<6>::new(&robot, &f, &e).expect("model");
        for _ in 0..10 {
            let q = random_q(&mut seed);
            for point in [Point::Flange, Point::Marker, Point::Tool] {
                let (pose, j) = k.jacobian_joints(point, &q);
                assert_relative_eq!(pose, k.tracker_from(point, &q), epsilon = 1e-9);
                for c in 0..6 {
                    let col = fd_column(|h| {
                        let mut q2 = q;
                        q2[c] += h;
                        k.tracker_from(point, &q2)
                    });
                    assert!((j.column(c) - col).amax() < FD_TOL * (1.0 + col.amax()), "{point:?} joint {c}");
                }
            }
            // The joint columns are the θ columns of the parameter Jacobian (marker point).
            let (_, j) = k.jacobian_joints(Point::Marker, &q);
            k.jacobian_params(&q, &mut ws);
            for c in 0..6 {
                let idx = ParamId::joint(c as u8 + 1, ParamKind::Theta).index(6).expect("in range");
                assert_relative_eq!(j.column(c).into_owned(), ws.cols[idx], epsilon = 1e-9);
            }
        }
    }
}

#[test]
fn a_model_can_move_into_a_real_time_thread() {
    // Allocation-freedom is counted in tests/alloc.rs; here the type is Send + Sync + Clone.
    fn assert_send<T: Send + Sync + Clone>() {}
    assert_send::<Kinematics<6>>();
}

mod chain_origins {
    use nalgebra::SVector;
    use rand::{RngExt, SeedableRng};
    use truepose_model::pose::{from_rot, rot_z};
    use truepose_model::{ErrorParams, Kinematics, NominalFrames, ParamId, ParamUnit, Pose, builtin};

    /// The joint-origin form against `base_from_flange`, both conventions, every error parameter
    /// nonzero (tilts β included), random joints.
    #[test]
    fn chain_origins_rebuild_base_from_flange() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(17);
        for robot in [builtin::ur10(), builtin::ur10_standard_dh()] {
            let n = robot.dof();
            let mut errors = ErrorParams::zeros(n);
            for (i, v) in errors.as_mut_slice().iter_mut().enumerate() {
                let id = ParamId::from_index(n, i).unwrap();
                *v = match id.unit() {
                    ParamUnit::Length => rng.random_range(-3.0..3.0),
                    ParamUnit::Angle => rng.random_range(-0.5_f64..0.5).to_radians(),
                };
            }
            let model = Kinematics::<6>::new(&robot, &NominalFrames::paper(), &errors).unwrap();
            let (origins, tail) = model.chain_origins();
            let mut worst = (0.0f64, 0.0f64);
            for _ in 0..500 {
                let q = SVector::<f64, 6>::from_fn(|_, _| rng.random_range(-6.3..6.3));
                let mut t = Pose::identity();
                for (o, qi) in origins.iter().zip(q.iter()) {
                    t = t * o * from_rot(rot_z(*qi));
                }
                t *= tail;
                let want = model.base_from_flange(&q);
                worst.0 = worst.0.max((t.translation.vector - want.translation.vector).norm());
                worst.1 = worst.1.max((t.rotation.matrix() - want.rotation.matrix()).norm());
            }
            println!("{:?}: joint-origin form within {:.1e} mm, {:.1e} (rotation)", robot.convention, worst.0, worst.1);
            assert!(worst.0 < 1e-9 && worst.1 < 1e-12, "{:?}: {worst:?}", robot.convention);
        }
    }
}
