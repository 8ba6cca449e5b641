//! Compensation end to end: `truepose compensate` on real files, and the multi-hole insertion
//! that fails with nominal kinematics and succeeds with calibrated ones.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use nalgebra::SVector;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use truepose_cli::multihole::{Plate, run};
use truepose_io::calfile::CalibrationFile;
use truepose_model::{Kinematics, Point, Pose};

const BIN: &str = env!("CARGO_BIN_EXE_truepose");
const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("truepose-comp-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn truepose(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("run truepose")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A calibration of the virtual cell, made by the binary.
fn calibration(dir: &Path) -> PathBuf {
    let meas = dir.join("meas.csv");
    let cal = dir.join("cal.json");
    assert!(truepose(&["simulate", "paper", "--seed", "4", "--save-data", s(&meas)]).status.success());
    let robot = Path::new(ROOT).join("config/robots/ur10.toml");
    let cell = Path::new(ROOT).join("config/cells/paper.toml");
    let o = truepose(&["calibrate", "--robot", s(&robot), "--cell", s(&cell), "--data", s(&meas), "--out", s(&cal)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    cal
}

fn write_targets(path: &Path, poses: &[Pose]) {
    std::fs::write(path, truepose_io::write_poses(poses)).unwrap();
}

fn joints_rows(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path).unwrap().lines().skip(1).map(|l| l.split(',').map(str::to_owned).collect()).collect()
}

fn q_of(row: &[String]) -> SVector<f64, 6> {
    SVector::from_fn(|i, _| row[i].parse::<f64>().unwrap().to_radians())
}

#[test]
fn compensated_joints_reach_the_targets_on_the_calibrated_model() {
    let dir = scratch("reach");
    let cal = calibration(&dir);
    let model: Kinematics<6> = CalibrationFile::load(&cal).unwrap().model().unwrap();
    let qs: Vec<SVector<f64, 6>> =
        (0..25).map(|i| SVector::from([0.3 + 0.01 * i as f64, -1.3, 1.4, -1.7, 1.2 - 0.02 * i as f64, 0.4])).collect();
    for (point, flag, frame) in
        [(Point::Marker, "marker", "tracker"), (Point::Tool, "tool", "tracker"), (Point::Tool, "tool", "base")]
    {
        let poses: Vec<Pose> = qs
            .iter()
            .map(|q| {
                let t = model.tracker_from(point, q);
                if frame == "base" { model.tracker_from_base().inverse() * t } else { t }
            })
            .collect();
        let targets = dir.join(format!("targets-{flag}-{frame}.csv"));
        write_targets(&targets, &poses);
        let out = dir.join(format!("joints-{flag}-{frame}.csv"));
        let o = truepose(&[
            "compensate",
            "--calibration",
            s(&cal),
            "--targets",
            s(&targets),
            "--out",
            s(&out),
            "--point",
            flag,
            "--frame",
            frame,
            "--branch",
            "right,up,noflip",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let header = std::fs::read_to_string(&out).unwrap().lines().next().unwrap().to_owned();
        assert_eq!(
            header,
            "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,nominal_dx_mm,nominal_dy_mm,nominal_dz_mm,nominal_error_mm,nominal_error_deg,status,branch"
        );
        let rows = joints_rows(&out);
        assert_eq!(rows.len(), qs.len());
        for (row, q) in rows.iter().zip(&qs) {
            assert_eq!(row[11], "ok");
            let got = q_of(row);
            // The joints reproduce the target through the calibrated model (to the file's 1e-9° resolution).
            let e = truepose_model::pose::pose_error(&model.tracker_from(point, q), &model.tracker_from(point, &got));
            assert!(e.fixed_rows::<3>(0).norm() < 1e-6, "{flag}/{frame}: {e:?}");
            // The nominal model would have missed by millimetres (the paper's injected errors).
            let dev: f64 = row[9].parse().unwrap();
            assert!(dev > 1.0, "nominal deviation {dev}");
        }
    }
}

#[test]
fn an_unreachable_target_fails_by_row_and_writes_nothing_unless_keep_going() {
    let dir = scratch("unreachable");
    let cal = calibration(&dir);
    let model: Kinematics<6> = CalibrationFile::load(&cal).unwrap().model().unwrap();
    let q = SVector::<f64, 6>::from([0.3, -1.3, 1.4, -1.7, 1.2, 0.4]);
    let good = model.tracker_from_marker(&q);
    let far = model.tracker_from_base() * truepose_model::pose::trans(4000.0, 0.0, 0.0);
    let targets = dir.join("targets.csv");
    write_targets(&targets, &[good, far, good]);
    let out = dir.join("joints.csv");
    let o = truepose(&["compensate", "--calibration", s(&cal), "--targets", s(&targets), "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("targets.csv: line 3") && err.contains("unreachable"), "{err}");
    assert!(!out.exists(), "no joints file on a failed program");
    let o =
        truepose(&["compensate", "--calibration", s(&cal), "--targets", s(&targets), "--out", s(&out), "--keep-going"]);
    assert!(o.status.success());
    let rows = joints_rows(&out);
    assert_eq!(rows.len(), 3);
    assert_eq!(rows[0][11], "ok");
    assert!(rows[1][..6].iter().all(String::is_empty), "no made-up joints: {:?}", rows[1]);
    assert!(rows[1][11].contains("unreachable"));
    assert_eq!(rows[2][11], "ok");
    // Bad input: a bad branch name, a broken targets file.
    let o = truepose(&[
        "compensate",
        "--calibration",
        s(&cal),
        "--targets",
        s(&targets),
        "--out",
        s(&out),
        "--branch",
        "up,left",
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--branch"));
    std::fs::write(&targets, "x_mm,y_mm,z_mm,qw,qx,qy\n1,2,3,1,0,0\n").unwrap();
    let o =
        truepose(&["compensate", "--calibration", s(&cal), "--targets", s(&targets), "--out", s(&dir.join("x.csv"))]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing column `qz`"));
    assert!(!dir.join("x.csv").exists());
}

#[test]
fn multi_hole_fails_with_nominal_joints_and_succeeds_with_calibrated_ones() {
    let truth = truepose_sim::VirtualCellSpec::embedded();
    let plate = Plate::for_truth(&truth);
    let (mut nominal, mut calibrated, mut holes) = (0, 0, 0);
    for seed in 1..=10 {
        let r = run(&truth, seed, &plate, 30).unwrap();
        eprintln!(
            "seed {seed}: nominal {}/{} calibrated {}/{} (lateral max {:.3} mm)",
            r.nominal.succeeded,
            r.nominal.holes,
            r.calibrated.succeeded,
            r.calibrated.holes,
            r.calibrated.lateral_max_mm
        );
        assert_eq!(r.calibrated.unsolved, 0);
        nominal += r.nominal.succeeded;
        calibrated += r.calibrated.succeeded;
        holes += r.nominal.holes;
    }
    assert_eq!(holes, 200);
    assert!(nominal * 5 < holes, "nominal joints should fail most holes: {nominal}/{holes}");
    assert!(calibrated * 100 >= 95 * holes, "calibrated joints: {calibrated}/{holes}");
}
