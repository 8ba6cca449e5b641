//! The calibration tools (issue 15) through the binary: planned poses, ISO 9283 on the virtual
//! cell, the report (files, content, and — with Chromium installed — rendered in a real headless
//! browser with no system fonts).

#![allow(clippy::expect_used, clippy::unwrap_used)]

#[path = "support/programs.rs"]
mod support;

use std::process::Command;
use support::{calibration, s, scratch, text, truepose};

#[test]
fn plan_poses_writes_a_plan_better_than_random_and_refuses_what_it_cannot_do() {
    let dir = scratch("plan");
    let out = dir.join("plan.csv");
    let o = truepose(&["plan-poses", "--count", "15", "--pool", "1500", "--out", s(&out), "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON document");
    assert_eq!(doc["count"], 15);
    let (p, r) = (doc["planned"]["o1"].as_f64().unwrap(), doc["random"]["o1"].as_f64().unwrap());
    assert!(p > r, "O1 planned {p} random {r}");
    let params = doc["parameters"].as_array().unwrap();
    let worse = params
        .iter()
        .filter(|q| q["sigma_planned"].as_f64().unwrap() > q["sigma_random"].as_f64().unwrap() * 1.0001)
        .count();
    assert!(worse < params.len() / 4, "{worse} of {} parameters worse than random", params.len());
    // The plan reads back as a joints file of 15 rows within the limits.
    let rows = truepose_io::read_joints::<6>(&out).unwrap();
    assert_eq!(rows.len(), 15);
    assert!(rows.iter().all(|q| q.iter().all(|v| v.abs() <= std::f64::consts::TAU)));
    // The same seed gives the same plan.
    let again = dir.join("again.csv");
    assert!(truepose(&["plan-poses", "--count", "15", "--pool", "1500", "--out", s(&again)]).status.success());
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&again).unwrap());
    // Too few poses for the parameters, a pool smaller than the count, an unknown index.
    for bad in [
        vec!["--count", "3", "--pool", "100"],
        vec!["--count", "20", "--pool", "10"],
        vec!["--count", "15", "--index", "o2"],
        vec!["--count", "0"],
    ] {
        let f = dir.join("bad.csv");
        let mut a = vec!["plan-poses", "--out", s(&f)];
        a.extend(bad.iter());
        let o = truepose(&a);
        assert!(!o.status.success(), "{bad:?} should fail");
        assert!(!f.exists(), "{bad:?}: nothing written");
    }
}

#[test]
fn iso9283_shows_the_injected_errors_then_the_tracker_floor_and_the_robots_repeatability() {
    let dir = scratch("iso");
    let out = dir.join("iso.json");
    let o = truepose(&["iso9283", "--quiet", "--out", s(&out)]);
    assert!(o.status.success(), "{}", text(&o));
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let floor: Vec<f64> = doc["tracker_floor_mm"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let expected: Vec<f64> = doc["expected_rp_mm"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let modes = doc["modes"].as_array().unwrap();
    let mode = |name: &str| modes.iter().find(|m| m["mode"] == name).unwrap()["poses"].as_array().unwrap().clone();
    let f = |p: &serde_json::Value, k: &str| p[k].as_f64().unwrap();
    for (k, p) in mode("nominal").iter().enumerate() {
        // The injected errors: millimetres without compensation.
        assert!(f(p, "ap_mm") > 1.0, "nominal P{}: AP {}", k + 1, f(p, "ap_mm"));
        // Repeatability: the virtual robot's, within 20 % (ground truth; the tracker adds its noise).
        let ratio = f(p, "rp_true_mm") / expected[k];
        assert!((0.8..=1.2).contains(&ratio), "nominal P{}: RP {} vs {}", k + 1, f(p, "rp_true_mm"), expected[k]);
    }
    for (k, p) in mode("offline").iter().enumerate() {
        assert!(f(p, "ap_mm") < 0.5, "offline P{}: AP {}", k + 1, f(p, "ap_mm"));
    }
    for (k, p) in mode("online").iter().enumerate() {
        assert!(f(p, "ap_mm") < 2.0 * floor[k], "online P{}: AP {} vs floor {}", k + 1, f(p, "ap_mm"), floor[k]);
    }
    // Bad settings are refused before anything runs.
    for bad in [["--cycles", "1"], ["--cube-mm", "-5"], ["--centre-mm", "1,2"]] {
        let o = truepose(&["iso9283", bad[0], bad[1]]);
        assert!(!o.status.success(), "{bad:?}");
    }
}

fn report(dir: &std::path::Path) -> std::path::PathBuf {
    let (cal, _) = calibration(dir);
    let out = dir.join("report");
    let meas = dir.join("meas.csv");
    let o = truepose(&["report", "--calibration", s(&cal), "--validation", s(&meas), "--out", s(&out)]);
    assert!(o.status.success(), "{}", text(&o));
    out
}

#[test]
fn report_writes_a_self_contained_page_with_every_figure_as_png_and_svg() {
    let dir = scratch("report");
    let out = report(&dir);
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    for id in [
        "pose-position-errors",
        "pose-orientation-errors",
        "residual-histogram",
        "predicted-accuracy",
        "validation-errors",
    ] {
        let png = std::fs::read(out.join(format!("{id}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{id}.png");
        let svg = std::fs::read_to_string(out.join(format!("{id}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("@font-face"), "{id}.svg");
    }
    // Self-contained: no reference to anything outside the page.
    assert!(!html.contains("src=\"http") && !html.contains("href=\"http"), "external references");
    for needle in ["Parameters and identifiability", "base.x + j1.a", "Predicted accuracy", "Validation"] {
        assert!(html.contains(needle), "missing `{needle}`");
    }
    // A file where the directory should be is refused; the calibration is never overwritten.
    let cal = dir.join("cal.json");
    let o = truepose(&["report", "--calibration", s(&cal), "--out", s(&cal)]);
    assert!(!o.status.success());
    assert!(truepose_io::calfile::CalibrationFile::load(&cal).is_ok());
}

#[test]
#[ignore = "needs chromium (apt-get install chromium; .ci/run installs it)"]
fn report_renders_in_a_headless_browser_without_system_fonts() {
    let dir = scratch("report-browser");
    let out = report(&dir);
    let check = truepose_report::browser::check(&out.join("index.html")).expect("the browser ran");
    assert_eq!(check.figures, 5, "{check:?}");
    assert_eq!(check.figures_rendered, check.figures, "{check:?}");
    assert!(check.font_loaded, "{check:?}");
    assert!(check.title.contains("calibration report"), "{check:?}");
    let shot = dir.join("report.png");
    truepose_report::browser::screenshot(&out.join("index.html"), &shot).expect("screenshot");
    assert!(std::fs::metadata(&shot).unwrap().len() > 20_000);
    // The page of `truepose latency`, in the same browser: every stage's plot, the floor and the
    // step response drawn.
    let lat = dir.join("latency");
    let o = truepose(&["latency", "--configs", "plain", "--duration-s", "2", "--floor-s", "1", "--out", s(&lat)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sum: serde_json::Value = serde_json::from_slice(&std::fs::read(lat.join("latency.json")).unwrap()).unwrap();
    let stages = sum["configurations"][0]["stages"].as_object().unwrap();
    let with_values = stages.values().filter(|v| v["count"].as_u64() > Some(0)).count();
    assert!(with_values >= 7, "{stages:?}");
    let check = truepose_report::browser::check(&lat.join("index.html")).expect("the browser ran");
    assert_eq!(check.figures, with_values + 2, "each stage with values, the floor, the step response: {check:?}");
    assert_eq!(check.figures_rendered, check.figures, "{check:?}");
    assert!(check.font_loaded, "{check:?}");
    assert!(check.title.starts_with("truepose latency"), "{check:?}");
}

#[test]
fn report_refuses_bad_side_files_and_never_writes_over_an_input() {
    let dir = scratch("report-bad");
    let (cal, _) = calibration(&dir);
    let iso = dir.join("iso.json");
    let o = truepose(&[
        "iso9283",
        "--quiet",
        "--cycles",
        "2",
        "--samples",
        "5",
        "--calibration",
        s(&cal),
        "--out",
        s(&iso),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let good = std::fs::read_to_string(&iso).unwrap();
    // An output that is an input (here the ISO file as the page's own name): refused before any
    // file is written.
    let out = dir.join("rin");
    std::fs::create_dir_all(&out).unwrap();
    let inside = out.join("index.html");
    std::fs::write(&inside, &good).unwrap();
    let o = truepose(&["report", "--calibration", s(&cal), "--iso9283", s(&inside), "--out", s(&out)]);
    assert!(!o.status.success(), "{}", text(&o));
    assert_eq!(std::fs::read_to_string(&inside).unwrap(), good, "the input was overwritten");
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 1, "a file was written before the refusal");
    // A corrupted ISO file: every field is checked.
    let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
    v["modes"][0]["poses"][0]["ap_mm"] = serde_json::json!("6.48");
    let bad = dir.join("bad-iso.json");
    std::fs::write(&bad, v.to_string()).unwrap();
    let o = truepose(&["report", "--calibration", s(&cal), "--iso9283", s(&bad), "--out", s(&dir.join("r2"))]);
    assert!(!o.status.success() && text(&o).contains("bad-iso.json"), "{}", text(&o));
    assert!(!dir.join("r2").join("index.html").exists());
    // Validation joints outside the limits: refused by row.
    let meas = std::fs::read_to_string(dir.join("meas.csv")).unwrap();
    let mut lines: Vec<String> = meas.lines().map(str::to_owned).collect();
    let mut f: Vec<String> = lines[1].split(',').map(str::to_owned).collect();
    f[0] = "9999".into();
    lines[1] = f.join(",");
    let val = dir.join("val.csv");
    std::fs::write(&val, lines.join("\n") + "\n").unwrap();
    let o = truepose(&["report", "--calibration", s(&cal), "--validation", s(&val), "--out", s(&dir.join("r3"))]);
    assert!(!o.status.success() && text(&o).contains("data row 1"), "{}", text(&o));
    // A FIFO is no file: refused at once instead of blocking.
    let fifo = dir.join("fifo.csv");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let o = truepose(&["report", "--calibration", s(&cal), "--validation", s(&fifo), "--out", s(&dir.join("r4"))]);
    assert!(!o.status.success() && text(&o).contains("not a regular file"), "{}", text(&o));
}
