//! Ends a loop under test by its own count: a thread that raises `stop` once the controller's
//! status says it ran `cycles` (or after a minute, whatever the load). Its subscriber exists
//! before this returns, so before the loop starts (one joining mid-run is connected by the loop,
//! which allocates). Included by the allocation tests (`crates/controller/tests/alloc_loop.rs`,
//! `tests/alloc_rtde.rs`).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use truepose_bus::{Bus, ControllerStatus, Service};

/// The stopper's thread, started and subscribed.
pub fn stop_after_cycles(domain: &str, cycles: u64, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    let (ready_tx, ready) = std::sync::mpsc::channel();
    let domain = domain.to_owned();
    let h = std::thread::spawn(move || {
        let bus = Bus::new(&domain, "stopper").unwrap();
        let status = bus.subscriber::<ControllerStatus>(Service::Status).unwrap();
        ready_tx.send(()).unwrap();
        let t0 = std::time::Instant::now();
        while t0.elapsed() < std::time::Duration::from_secs(60) {
            let mut last = 0;
            while let Some(s) = status.try_recv().unwrap() {
                last = s.seq;
            }
            if last >= cycles {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        stop.store(true, Ordering::Relaxed);
    });
    ready.recv().unwrap();
    h
}
