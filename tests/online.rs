//! End to end over real processes and real shared memory: `truepose virtual-robot`,
//! `truepose tracker-sim` and `truepose run` on one iceoryx2 domain, checked against the virtual
//! robot's ground truth; and the controller's fault handling.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};

#[path = "support/cell.rs"]
mod cell;
#[path = "support/proc.rs"]
mod proc;
use cell::{Act, At, Spec, flags, prepare, prepare_on, read_targets, run_cell, run_spec, truth_error, write_targets};
use proc::{Proc, s};

fn scratch(name: &str) -> PathBuf {
    proc::scratch("online", name)
}

/// The worst true tool error at the hole entries and full depths (targets 4h + 1, 4h + 2; mm).
fn worst_at_holes(o: &cell::Outcome, targets: &[[f64; 7]]) -> f64 {
    o.report["targets"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| matches!(t["index"].as_u64().unwrap() % 4, 1 | 2))
        .map(|t| truth_error(o, &targets[t["index"].as_u64().unwrap() as usize], t["done_ns"].as_u64().unwrap()).0)
        .fold(0.0, f64::max)
}

#[test]
fn online_loop_brings_every_hole_within_five_hundredths() {
    let dir = scratch("holes");
    prepare(&dir);
    let program = dir.join("holes.csv");
    let targets = read_targets(&program);
    assert_eq!(targets.len(), 80);
    // Without feedback: the calibrated model alone leaves the non-geometric errors.
    let open = run_cell(&dir, "open", &program, &["--no-feedback"], &[]);
    assert!(open.ok, "{}", open.report);
    let open_worst = worst_at_holes(&open, &targets);
    eprintln!("calibrated model only: worst tool error at the holes {open_worst:.3} mm");
    assert!(open_worst >= 0.2, "the non-geometric errors should leave at least 0.2 mm: {open_worst}");
    // With feedback: every hole within 0.05 mm and 0.02°, in at most five rounds.
    let closed = run_cell(&dir, "closed", &program, &[], &[]);
    assert!(closed.ok, "{}", closed.report);
    let reports = closed.report["targets"].as_array().unwrap();
    assert_eq!(reports.len(), 80);
    let (mut worst_pos, mut worst_deg, mut holes_ok) = (0.0f64, 0.0f64, 0);
    for hole in 0..20 {
        let mut ok = true;
        for k in [1usize, 2] {
            let t = &reports[4 * hole + k];
            assert!(t["rounds"].as_u64().unwrap() <= 5);
            let (pos, lateral, angle) = truth_error(&closed, &targets[4 * hole + k], t["done_ns"].as_u64().unwrap());
            worst_pos = worst_pos.max(pos);
            worst_deg = worst_deg.max(angle);
            ok &= lateral < 0.2 && angle < 0.1;
            assert!(t["error_mm"].as_f64().unwrap() <= 0.05, "tracker-averaged error {}", t);
            assert!(t["error_deg"].as_f64().unwrap() <= 0.02, "tracker-averaged error {}", t);
        }
        holes_ok += usize::from(ok);
    }
    eprintln!("with feedback: worst true tool error {worst_pos:.4} mm {worst_deg:.4}°; holes {holes_ok}/20");
    // `run` says so itself when the virtual robot's ground truth is on the bus: over all 80
    // targets, so at least the worst of the holes, and from the same truth.
    let line = closed
        .log
        .lines()
        .find(|l| l.contains("accuracy against the virtual robot's ground truth"))
        .unwrap_or_else(|| panic!("run prints no ground-truth accuracy:\n{}", closed.log));
    let max_mm: f64 = line.split("max ").nth(1).and_then(|t| t.split(' ').next()).unwrap().parse().unwrap();
    assert!(line.contains("80 targets"), "{line}");
    assert!(max_mm >= worst_pos - 1e-4 && max_mm <= 0.1, "{line} (holes worst {worst_pos})");
    assert_eq!(holes_ok, 20);
    assert!(worst_pos <= 0.05, "{worst_pos} mm");
    assert!(worst_deg <= 0.02, "{worst_deg} deg");
}

/// The processes run on any virtual cell: on a second truth file (other errors, tilts and
/// compliance), calibrated by the demo on that truth, the online loop reaches the same accuracy.
#[test]
fn a_second_virtual_cell_reaches_the_same_online_accuracy() {
    let dir = scratch("truth2");
    let alt = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/virtual-alt.toml");
    prepare_on(&dir, Some(&alt));
    // The offline step saw this truth: the identified tilt of joint 3 is the file's 0.2°, not the
    // default cell's 0.12°.
    let cal: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("cal.json")).unwrap()).unwrap();
    let beta3 = cal["parameters"].as_array().unwrap().iter().find(|p| p["name"] == "j3.beta").unwrap()["value"]
        .as_f64()
        .unwrap();
    assert!((beta3 - 0.2).abs() < 0.03, "identified j3.beta {beta3}°");
    let program = dir.join("holes.csv");
    let targets = read_targets(&program);
    let on = |tag, run_extra| {
        run_spec(&dir, &Spec { tag, program: &program, run_extra, truth: Some(&alt), ..Spec::default() })
    };
    // The simulators run the same truth: without feedback only the (larger) non-geometric errors
    // remain — not the millimetres of another cell's geometry.
    let open = on("alt-open", &["--no-feedback"]);
    assert!(open.ok, "{}", open.report);
    let open_worst = worst_at_holes(&open, &targets);
    eprintln!("second cell, calibrated model only: worst tool error at the holes {open_worst:.3} mm");
    assert!((0.2..1.5).contains(&open_worst), "{open_worst} mm");
    let closed = on("alt-closed", &[]);
    assert!(closed.ok, "{}", closed.report);
    let reports = closed.report["targets"].as_array().unwrap();
    assert_eq!(reports.len(), 80);
    let (mut worst_pos, mut worst_deg) = (0.0f64, 0.0f64);
    for i in (0..80).filter(|i| i % 4 == 1 || i % 4 == 2) {
        let (pos, _, angle) = truth_error(&closed, &targets[i], reports[i]["done_ns"].as_u64().unwrap());
        worst_pos = worst_pos.max(pos);
        worst_deg = worst_deg.max(angle);
    }
    eprintln!("second cell, with feedback: worst true tool error {worst_pos:.4} mm {worst_deg:.4}°");
    assert!(worst_pos <= 0.05, "{worst_pos} mm");
    assert!(worst_deg <= 0.02, "{worst_deg} deg");
}

#[test]
fn faults_are_handled_as_specified() {
    let dir = scratch("faults");
    prepare(&dir);
    let all = read_targets(&dir.join("holes.csv"));
    let write = |name: &str, rows: &[[f64; 7]]| {
        let p = dir.join(name);
        let mut t = String::from("x_mm,y_mm,z_mm,qw,qx,qy,qz\n");
        for r in rows {
            t.push_str(&r.iter().map(|v| format!("{v:.9}")).collect::<Vec<_>>().join(","));
            t.push('\n');
        }
        std::fs::write(&p, t).unwrap();
        p
    };
    let short = write("short.csv", &all[..12]);
    const STALE: u64 = 1;
    const DEAD: u64 = 2;
    const OUTLIER: u64 = 4;

    // Feedback optional: a tracker killed mid-program freezes the correction, the program
    // finishes on the calibrated model, and the exit status says targets went unrefined (3).
    let kill = At { target: 4, phase: None, act: Act::KillTracker };
    let o = run_spec(
        &dir,
        &Spec { tag: "kill", program: &short, run_extra: &["--feedback-optional"], at: Some(kill), ..Spec::default() },
    );
    assert_eq!(o.code, Some(3), "{}", o.report["outcome"]);
    assert_eq!(o.report["outcome"]["kind"], "done_unrefined");
    assert!(flags(&o) & DEAD != 0, "dead tracker not reported: {}", o.report["flags_seen"]);
    assert!(o.report["targets"].as_array().unwrap().iter().any(|t| t["frozen"].as_bool().unwrap()));

    // Feedback optional, a frozen tracker (the same old sample again and again): refused as out
    // of order, flagged stale, the correction frozen.
    let o = run_cell(&dir, "freeze", &short, &["--feedback-optional"], &["--freeze-at-target", "4"]);
    assert_eq!(o.code, Some(3), "{}", o.report["outcome"]);
    assert!(flags(&o) & STALE != 0);
    assert!(flags(&o) & DEAD == 0);
    assert!(
        o.report["rejections"]["tracker_sample"]["out_of_order"].as_u64().unwrap() > 0,
        "{}",
        o.report["rejections"]
    );
    assert!(o.report["targets"].as_array().unwrap().iter().any(|t| t["frozen"].as_bool().unwrap()));

    // A 5 mm outlier burst of 1000 samples (1 s) from target 3 on — long enough to reach the
    // target's measuring phase after the move, the servo's dead time and the approach: rejected,
    // counted, and the targets still converge.
    let hdr = dir.join("loop.hlog");
    let o = run_cell(
        &dir,
        "outlier",
        &short,
        &["--hdr-log", s(&hdr)],
        &["--outlier-at-target", "3", "--outlier-mm", "5", "--outlier-count", "1000"],
    );
    assert!(o.ok, "{}", o.report);
    assert!(flags(&o) & OUTLIER != 0);
    assert!(o.report["rejections"]["tracker_sample"]["outlier"].as_u64().unwrap() > 0, "{}", o.report["rejections"]);
    // The HdrHistogram interval log: a header and tagged, base64-encoded interval histograms.
    let log = std::fs::read_to_string(&hdr).unwrap();
    assert!(log.contains("#[StartTime:"), "{log}");
    assert!(log.lines().filter(|l| l.starts_with("Tag=compute,")).count() >= 2, "{log}");
    assert!(log.lines().any(|l| l.starts_with("Tag=exposure_to_command,") && l.contains("HISTF")));
    for t in o.report["targets"].as_array().unwrap() {
        assert!(t["error_mm"].as_f64().unwrap() < 0.1, "{t}");
    }

    // SIGINT at target 5 stops the stream cleanly: the report is written, the outcome says so,
    // the exit status is 130.
    let holes = dir.join("holes.csv");
    let at = At { target: 5, phase: None, act: Act::Interrupt };
    let o = run_spec(&dir, &Spec { tag: "sigint", program: &holes, at: Some(at), ..Spec::default() });
    assert_eq!(o.code, Some(130));
    assert_eq!(o.report["outcome"]["kind"], "stopped");
    assert!(o.report["targets"].as_array().unwrap().len() < 80);

    // An unreachable target: IK fault, last command held, program stopped, non-zero exit.
    let mut rows = all[..6].to_vec();
    rows[3][0] += 3000.0;
    let bad = write("unreachable.csv", &rows);
    let o = run_cell(&dir, "unreach", &bad, &[], &[]);
    assert!(!o.ok);
    assert!(
        o.report["outcome"]["message"].as_str().unwrap().contains("IK failed at target 3"),
        "{}",
        o.report["outcome"]
    );
    assert_eq!(o.report["outcome"]["kind"], "ik_failed");
    assert_eq!(o.report["targets"].as_array().unwrap().len(), 3);
}

/// Distance of `p` from the polyline `path` (positions, mm).
fn off_path(p: &[f64; 3], path: &[[f64; 7]]) -> f64 {
    let p = nalgebra::Vector3::from(*p);
    path.windows(2)
        .map(|w| {
            let (a, b) =
                (nalgebra::Vector3::new(w[0][0], w[0][1], w[0][2]), nalgebra::Vector3::new(w[1][0], w[1][1], w[1][2]));
            let t = ((p - a).dot(&(b - a)) / (b - a).norm_squared()).clamp(0.0, 1.0);
            (p - (a + (b - a) * t)).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn streamed_programs_path_mode_and_a_dead_robot() {
    let dir = scratch("stream");
    prepare(&dir);
    let all = read_targets(&dir.join("holes.csv"));

    // A program streamed over the targets service by another process: same result as the file.
    let short = dir.join("short.csv");
    write_targets(&short, &all[..8]);
    let o = run_spec(&dir, &Spec { tag: "stream", program: &short, streamed: true, ..Spec::default() });
    assert!(o.ok, "{}", o.report);
    let reports = o.report["targets"].as_array().unwrap();
    assert_eq!(reports.len(), 8);
    for (i, t) in reports.iter().enumerate() {
        let (pos, _, _) = truth_error(&o, &all[i], t["done_ns"].as_u64().unwrap());
        assert!(pos <= 0.05, "streamed target {i}: true error {pos} mm");
    }

    // Path mode: a straight 80 mm line above the plate (waypoints every 2 mm), once with the
    // calibrated model only and once with continuous correction; the true tool's distance from
    // the line after the first 20 mm.
    let (a, b) = (all[0], all[16]);
    let n = 41;
    let line: Vec<[f64; 7]> = (0..n)
        .map(|i| {
            let t = i as f64 / (n - 1) as f64;
            std::array::from_fn(|k| if k < 3 { a[k] + (b[k] - a[k]) * t } else { a[k] })
        })
        .collect();
    let length = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt();
    assert!(length > 50.0, "{length}");
    let path = dir.join("line.csv");
    write_targets(&path, &line);
    let mut worst = [0.0f64; 2];
    for (k, (tag, extra)) in
        [("path-open", &["--mode", "path", "--no-feedback"][..]), ("path", &["--mode", "path"][..])].iter().enumerate()
    {
        let o = run_spec(&dir, &Spec { tag, program: &path, run_extra: extra, ..Spec::default() });
        assert!(o.ok, "{}", o.report);
        assert_eq!(o.report["targets"].as_array().unwrap().len(), n);
        let reports = o.report["targets"].as_array().unwrap();
        let (start, end) = (reports[0]["done_ns"].as_u64().unwrap(), reports[n - 2]["done_ns"].as_u64().unwrap());
        let from = start + ((end - start) as f64 * 20.0 / length) as u64;
        for (stamp, t) in &o.truth {
            if *stamp > from && *stamp < end {
                worst[k] = worst[k].max(off_path(&[t[0], t[1], t[2]], &line));
            }
        }
    }
    eprintln!(
        "path mode, worst distance from the line: model only {:.3} mm, with feedback {:.3} mm",
        worst[0], worst[1]
    );
    assert!(worst[0] >= 0.1, "the non-geometric errors should show off the path: {}", worst[0]);
    assert!(worst[1] <= 0.05, "path feedback should hold the line within 0.05 mm: {}", worst[1]);

    // The robot dies mid-program: the controller stops with a fault naming it, non-zero exit.
    let holes = dir.join("holes.csv");
    let o = run_spec(
        &dir,
        &Spec {
            tag: "robot-dead",
            program: &holes,
            at: Some(At { target: 5, phase: None, act: Act::KillRobot }),
            ..Spec::default()
        },
    );
    assert!(!o.ok);
    assert!(o.report["outcome"]["message"].as_str().unwrap().contains("no joint state"), "{}", o.report["outcome"]);
    assert_eq!(o.report["outcome"]["kind"], "robot_lost");
    assert!(flags(&o) & 128 != 0, "ROBOT_DEAD not raised: {}", o.report["flags_seen"]);
}

/// A process's resident memory (kB), threads and open file descriptors, from `/proc`.
fn footprint(p: &Proc) -> (u64, u64, usize) {
    let pid = p.0.id();
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let field = |name: &str| -> u64 {
        let line = status.lines().find(|l| l.starts_with(name)).unwrap();
        line.split_whitespace().nth(1).unwrap().parse().unwrap()
    };
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).unwrap().count();
    (field("VmRSS:"), field("Threads:"), fds)
}

/// The controller's status until its cycle count reaches `cycles`.
fn until_cycle(status: &truepose_bus::Subscriber<truepose_bus::ControllerStatus>, ctl: &mut Proc, cycles: u64) {
    loop {
        while let Some(st) = status.try_recv().unwrap() {
            if st.seq >= cycles {
                return;
            }
        }
        assert!(ctl.0.try_wait().unwrap().is_none(), "the controller ended before cycle {cycles}");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

/// A long run at 500 Hz through the three processes: after the warm-up (the ground-truth ring
/// full, 20 s) no process grows — `run` grew by 196 bytes a cycle (every ground-truth sample kept).
#[test]
fn a_long_run_keeps_its_memory_threads_and_files() {
    let dir = scratch("soak");
    prepare(&dir);
    let holes = read_targets(&dir.join("holes.csv"));
    let program = dir.join("long.csv");
    write_targets(&program, &holes.iter().cycle().take(holes.len() * 8).copied().collect::<Vec<_>>());
    let _slot = cell::Slot::take();
    let domain = format!("e{}soak", std::process::id());
    let robot = Proc::spawn(&["virtual-robot", "--domain", &domain], &dir.join("robot.log"));
    let tracker = Proc::spawn(&["tracker-sim", "--domain", &domain, "--rate-hz", "1000"], &dir.join("tracker.log"));
    let cal = dir.join("cal.json");
    let mut ctl = Proc::spawn(
        &[
            "run",
            "--quiet",
            "--domain",
            &domain,
            "--calibration",
            s(&cal),
            "--program",
            s(&program),
            "--branch",
            "right,up,noflip",
            "--robot-timeout-ms",
            "300",
            "--duration-s",
            "150",
        ],
        &dir.join("run.log"),
    );
    let bus = truepose_bus::Bus::new(&domain, "test-soak").unwrap();
    let status = bus.subscriber::<truepose_bus::ControllerStatus>(truepose_bus::Service::Status).unwrap();
    // 30 s and 145 s of cycles at 500 Hz (the program lasts longer: eight times the holes).
    until_cycle(&status, &mut ctl, 15_000);
    let before = [footprint(&ctl), footprint(&robot), footprint(&tracker)];
    until_cycle(&status, &mut ctl, 72_500);
    let after = [footprint(&ctl), footprint(&robot), footprint(&tracker)];
    ctl.signal(rustix::process::Signal::TERM);
    assert_eq!(ctl.wait_code(std::time::Duration::from_secs(60)), Some(130), "the run ends on the signal");
    for (name, (b, a)) in ["run", "virtual-robot", "tracker-sim"].iter().zip(before.iter().zip(&after)) {
        eprintln!("{name}: RSS {} → {} kB, threads {} → {}, files {} → {}", b.0, a.0, b.1, a.1, b.2, a.2);
        assert!(a.0 < b.0 + 1024, "{name} grew from {} to {} kB over 115 s", b.0, a.0);
        assert_eq!((a.1, a.2), (b.1, b.2), "{name}: threads or file descriptors changed");
    }
}

/// Static targets that use every round without reaching the tolerance are not `done`: with the
/// correction clamped to nothing, the calibrated model's non-geometric error (≥ 0.2 mm at the
/// holes) stays, and the run says so with its own outcome and exit status 4.
#[test]
fn targets_that_do_not_converge_end_the_run_as_not_converged() {
    let dir = scratch("unconverged");
    prepare(&dir);
    let all = read_targets(&dir.join("holes.csv"));
    let short = dir.join("short.csv");
    write_targets(&short, &all[..6]);
    let o = run_cell(&dir, "unconverged", &short, &["--rounds", "2", "--clamp-mm", "0"], &[]);
    assert_eq!(o.code, Some(4), "{}", o.report["outcome"]);
    assert_eq!(o.report["outcome"]["kind"], "done_not_converged", "{}", o.report["outcome"]);
    let reports = o.report["targets"].as_array().unwrap();
    assert_eq!(reports.len(), 6, "every target is still run and reported");
    let unconverged = reports.iter().filter(|t| t["converged"] == false).count();
    assert!(o.report["outcome"]["message"].as_str().unwrap().contains(&format!("{unconverged} targets not converged")));
}
