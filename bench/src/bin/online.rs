//! The online loop on real processes, measured by the command users run: `truepose latency` on
//! the virtual cell (`virtual-robot`, `tracker-sim` at 1 kHz and `run` at 500 Hz over iceoryx2,
//! the demo's multi-hole program), in the four configurations — *plain* (defaults), *hardened*
//! (200 µs spin before each deadline, SCHED_FIFO, pinned to the last CPU; the two simulators
//! pinned to CPU 0), *dedicated* (the same with a 1000 µs spin) and *busy* (`--busy-poll`) —
//! then the machine's floor and the step test. Prints the command's summary: every stage's
//! percentiles, the floor, the servo and tracker delays; the interval logs, plots and page stay
//! in the output directory (printed).
//! Needs the release `truepose` binary: `cargo build --release -p truepose-cli` first.
//! Run: `cargo run --release -p truepose-bench --bin online [-- LATENCY FLAGS]` (e.g.
//! `-- --duration-s 60 --configs plain,busy`).

#![allow(clippy::expect_used)]

use truepose_bench::machine;

fn main() {
    let exe = std::env::current_exe().expect("exe").with_file_name("truepose");
    assert!(exe.exists(), "build the truepose binary first: cargo build --release -p truepose-cli");
    let out = std::env::temp_dir().join(format!("truepose-bench-online-{}", std::process::id()));
    println!("truepose bench online — {} — truepose latency on the virtual cell", machine());
    let args: Vec<String> = std::env::args().skip(1).collect();
    // The kind virtual cell unless asked otherwise: the loop's figures stay comparable across
    // rounds (the default preset's tracker clock is 1 ms ahead, which exposure → bus reads).
    let preset: &[&str] = if args.iter().any(|a| a == "--preset") { &[] } else { &["--preset", "ideal"] };
    let status = std::process::Command::new(&exe)
        .arg("latency")
        .arg("--out")
        .arg(&out)
        .args(preset)
        .args(&args)
        .status()
        .expect("truepose latency");
    assert!(status.success(), "truepose latency failed");
    println!("  results in {}", out.display());
}
