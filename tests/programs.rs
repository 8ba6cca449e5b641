//! Offline programs in, compensated programs out (issue 13): per-target IK branches
//! (`--branch each`, the program's joints beside the targets) through `compensate` and `run`.

#![allow(clippy::expect_used, clippy::unwrap_used)]

#[path = "support/programs.rs"]
mod support;

use nalgebra::SVector;
use support::*;
use truepose_model::Pose;

#[test]
fn targets_on_all_eight_branches_solve_each_on_its_own_or_on_their_joints_branch() {
    let dir = scratch("branches");
    let (cal, truth) = calibration(&dir);
    let (calibrated, _, ur) = models(&cal);
    let set = spread(&ur, calibrated.limits(), 40, 7);
    let qs: Vec<SVector<f64, 6>> = set.iter().map(|(q, _)| *q).collect();
    let poses: Vec<Pose> = qs.iter().map(|q| calibrated.tracker_from_tool(q)).collect();
    let plain = dir.join("targets.csv");
    targets_csv(&plain, &poses, None);

    // Without a branch: the first target's is kept, and the others fail naming it.
    let out = dir.join("locked.csv");
    let o = truepose(&["compensate", "--calibration", s(&cal), "--targets", s(&plain), "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("locked onto by the first target") || t.contains("the program's branch"), "{t}");
    assert!(t.contains("it solves on"), "{t}");
    assert!(!out.exists(), "nothing written");

    // --branch each: every target.
    let out = dir.join("each.csv");
    let o = truepose(&[
        "compensate",
        "--calibration",
        s(&cal),
        "--targets",
        s(&plain),
        "--out",
        s(&out),
        "--branch",
        "each",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("branch: each target its own"), "{}", text(&o));
    let got = rows(&out);
    assert_eq!(got.len(), poses.len());
    let (mut sum, mut worst) = (0.0, 0.0f64);
    for ((q, _), target) in got.iter().zip(&poses) {
        let q = q.expect("every target solved");
        let model_err = (calibrated.tracker_from_tool(&q).translation.vector - target.translation.vector).norm();
        assert!(model_err < 1e-5, "{model_err}");
        let e = (truth.tracker_from_tool(&q).translation.vector - target.translation.vector).norm();
        sum += e;
        worst = worst.max(e);
    }
    let mean = sum / poses.len() as f64;
    println!(
        "--branch each: {} targets on 8 branches, true tool error mean {mean:.4} mm, max {worst:.4} mm",
        poses.len()
    );
    // The accuracy floor of the calibration over the whole workspace (held-out error of this
    // calibration: about 0.05 mm per axis).
    assert!(mean < 0.15 && worst < 0.5, "true error mean {mean:.4} mm, max {worst:.4} mm");

    // The program's joints beside each target: every target on its joints' branch.
    let hinted = dir.join("hinted.csv");
    targets_csv(&hinted, &poses, Some(&qs));
    let out = dir.join("hinted-out.csv");
    let o = truepose(&["compensate", "--calibration", s(&cal), "--targets", s(&hinted), "--out", s(&out)]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains(&format!("({} with the program's joints)", poses.len())), "{}", text(&o));
    for ((q, branch), (q0, b)) in rows(&out).iter().zip(&set) {
        assert_eq!(branch, &b.to_string());
        let q = q.unwrap();
        assert!((q - q0).amax() < 0.05, "seeded at the program's joints: {:?} vs {:?}", q, q0);
    }
}

#[test]
fn run_takes_the_branch_of_the_programs_joints_and_refuses_a_program_on_two() {
    let dir = scratch("runbranch");
    let (cal, _) = calibration(&dir);
    let (calibrated, _, ur) = models(&cal);
    let set = spread(&ur, calibrated.limits(), 1, 5);
    let two: Vec<_> = set.iter().take(2).collect();
    assert_ne!(two[0].1, two[1].1);
    let poses: Vec<Pose> = two.iter().map(|(q, _)| calibrated.tracker_from_tool(q)).collect();
    let qs: Vec<SVector<f64, 6>> = two.iter().map(|(q, _)| *q).collect();
    let f = dir.join("two.csv");
    targets_csv(&f, &poses, Some(&qs));
    let o = truepose(&[
        "run",
        "--calibration",
        s(&cal),
        "--program",
        s(&f),
        "--domain",
        "truepose-test-runbranch",
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("lie on 2 IK branches") && t.contains("(from line 2)") && t.contains("(from line 3)"), "{t}");
}
