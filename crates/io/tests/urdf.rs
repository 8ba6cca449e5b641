//! The URDF export read by an independent parser (`urdf-rs`) and its forward kinematics computed
//! from the parsed joints alone — origins composed as URDF defines them (`xyz`, then fixed-axis
//! `rpy`: `R = Rz(yaw) Ry(pitch) Rx(roll)`), each joint turning about its parsed axis — against
//! truepose's FK of the same calibrated model: the marker and the tool in the tracker frame.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use nalgebra::{Isometry3, SVector, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use std::collections::HashMap;
use truepose_io::urdf::{EFFORT_VELOCITY_PLACEHOLDER, write_urdf};
use truepose_model::pose::{error_transform, trans};
use truepose_model::{ErrorParams, Kinematics, NominalFrames, ParamId, Pose, RobotDescription, ToolParent, builtin};

/// Position agreement required (mm).
const POS_TOL_MM: f64 = 1e-6;
/// Rotation agreement required (rad).
const ROT_TOL_RAD: f64 = 1e-9;

/// How an `rpy` is turned into a rotation: URDF's order, or a wrong one (to show the test sees it).
#[derive(Clone, Copy, PartialEq)]
enum RpyOrder {
    /// `Rz(yaw) Ry(pitch) Rx(roll)` (URDF).
    Urdf,
    /// `Rx(roll) Ry(pitch) Rz(yaw)` (wrong).
    Reversed,
}

fn rotation(rpy: [f64; 3], order: RpyOrder) -> UnitQuaternion<f64> {
    let r = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), rpy[0]);
    let p = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), rpy[1]);
    let y = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rpy[2]);
    match order {
        RpyOrder::Urdf => y * p * r,
        RpyOrder::Reversed => r * p * y,
    }
}

/// The parsed tree: for each child link, its joint.
struct Tree<'a> {
    by_child: HashMap<&'a str, &'a urdf_rs::Joint>,
}

impl<'a> Tree<'a> {
    fn new(robot: &'a urdf_rs::Robot) -> Self {
        Self { by_child: robot.joints.iter().map(|j| (j.child.link.as_str(), j)).collect() }
    }

    /// `root_from_link(q)` in metres, joints `joint_<i>` taking `q[i-1]`.
    fn root_from(&self, link: &str, q: &SVector<f64, 6>, order: RpyOrder) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        let mut at = link;
        while let Some(j) = self.by_child.get(at) {
            let o = &j.origin;
            let mut step =
                Isometry3::from_parts(Translation3::new(o.xyz[0], o.xyz[1], o.xyz[2]), rotation(o.rpy.0, order));
            if j.joint_type == urdf_rs::JointType::Revolute {
                let i: usize = j.name.strip_prefix("joint_").unwrap().parse().unwrap();
                let axis = nalgebra::Unit::new_normalize(Vector3::from(j.axis.xyz.0));
                step *= UnitQuaternion::from_axis_angle(&axis, q[i - 1]);
            }
            t = step * t;
            at = j.parent.link.as_str();
        }
        assert_eq!(at, "tracker", "every link hangs from the tracker frame");
        t
    }
}

/// Position (mm) and rotation (rad) differences of a URDF pose (m) against a truepose pose (mm).
fn difference(urdf_m: &Isometry3<f64>, ours_mm: &Pose) -> (f64, f64) {
    let pos = (urdf_m.translation.vector * 1e3 - ours_mm.translation.vector).norm();
    let r = urdf_m.rotation.inverse() * UnitQuaternion::from_rotation_matrix(&ours_mm.rotation);
    // The angle from the vector part: exact for small angles (acos of w is not).
    (pos, 2.0 * r.imag().norm().atan2(r.w.abs()))
}

/// A UR10 description with a calibration's kind of errors: tilts of a few tenths of a degree on
/// joints 2–4, offsets of a few mm, base and marker errors (the base's turns only if `base_turns`:
/// without them `tracker_from_base` keeps its nominal rotation); the base nominally at
/// `tracker_from_base` and a tool off the marker.
fn calibrated(robot: &RobotDescription, tracker_from_base: Pose, base_turns: bool, seed: u64) -> Kinematics<6> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut e = ErrorParams::zeros(6);
    let mut set = |name: &str, v: f64| assert!(e.set(ParamId::parse(name, 6).unwrap(), v), "{name}");
    for j in 1..=6 {
        set(&format!("j{j}.a"), rng.random_range(-3.0..3.0));
        set(&format!("j{j}.d"), rng.random_range(-3.0..3.0));
        set(&format!("j{j}.alpha"), rng.random_range(-0.1_f64..0.1).to_radians());
        set(&format!("j{j}.theta"), rng.random_range(-0.1_f64..0.1).to_radians());
    }
    for j in 2..=4 {
        let b: f64 = rng.random_range(0.2..0.5) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        set(&format!("j{j}.beta"), b.to_radians());
    }
    for site in ["base", "marker"] {
        for k in ["x", "y", "z"] {
            set(&format!("{site}.{k}"), rng.random_range(-5.0..5.0));
        }
        for k in ["alpha", "beta", "gamma"] {
            let v = rng.random_range(-0.5_f64..0.5).to_radians();
            set(&format!("{site}.{k}"), if site == "base" && !base_turns { 0.0 } else { v });
        }
    }
    let nominal = NominalFrames {
        tracker_from_base,
        flange_from_marker: error_transform(10.0, -20.0, 100.0, 0.0, 0.0, 0.7),
        tool: (ToolParent::Marker, error_transform(5.0, 0.0, 150.0, 0.3, -1.2, 0.1)),
    };
    Kinematics::new(robot, &nominal, &e).unwrap()
}

/// Parses the URDF of `model`, checks its links, joints and limits, and returns the worst FK
/// differences over 200 configurations within the limits: `[marker, tool]` as (mm, rad).
fn check(model: &Kinematics<6>, what: &str) -> [(f64, f64); 2] {
    let xml = write_urdf("UR10 calibrated", model, &["a note".into()]);
    let robot = urdf_rs::read_from_string(&xml).unwrap();
    assert_eq!(robot.name, "UR10 calibrated");
    let mut links: Vec<&str> = robot.links.iter().map(|l| l.name.as_str()).collect();
    links.sort_unstable();
    assert_eq!(
        links,
        [
            "base_link",
            "flange",
            "link_1",
            "link_2",
            "link_3",
            "link_4",
            "link_5",
            "link_6",
            "marker",
            "tool",
            "tracker"
        ]
    );
    let revolute: Vec<&urdf_rs::Joint> =
        robot.joints.iter().filter(|j| j.joint_type == urdf_rs::JointType::Revolute).collect();
    assert_eq!(revolute.len(), 6);
    assert_eq!(robot.joints.len(), 10);
    let (effort, velocity) = EFFORT_VELOCITY_PLACEHOLDER;
    for (i, (lo, hi)) in model.limits().iter().enumerate() {
        let j = revolute.iter().find(|j| j.name == format!("joint_{}", i + 1)).unwrap();
        assert_eq!(j.axis.xyz.0, [0.0, 0.0, 1.0]);
        // Bit for bit: the limits are written in the shortest round-trip form.
        assert_eq!((j.limit.lower, j.limit.upper), (*lo, *hi), "{}", j.name);
        assert_eq!((j.limit.effort, j.limit.velocity), (effort, velocity));
        assert_eq!(j.parent.link, if i == 0 { "base_link".to_owned() } else { format!("link_{i}") });
    }

    let tree = Tree::new(&robot);
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let (mut worst, mut wrong_order_best) = ([(0.0f64, 0.0f64); 2], f64::INFINITY);
    for _ in 0..200 {
        let q = SVector::<f64, 6>::from_fn(|i, _| {
            let (lo, hi) = model.limits()[i];
            rng.random_range(lo..hi)
        });
        for (k, (link, ours)) in
            [("marker", model.tracker_from_marker(&q)), ("tool", model.tracker_from_tool(&q))].iter().enumerate()
        {
            let (p, r) = difference(&tree.root_from(link, &q, RpyOrder::Urdf), ours);
            worst[k] = (worst[k].0.max(p), worst[k].1.max(r));
            let (p_wrong, _) = difference(&tree.root_from(link, &q, RpyOrder::Reversed), ours);
            wrong_order_best = wrong_order_best.min(p_wrong);
        }
    }
    println!(
        "{what}: URDF FK vs truepose, 200 configurations: marker {:.2e} mm / {:.2e} rad, tool {:.2e} mm / {:.2e} rad; \
         with the rpy order reversed at best {wrong_order_best:.1} mm off",
        worst[0].0, worst[0].1, worst[1].0, worst[1].1
    );
    for (k, name) in ["marker", "tool"].iter().enumerate() {
        assert!(worst[k].0 < POS_TOL_MM, "{what}, {name}: {:e} mm", worst[k].0);
        assert!(worst[k].1 < ROT_TOL_RAD, "{what}, {name}: {:e} rad", worst[k].1);
    }
    // The comparison can fail: the same origins read in the wrong rpy order are far off.
    assert!(wrong_order_best > 1.0, "{what}: {wrong_order_best} mm");
    worst
}

#[test]
fn the_parsed_urdf_has_truepose_fk_for_marker_and_tool() {
    let base = trans(2000.0, -1500.0, 300.0) * error_transform(0.0, 0.0, 0.0, 0.02, -0.03, 2.4);
    check(&calibrated(&builtin::ur10(), base, true, 11), "UR10 modified DH");
    check(&calibrated(&builtin::ur10_standard_dh(), base, true, 12), "UR10 standard DH");
}

/// A base standing at and next to URDF's gimbal lock (pitch ±90°), where roll and yaw are not
/// separately determined and an `asin` pitch loses half its digits.
#[test]
fn a_base_at_gimbal_lock_is_written_exactly() {
    use truepose_model::pose::{from_rot, rot_x, rot_y, rot_z};
    let half_pi = std::f64::consts::FRAC_PI_2;
    for (i, pitch) in [half_pi, -half_pi, half_pi - 1e-9, -half_pi + 3e-8].into_iter().enumerate() {
        let base = trans(1000.0, 500.0, -200.0) * from_rot(rot_z(0.7) * rot_y(pitch) * rot_x(-0.4));
        check(&calibrated(&builtin::ur10(), base, false, 20 + i as u64), &format!("base pitch {pitch}"));
    }
}
