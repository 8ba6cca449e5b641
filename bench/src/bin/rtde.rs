//! The RTDE link on loopback for 60 s at 500 Hz: `truepose virtual-robot --ur` (e-Series 5.11,
//! its own process) and `truepose run --robot ur://127.0.0.1:…` in path mode (a line between two
//! hole approaches, there and back in 60 s, tracker feedback from `tracker-sim`). Prints the states received and the
//! cycles lost on the wire, and the round trip on the controller's side: state received → command
//! sent (HDR p50 / p99 / p99.9 / max).
//! Needs the release `truepose` binary: `cargo build --release -p truepose-cli` first.
//! Run: `cargo run --release -p truepose-bench --bin rtde`

#![allow(clippy::expect_used)]

use std::process::{Command, Stdio};
use truepose_bench::machine;

fn main() {
    let exe = std::env::current_exe().expect("exe").with_file_name("truepose");
    assert!(exe.exists(), "build the truepose binary first: cargo build --release -p truepose-cli");
    let dir = std::env::temp_dir().join(format!("truepose-bench-rtde-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let demo = Command::new(&exe).args(["demo", "--skip-online", "--dir"]).arg(&dir).output().expect("demo");
    assert!(demo.status.success());
    // A line between two hole approaches, there and back, waypoints every ~2 mm.
    let holes = std::fs::read_to_string(dir.join("holes.csv")).expect("holes");
    let rows: Vec<Vec<f64>> =
        holes.lines().skip(1).map(|l| l.split(',').map(|x| x.parse().expect("number")).collect()).collect();
    let (a, b) = (&rows[0], &rows[16]);
    let mut program = String::from("x_mm,y_mm,z_mm,qw,qx,qy,qz\n");
    let n = 41;
    for i in (0..n).chain((0..n - 1).rev()) {
        let t = i as f64 / (n - 1) as f64;
        let r: Vec<String> =
            (0..7).map(|k| format!("{:.6}", if k < 3 { a[k] + (b[k] - a[k]) * t } else { a[k] })).collect();
        program.push_str(&(r.join(",") + "\n"));
    }
    let length: f64 = (0..3).map(|k| (b[k] - a[k]).powi(2)).sum::<f64>().sqrt();
    let speed = format!("{:.4}", 2.0 * length / 60.0); // there and back in 60 s
    let path = dir.join("line.csv");
    std::fs::write(&path, program).expect("program");
    let domain = format!("bench{}", std::process::id());
    let mut robot = Command::new(&exe)
        .args(["virtual-robot", "--domain", &domain, "--ur", "--rtde-port", "30104"])
        .stdout(Stdio::null())
        .spawn()
        .expect("robot");
    let mut tracker = Command::new(&exe)
        .args(["tracker-sim", "--domain", &domain, "--rate-hz", "1000"])
        .stdout(Stdio::null())
        .spawn()
        .expect("tracker");
    std::thread::sleep(std::time::Duration::from_millis(500));
    let report = dir.join("run.json");
    let out = Command::new(&exe)
        .args(["run", "--quiet", "--domain", &domain, "--robot", "ur://127.0.0.1:30104", "--mode", "path"])
        .args(["--path-speed-mm-s", &speed, "--branch", "right,up,noflip", "--calibration"])
        .arg(dir.join("cal.json"))
        .arg("--program")
        .arg(&path)
        .arg("--report-json")
        .arg(&report)
        .output()
        .expect("run");
    for c in [&mut tracker, &mut robot] {
        let _ = c.kill();
        let _ = c.wait();
    }
    let Ok(text) = std::fs::read_to_string(&report) else {
        panic!("no report: {}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    };
    let r: truepose_controller::RunReport = serde_json::from_str(&text).expect("json");
    println!("truepose bench rtde — {} — virtual e-Series controller on loopback, 500 Hz", machine());
    println!("  run: {} ({})", r.outcome.message, String::from_utf8_lossy(&out.stdout).lines().next().unwrap_or(""));
    let secs = r.link.states_received as f64 * r.link.period_ns as f64 * 1e-9;
    println!(
        "  states received {} ({secs:.1} s of controller time), cycles lost on the wire {}",
        r.link.states_received, r.link.states_lost
    );
    let p = |x| truepose_bench::report_percentiles(x, 1);
    println!("  state received → command sent  {}", p(&r.state_to_command));
    println!("  loop compute per cycle          {}", p(&r.compute));
    println!("  tracker exposure → command      {}", p(&r.exposure_to_command));
    let _ = std::fs::remove_dir_all(&dir);
}
