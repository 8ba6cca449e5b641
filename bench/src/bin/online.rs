//! The online loop on real processes: `truepose virtual-robot`, `tracker-sim` (1 kHz) and `run`
//! (500 Hz) over iceoryx2 on the demo's multi-hole program, once plain and once hardened
//! (controller spinning 200 µs before each deadline, SCHED_FIFO, pinned to CPU 1; the two
//! simulators pinned to CPU 0). Prints the controller's HDR percentiles: compute time per cycle
//! (and its parts), period jitter, tracker sample age and exposure-to-command latency.
//! Needs the release `truepose` binary: `cargo build --release -p truepose-cli` first.
//! Run: `cargo run --release -p truepose-bench --bin online`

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
    let hardened = ["--spin-us", "200", "--rt-priority", "80", "--rt-cpu", "1"];
    for (name, extra, sims) in [("plain", &[][..], &[][..]), ("hardened", &hardened[..], &["--cpu", "0"][..])] {
        let (cal, holes) = (dir.join("cal.json"), dir.join("holes.csv"));
        let r = truepose_cli::online::run_cell(&exe, &dir, name, &cal, &holes, extra, sims).expect("run");
        let p = |x: &truepose_controller::runner::Percentiles| {
            format!(
                "p50 {:>8.2} µs  p99 {:>8.2} µs  p99.9 {:>8.2} µs  max {:>8.2} µs  (n = {})",
                x.p50_us, x.p99_us, x.p999_us, x.max_us, x.count
            )
        };
        let rep = &r.report;
        println!(
            "  {name}: {} — {} cycles, {} overruns, telemetry dropped {}",
            rep.outcome, rep.cycles, rep.overruns, rep.telemetry_dropped
        );
        println!("    compute per cycle     {}", p(&rep.compute));
        println!("      of which tick       {}", p(&rep.tick));
        println!("      of which inputs     {}", p(&rep.inputs));
        println!("    period jitter         {}", p(&rep.period_jitter));
        println!("    sample age when used  {}", p(&rep.sample_age));
        println!("    exposure → command    {}", p(&rep.exposure_to_command));
    }
    let _ = std::fs::remove_dir_all(&dir);
}
