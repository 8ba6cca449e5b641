//! `truepose latency` on the virtual cell, end to end through real processes: the per-stage
//! interval logs (read back here, and by the Python HdrHistogram implementation when installed),
//! the summary, the step test finding the configured servo dead time and tracker latency (and a
//! change of both), `latency compare`, and bad input (the page in a headless browser: `tools.rs`).

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

#[path = "support/proc.rs"]
#[allow(dead_code)]
mod proc;
use proc::{BIN, s};

/// Two latency runs at once would time each other on two cores: the tests take turns.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn turn() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

fn truepose(args: &[&str]) -> std::process::Output {
    Command::new(BIN).args(args).stdin(Stdio::null()).output().unwrap()
}

fn text(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr)
}

fn config(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(rel)
}

/// `truepose latency --json` with `extra`; the summary it printed (and wrote).
/// `truepose latency … --json` on the kind virtual cell (`--preset ideal`: the figures below are
/// its servo's and tracker's, a first-order servo and clocks in step).
fn latency(out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut a = vec!["latency", "--out", s(out), "--json", "--preset", "ideal"];
    a.extend_from_slice(extra);
    let o = truepose(&a);
    assert!(o.status.success(), "{}", text(&o));
    let printed: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON document on stdout");
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("latency.json")).unwrap()).unwrap();
    assert_eq!(printed, written);
    printed
}

/// A virtual cell with the servo's dead time and the tracker's latency changed.
fn slower_cell(dir: &Path, servo_delay_ms: f64, tracker_latency_ms: f64) -> PathBuf {
    let text = std::fs::read_to_string(config("cells/virtual.toml")).unwrap();
    assert!(text.contains("servo_delay_ms = 0.0") && text.contains("latency_ms = 3.0"));
    let text = text
        .replace("servo_delay_ms = 0.0", &format!("servo_delay_ms = {servo_delay_ms}"))
        .replace("latency_ms = 3.0", &format!("latency_ms = {tracker_latency_ms}"));
    std::fs::copy(config("cells/ur10-factory.conf"), dir.join("ur10-factory.conf")).unwrap();
    let p = dir.join("slow.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn step(summary: &serde_json::Value, key: &str) -> f64 {
    let m = &summary["step_test"]["measured"];
    m[key]["mean_ms"].as_f64().or_else(|| m[key].as_f64()).unwrap_or_else(|| panic!("{key}: {m}"))
}

#[test]
fn latency_on_the_virtual_cell_logs_every_stage_and_finds_the_configured_delays() {
    let _turn = turn();
    let dir = proc::scratch("latency", "virtual");
    let out = dir.join("a");
    let sum = latency(&out, &["--configs", "plain", "--duration-s", "3", "--floor-s", "1"]);
    let c = &sum["configurations"][0];
    assert_eq!(c["name"], "plain");
    assert_eq!(c["outcome"], "duration_reached");
    // 3 s at 500 Hz.
    let cycles = c["cycles"].as_f64().unwrap();
    assert!((cycles - 1500.0).abs() < 150.0, "{cycles} cycles");
    // Every stage has values, and its interval log holds exactly the summary's count.
    for stage in [
        "exposure_to_bus",
        "bus_to_input",
        "exposure_to_input",
        "deadline_to_command",
        "compute",
        "state_to_command",
        "exposure_to_command",
        "period_jitter",
    ] {
        let st = &c["stages"][stage];
        let n = st["count"].as_u64().unwrap();
        assert!(n > 0, "{stage}: no values");
        assert!(st["intervals"].as_u64().unwrap() >= 3, "{stage}: {st}");
        let (h, _) = truepose_controller::read_interval_log(
            &std::fs::read(out.join("plain").join(format!("{stage}.hlog"))).unwrap(),
        )
        .unwrap();
        assert_eq!(h.len(), n, "{stage}");
        assert_eq!(h.max() as f64 / 1e3, st["max_us"].as_f64().unwrap(), "{stage}");
        assert!(st["p50_us"].as_f64().unwrap() <= st["p99_9_us"].as_f64().unwrap());
    }
    // The tracker stamps its exposures 3 ms before it publishes (the virtual cell's latency).
    let to_bus = c["stages"]["exposure_to_bus"]["p50_us"].as_f64().unwrap();
    assert!((to_bus - 3000.0).abs() < 200.0, "exposure → bus p50 {to_bus} µs");
    // Coordinated omission: deadline → command is never below the compute that follows the wake-up.
    let (d, w) = (&c["stages"]["deadline_to_command"], &c["stages"]["compute"]);
    assert!(d["count"].as_u64() >= w["count"].as_u64());
    assert!(d["p99_us"].as_f64() >= w["p99_us"].as_f64(), "{d} {w}");
    // The floor and the step test, against the embedded cell's servo (no dead time, 10 ms) and
    // tracker (3 ms).
    assert!(sum["floor"]["work"]["count"].as_u64().unwrap() > 300);
    assert!(step(&sum, "servo_delay").abs() < 1.0, "{}", sum["step_test"]);
    assert!((step(&sum, "tracker_delay_ms") - 3.0).abs() < 1.0, "{}", sum["step_test"]);
    assert!((step(&sum, "servo_time_constant") - 10.0).abs() < 1.0, "{}", sum["step_test"]);
    assert_eq!(sum["step_test"]["configured_tracker_latency_ms"], 3.0);
    for f in sum["files"].as_array().unwrap() {
        assert!(out.join(f.as_str().unwrap()).is_file(), "{f} listed but not written");
    }
    for f in ["index.html", "compute.png", "compute.svg", "step-response.png", "floor.hlog"] {
        assert!(out.join(f).is_file(), "{f}");
    }

    // A slower cell: an 8 ms servo dead time and a 7 ms tracker; the step test sees both.
    let slow = slower_cell(&dir, 8.0, 7.0);
    let out_b = dir.join("b");
    let sum_b = latency(&out_b, &["--configs", "plain", "--duration-s", "2", "--floor-s", "0", "--truth", s(&slow)]);
    assert!((step(&sum_b, "servo_delay") - 8.0).abs() < 1.0, "{}", sum_b["step_test"]);
    assert!((step(&sum_b, "tracker_delay_ms") - 7.0).abs() < 1.0, "{}", sum_b["step_test"]);
    assert!(sum_b["floor"].is_null());
    let to_bus = sum_b["configurations"][0]["stages"]["exposure_to_bus"]["p50_us"].as_f64().unwrap();
    assert!((to_bus - 7000.0).abs() < 200.0, "exposure → bus p50 {to_bus} µs");

    // The two side by side: the ratio of the tracker's latency is what was changed.
    let cmp = dir.join("cmp");
    let o = truepose(&["latency", "compare", s(&out), s(&out_b), "--out", s(&cmp), "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let c: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let r = c["ratios"].as_array().unwrap().iter().find(|r| r["stage"] == "exposure_to_bus").unwrap();
    let p50 = r["b_over_a"][0].as_f64().unwrap();
    assert!((p50 - 7.0 / 3.0).abs() < 0.15, "{r}");
    assert!(cmp.join("index.html").is_file() && cmp.join("compare-exposure-to-bus.png").is_file());
    // Comparing a directory with what it is not refuses, naming it.
    let o = truepose(&["latency", "compare", s(&out), s(&dir), "--out", s(&dir.join("c2"))]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("latency.json"), "{}", text(&o));
}

#[test]
fn bad_input_is_refused_before_anything_runs() {
    let dir = proc::scratch("latency", "bad");
    let file = dir.join("a-file");
    std::fs::write(&file, "keep").unwrap();
    for (args, says) in [
        (vec!["latency", "--step-mm", "0.7"], "0.1 … 0.5"),
        (vec!["latency", "--step-mm", "nan"], "0.1 … 0.5"),
        (vec!["latency", "--duration-s", "0"], "1 … 3600"),
        (vec!["latency", "--duration-s", "inf"], "1 … 3600"),
        (vec!["latency", "--configs", "plain,fast"], "fast"),
        (vec!["latency", "--out", s(&file), "--duration-s", "1"], "not a directory"),
        (vec!["latency", "--rt-cpu", "64", "--duration-s", "1"], "--rt-cpu 64"),
        (vec!["latency", "--robot", "ur://127.0.0.1:30004"], "--calibration"),
        (vec!["latency", "--configs", "plain,busy,plain"], "`plain` twice"),
        (vec!["latency", "--steps", "3"], "even"),
        (vec!["latency", "--floor-s", "0.5"], "0 (none) or 1 … 600"),
        (vec!["latency", "--", "--hdr-log", s(&file)], "sets --hdr-log itself"),
        (vec!["latency", "--", "--report-json=x.json"], "sets --report-json=x.json itself"),
    ] {
        let o = truepose(&args);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(text(&o).contains(says), "{args:?}: {}", text(&o));
    }
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep");
    // An output in --out that links to an input (here the program) is refused before anything
    // runs; the input is untouched.
    let program = dir.join("program.csv");
    std::fs::write(&program, "x_mm,y_mm,z_mm,qw,qx,qy,qz\n1000,0,0,1,0,0,0\n").unwrap();
    let out = dir.join("out");
    std::fs::create_dir_all(out.join("plain")).unwrap();
    std::os::unix::fs::symlink(&program, out.join("plain").join("run.json")).unwrap();
    let o =
        truepose(&["latency", "--configs", "plain", "--duration-s", "1", "--program", s(&program), "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("run.json"), "{}", text(&o));
    assert!(std::fs::read_to_string(&program).unwrap().ends_with("1000,0,0,1,0,0,0\n"));
    assert!(!out.join("cell").exists(), "nothing written");
}

/// The interval logs read by a third-party implementation: HdrHistogram_py's log reader gives the
/// same counts and percentiles as the summary.
#[test]
#[ignore = "needs python3 with the hdrhistogram package (pip install hdrhistogram; .ci/run installs it)"]
fn python_hdrhistogram_reads_the_interval_logs() {
    let _turn = turn();
    let dir = proc::scratch("latency", "python");
    let out = dir.join("a");
    let sum = latency(&out, &["--configs", "busy", "--duration-s", "3", "--floor-s", "0", "--no-step-test"]);
    let script = r#"
import json, sys
from hdrh.histogram import HdrHistogram
from hdrh.log import HistogramLogReader
out = {}
for name in sys.argv[2:]:
    total = HdrHistogram(1, 60_000_000_000, 3)
    reader = HistogramLogReader(sys.argv[1] + "/" + name + ".hlog", total)
    n = 0
    while reader.add_next_interval_histogram(total) is not None:
        n += 1
    recorded = [[v.value_iterated_to, v.count_at_value_iterated_to] for v in total.get_recorded_iterator()]
    percentiles = {str(p): [total.get_target_count_at_percentile(p), total.get_value_at_percentile(p)]
                   for p in (50, 90, 99, 99.9, 99.99)}
    out[name] = {"count": total.get_total_count(), "intervals": n, "max": total.get_max_value(),
                 "recorded": recorded, "percentiles": percentiles}
print(json.dumps(out))
"#;
    let stages = ["exposure_to_bus", "bus_to_input", "deadline_to_command", "compute", "period_jitter"];
    let mut cmd = Command::new("python3");
    cmd.args(["-c", script, s(&out.join("busy"))]).args(stages);
    let o = cmd.output().expect("python3");
    assert!(o.status.success(), "{}", text(&o));
    let py: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for stage in stages {
        let (p, r) = (&py[stage], &sum["configurations"][0]["stages"][stage]);
        assert_eq!(p["count"], r["count"], "{stage}: python {} vs ours {r}", p["count"]);
        assert_eq!(p["intervals"], r["intervals"], "{stage}");
        let log = std::fs::read(out.join("busy").join(format!("{stage}.hlog"))).unwrap();
        let (h, _) = truepose_controller::read_interval_log(&log).unwrap();
        // The same distribution, bucket by bucket (so the same percentiles by any definition).
        let ours: Vec<(u64, u64)> = h.iter_recorded().map(|v| (v.value_iterated_to(), v.count_at_value())).collect();
        let theirs: Vec<(u64, u64)> = p["recorded"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| (x[0].as_u64().unwrap(), x[1].as_u64().unwrap()))
            .collect();
        assert_eq!(ours, theirs, "{stage}: the distributions differ");
        assert_eq!(p["max"].as_u64().unwrap(), h.max(), "{stage}");
        // Its percentiles are ours at the rank it asks for (it rounds the rank, we take the ceiling).
        for (pct, v) in p["percentiles"].as_object().unwrap() {
            let (rank, value) = (v[0].as_u64().unwrap(), v[1].as_u64().unwrap());
            let mut seen = 0;
            let at = ours.iter().find(|(_, c)| {
                seen += c;
                seen >= rank
            });
            assert_eq!(at.map(|x| x.0), Some(value), "{stage} p{pct}");
        }
        // The summary's percentiles are ours.
        assert_eq!(r["p50_us"].as_f64().unwrap(), h.value_at_quantile(0.5) as f64 / 1e3, "{stage}");
    }
}
