//! Process plumbing shared by the commands: SIGINT/SIGTERM as a stop flag, sleeping to a
//! deadline on the bus's clock, stopping a child process. System calls through `signal-hook`
//! and `rustix`.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use truepose_bus::now_ns;

/// A flag that SIGINT and SIGTERM set (the handler is one atomic store, async-signal-safe).
pub fn stop_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, flag.clone())
            .map_err(|e| anyhow::anyhow!("cannot install the handler of signal {sig}: {e}"))?;
    }
    Ok(flag)
}

/// Sleeps until `deadline_ns` (CLOCK_MONOTONIC, [`now_ns`]); returns at once when it has passed.
pub fn sleep_until(deadline_ns: u64) {
    let now = now_ns();
    if deadline_ns > now {
        std::thread::sleep(std::time::Duration::from_nanos(deadline_ns - now));
    }
}

/// Asks a child to stop (SIGTERM) and reaps it.
pub fn terminate(child: &mut std::process::Child) {
    if let Some(pid) = rustix::process::Pid::from_raw(child.id() as i32) {
        let _ = rustix::process::kill_process(pid, rustix::process::Signal::TERM);
    }
    let _ = child.wait();
}

/// Seconds since `t0_ns` (a [`now_ns`] stamp).
pub fn elapsed_s(t0_ns: u64) -> f64 {
    now_ns().saturating_sub(t0_ns) as f64 * 1e-9
}

/// `--duration-s`: true while a run of `duration_s` seconds started at `t0_ns` should go on
/// (0 or less: until a signal).
pub fn within(duration_s: f64, t0_ns: u64) -> bool {
    duration_s <= 0.0 || elapsed_s(t0_ns) < duration_s
}
