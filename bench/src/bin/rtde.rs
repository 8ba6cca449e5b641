//! The RTDE link on loopback at 500 Hz, measured by `truepose latency --robot`: `truepose
//! virtual-robot --ur` (e-Series 5.11, its own process) and the controller in path mode (a line
//! between two hole approaches, there and back every 60 s, tracker feedback from `tracker-sim`),
//! plain configuration, 60 s. Prints the command's summary: states received, cycles lost on the
//! wire, state received → command sent and the other stages (HDR percentiles), the step test over
//! RTDE.
//! Needs the release `truepose` binary: `cargo build --release -p truepose-cli` first.
//! Run: `cargo run --release -p truepose-bench --bin rtde [-- LATENCY FLAGS]`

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
        .args(["virtual-robot", "--preset", "ideal", "--domain", &domain, "--ur", "--rtde-port", "30104"])
        .stdout(Stdio::null())
        .spawn()
        .expect("robot");
    let mut tracker = Command::new(&exe)
        .args(["tracker-sim", "--preset", "ideal", "--domain", &domain, "--rate-hz", "1000"])
        .stdout(Stdio::null())
        .spawn()
        .expect("tracker");
    std::thread::sleep(std::time::Duration::from_millis(500));
    println!("truepose bench rtde — {} — truepose latency --robot on the virtual e-Series controller", machine());
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    if !args.iter().any(|a| a == "--duration-s") {
        args.extend(["--duration-s".into(), "60".into()]);
    }
    let status = Command::new(&exe)
        .args(["latency", "--robot", "ur://127.0.0.1:30104", "--domain", &domain, "--configs", "plain"])
        .args(["--branch", "right,up,noflip", "--floor-s", "0", "--step-test", "--calibration"])
        .arg(dir.join("cal.json"))
        .arg("--program")
        .arg(&path)
        .arg("--out")
        .arg(dir.join("latency"))
        .args(&args)
        .args(["--", "--mode", "path", "--path-speed-mm-s", &speed])
        .status()
        .expect("truepose latency");
    for c in [&mut tracker, &mut robot] {
        let _ = c.kill();
        let _ = c.wait();
    }
    assert!(status.success(), "truepose latency failed");
    println!("  results in {}", dir.join("latency").display());
}
