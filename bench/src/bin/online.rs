//! The online loop on real processes: `truepose virtual-robot`, `tracker-sim` (1 kHz) and `run`
//! (500 Hz) over iceoryx2 on the demo's multi-hole program, four times: *plain* (defaults),
//! *hardened* (controller spinning 200 µs before each deadline, SCHED_FIFO, pinned to CPU 1; the
//! two simulators pinned to CPU 0), *dedicated* (the same with a 1000 µs spin: half of CPU 1)
//! and *busy* (`--busy-poll`: never sleeping, polling at normal priority outside that window).
//! Prints the controller's HDR percentiles: compute per cycle (deadline → command sent) and its
//! parts, the work outside it (inputs taken in the spin, the IK solve after the send) and all the
//! work of a cycle, period jitter, tracker sample age and exposure-to-command latency; then the
//! machine's floor (a fixed piece of arithmetic under the hardened run's conditions).
//! Needs the release `truepose` binary: `cargo build --release -p truepose-cli` first.
//! Run: `cargo run --release -p truepose-bench --bin online [plain] [hardened] [dedicated] [busy] [floor]`

#![allow(clippy::expect_used)]

use truepose_bench::machine;

fn main() {
    let exe = std::env::current_exe().expect("exe").with_file_name("truepose");
    assert!(exe.exists(), "build the truepose binary first: cargo build --release -p truepose-cli");
    let dir = std::env::temp_dir().join(format!("truepose-bench-online-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let demo =
        std::process::Command::new(&exe).args(["demo", "--skip-online", "--dir"]).arg(&dir).output().expect("demo");
    assert!(demo.status.success());
    println!("truepose bench online — {} — 80-target multi-hole program, static mode with feedback", machine());
    // `online [plain] [hardened] [dedicated] [busy] [floor]`: the parts to run (all by default).
    let parts: Vec<String> = std::env::args().skip(1).collect();
    let want = |p: &str| parts.is_empty() || parts.iter().any(|a| a == p);
    let hardened = ["--spin-us", "200", "--rt-priority", "80", "--rt-cpu", "1"];
    let dedicated = ["--spin-us", "1000", "--rt-priority", "80", "--rt-cpu", "1"];
    let busy = ["--busy-poll", "--spin-us", "1000", "--rt-priority", "80", "--rt-cpu", "1"];
    let pinned = &["--cpu", "0"][..];
    for (name, extra, sims) in [
        ("plain", &[][..], &[][..]),
        ("hardened", &hardened[..], pinned),
        ("dedicated", &dedicated[..], pinned),
        ("busy", &busy[..], pinned),
    ] {
        if !want(name) {
            continue;
        }
        let (cal, holes) = (dir.join("cal.json"), dir.join("holes.csv"));
        let r = truepose_cli::cell_run::run_cell(&exe, &dir, name, &cal, &holes, extra, sims).expect("run");
        let p = |x| truepose_bench::report_percentiles(x, 2);
        let rep = &r.report;
        println!(
            "  {name}: {} — {} cycles, {} overruns, telemetry dropped {}",
            rep.outcome.message, rep.cycles, rep.overruns, rep.telemetry_dropped
        );
        println!("    compute per cycle     {}", p(&rep.compute));
        println!("      of which tick       {}", p(&rep.tick));
        println!("      of which inputs     {}", p(&rep.inputs));
        println!("      of which send       {}", p(&rep.send));
        println!("    inputs before deadline {}", p(&rep.inputs_before_deadline));
        println!("    prepare (IK, after send) {}", p(&rep.prepare));
        println!("    work per cycle (all)  {}", p(&rep.work));
        println!("    period jitter         {}", p(&rep.period_jitter));
        println!("    sample age when used  {}", p(&rep.sample_age));
        println!("    exposure → command    {}", p(&rep.exposure_to_command));
        let a = rep.loop_allocations;
        println!(
            "    loop allocations      {} from the real-time pool, {} from the system allocator",
            a.pool, a.system
        );
    }
    if want("floor") {
        floor(&exe, &dir);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The machine's floor under the same conditions as the hardened run: the robot and tracker
/// processes running (pinned to CPU 0), and in this process a thread on CPU 1 at SCHED_FIFO 80
/// that wakes every 2 ms (sleep, then spin the last 200 µs) and times a fixed piece of arithmetic
/// of about the controller's compute (no IPC, no allocation) for 10 s.
fn floor(exe: &std::path::Path, dir: &std::path::Path) {
    use std::process::{Command, Stdio};
    let domain = format!("floor{}", std::process::id());
    let truth = dir.join("floor-truth.csv");
    let mut robot = Command::new(exe)
        .args(["virtual-robot", "--domain", &domain, "--cpu", "0", "--truth-log"])
        .arg(&truth)
        .stdout(Stdio::null())
        .spawn()
        .expect("robot");
    let mut tracker = Command::new(exe)
        .args(["tracker-sim", "--domain", &domain, "--rate-hz", "1000", "--cpu", "0"])
        .stdout(Stdio::null())
        .spawn()
        .expect("tracker");
    std::thread::sleep(std::time::Duration::from_millis(300));
    let h = std::thread::spawn(|| {
        let report = truepose_controller::harden(80, Some(1));
        let mut hist = truepose_bench::histogram();
        let t0 = std::time::Instant::now();
        let mut x = 1.0f64;
        let mut k = 0u32;
        while t0.elapsed() < std::time::Duration::from_secs(10) {
            k += 1;
            let deadline = t0 + std::time::Duration::from_micros(2000) * k;
            if let Some(d) =
                (deadline - std::time::Duration::from_micros(200)).checked_duration_since(std::time::Instant::now())
            {
                std::thread::sleep(d);
            }
            while std::time::Instant::now() < deadline {
                std::hint::spin_loop();
            }
            let s = std::time::Instant::now();
            for _ in 0..600 {
                x = (x * 1.000_000_1 + 0.3).sqrt();
            }
            hist.saturating_record(s.elapsed().as_nanos() as u64);
        }
        (hist, report, x)
    });
    let (hist, report, x) = h.join().expect("floor thread");
    for c in [&mut tracker, &mut robot] {
        let _ = c.kill();
        let _ = c.wait();
    }
    println!("  machine floor (fixed arithmetic, x = {x:.3}; {}):", report.join(", "));
    println!("    fixed work per cycle  {}", truepose_bench::percentiles(&hist, 1e3, "µs"));
}
