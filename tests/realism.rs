//! The realistic virtual cell (issue 16): what its tracker's systematic error leaves of the online
//! accuracy, path mode as the speed grows, and the tracker clock estimated from the motion — on
//! the default preset (`optical-cmm`), in process (the controller, the virtual robot and tracker
//! closed in one thread, the way `iso9283` and `simulate path` run them).

#![allow(clippy::expect_used, clippy::unwrap_used)]

#[path = "support/cell.rs"]
mod cell;
#[path = "support/proc.rs"]
mod proc;
#[path = "support/programs.rs"]
mod support;

use support::{text, truepose};
use truepose_cli::iso9283::{IsoOptions, Setup};

/// Online static correction on the optical-CMM preset: the tracker's own view converges, but the
/// true error at every ISO 9283 pose is the tracker's field there (what no averaging removes) —
/// not below it, and within 1.5× the tracker's stated accuracy.
#[test]
fn online_accuracy_is_the_trackers_field_not_better() {
    let spec = truepose_sim::VirtualCellSpec::embedded();
    assert_eq!(spec.preset, "optical-cmm");
    let stated = spec.tracker.stated_accuracy_mm.unwrap();
    let (models, _) = truepose_cli::cmd::iso9283::models_for(&spec, None, 1).unwrap();
    let o = IsoOptions { cycles: 4, ..IsoOptions::default() };
    let r = truepose_cli::iso9283::run(&Setup { spec: &spec, models: &models }, &o, &mut |_, _, _| {}).unwrap();
    let online = r.modes.iter().find(|m| m.mode == "online").unwrap();
    // The field's error at each pose, seen at the tool: the true marker there, through the field.
    let truth = truepose_model::Kinematics::<6>::new(&spec.robot, &spec.frames(), &spec.errors).unwrap();
    let marker_from_tool = truth.flange_from_marker().inverse() * truth.flange_from_tool();
    let targets = truepose_cli::iso9283::poses(models.calibrated.tracker_from_base(), &o);
    for (k, (p, t)) in online.poses.iter().zip(&targets).enumerate() {
        let m = t * marker_from_tool.inverse();
        let (fp, fr) = spec.tracker.field.apply(&m.translation.vector, &m.rotation);
        let seen = truepose_model::Pose::from_parts(fp.into(), fr) * marker_from_tool;
        let field = (seen.translation.vector - t.translation.vector).norm();
        println!(
            "P{}: true AP {:.4} mm, the field there {field:.4} mm, tracker-measured AP {:.4}",
            k + 1,
            p.ap_true_mm,
            p.ap_mm
        );
        assert!(p.ap_true_mm <= 1.5 * stated, "P{}: {} mm beyond 1.5 × {stated}", k + 1, p.ap_true_mm);
        // Not better than physics allows: the field's share is there (the repeatability, the
        // backlash and the averaged noise add a few µm either way).
        assert!(
            (p.ap_true_mm - field).abs() <= 0.5 * field + 0.01,
            "P{}: true AP {} vs field {field}",
            k + 1,
            p.ap_true_mm
        );
        // The tracker itself sees its target reached.
        assert!(p.ap_mm < p.ap_true_mm.max(0.01), "P{}: {}", k + 1, p.ap_mm);
    }
}

/// Path mode on the optical-CMM preset: the true tool's deviation from the line grows with the
/// speed (the joints' unequal servo dynamics, which no model correction removes), stays within
/// 0.1 mm at 50 mm/s, and the lag grows with speed; the tracker clock's offset, learnt from one
/// line's start and stop only, is used only once precise to 0.25 ms from three blocks of motion,
/// and is then within 3σ of the truth (the 0.2 ms of a program that moves more:
/// `crates/controller/tests/modes.rs` and the process test below).
#[test]
fn path_deviation_grows_with_speed_and_the_clock_is_found() {
    let o = truepose(&["simulate", "path", "--speeds", "20,50,100,250", "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON document");
    assert_eq!(doc["preset"], "optical-cmm");
    let rows = doc["speeds"].as_array().unwrap();
    let max: Vec<f64> = rows.iter().map(|r| r["lateral_max_mm"].as_f64().unwrap()).collect();
    let lag: Vec<f64> = rows.iter().map(|r| r["lag_mean_mm"].as_f64().unwrap()).collect();
    println!("lateral max {max:?} mm, lag {lag:?} mm");
    assert!(max[1] <= 0.1, "{} mm at 50 mm/s", max[1]);
    assert!(max[3] > max[0], "{max:?}");
    assert!(lag.windows(2).all(|w| w[1] > w[0]), "the lag grows with speed: {lag:?}");
    // One second of motion at 250 mm/s measures the offset, but from fewer blocks than the
    // estimate needs before it is used (and its 1σ carried to the line's end).
    assert!(rows[3]["clock_sigma_ms"].as_f64().is_some_and(|s| s < 1.0), "{}", rows[3]);
    for r in rows {
        let (est, truth) = (r["clock_estimated_ms"].as_f64().unwrap(), r["clock_true_ms"].as_f64().unwrap());
        let sigma = r["clock_sigma_ms"].as_f64();
        if r["clock_applied"].as_bool().unwrap() {
            let sigma = sigma.unwrap();
            assert!(sigma <= 0.25, "{r}");
            let v = &r["speed_mm_s"];
            assert!((est - truth).abs() <= 3.0 * sigma, "clock {est} ± {sigma} ms, true {truth} ms at {v} mm/s");
        } else {
            assert!(est == 0.0, "not established, so not used: {r}");
        }
    }
}

/// Through the processes: a tracker clock 2 ms ahead of the robot's and drifting 50 ppm is found
/// by `run` from the motion between static targets to within 0.2 ms, and the targets are reached
/// as the tracker's field allows (within 1.5× its stated accuracy).
#[test]
fn a_tracker_clock_2_ms_off_drifting_50_ppm_is_found_by_run() {
    let dir = proc::scratch("realism", "clock");
    cell::prepare(&dir);
    let all = cell::read_targets(&dir.join("holes.csv"));
    // 40 targets (about 30 s): long enough for the drift to be fitted (its blocks span 10 s).
    let program = dir.join("forty.csv");
    cell::write_targets(&program, &all[..40]);
    let spec = cell::Spec {
        tag: "clock",
        program: &program,
        tracker_extra: &["--clock-offset-ms", "2", "--clock-drift-ppm", "50"],
        ..cell::Spec::default()
    };
    let o = cell::run_spec(&dir, &spec);
    assert!(o.ok, "{}\n{}", o.report["outcome"], o.log);
    let c = &o.report["tracker_clock"];
    assert_eq!(c["applied"], true, "{c}");
    // The tracker says when its clock started to drift: `clock +2 ms at T0 ns drifting +50 ppm`.
    let truth = cell::tracker_clock_truth(&dir, "clock", c["at_ns"].as_f64().unwrap());
    let est = c["offset_ms"].as_f64().unwrap();
    println!("tracker clock: estimated {est:.4} ms, true {truth:.4} ms: {c}");
    assert!((est - truth).abs() <= 0.2, "estimated {est} ms, true {truth} ms: {c}");
    let stated = truepose_sim::VirtualCellSpec::embedded().tracker.stated_accuracy_mm.unwrap();
    for (i, t) in o.report["targets"].as_array().unwrap().iter().enumerate() {
        let (pos, _, _) = cell::truth_error(&o, &all[i], t["done_ns"].as_u64().unwrap());
        assert!(pos <= 1.5 * stated, "target {i}: true error {pos} mm");
    }
}
