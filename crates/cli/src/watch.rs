//! Watching a cell from beside the loop, in threads of their own (each with its own bus node, never
//! on the real-time thread): the virtual robot's ground truth, so that `run` can say how close the
//! robot really came to every target, and the controller's status, so that a long run shows its
//! progress.

use anyhow::Result;
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use truepose_bus::{Bus, ControllerStatus, GroundTruth, Service};
use truepose_model::Pose;

/// Ground-truth samples kept (the newest), about ten minutes at 1 kHz.
const TRUTH_KEEP: usize = 600_000;

/// The virtual robot's ground truth recorded from the bus: `(stamp_ns, marker, tool)`.
pub type TruthTrace = VecDeque<(u64, Pose, Pose)>;

/// A thread that records [`GroundTruth`] samples while it runs.
#[derive(Debug)]
pub struct TruthWatch {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<(TruthTrace, Option<[f64; 4]>)>,
}

impl TruthWatch {
    /// Starts recording on `domain`.
    pub fn start(domain: &str) -> Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let name = domain.to_owned();
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<(), String>>(1);
        let handle = std::thread::spawn(move || {
            let mut trace = TruthTrace::new();
            let mut floor = None;
            let sub = Bus::new(&name, "truth-watch")
                .and_then(|b| b.subscriber::<GroundTruth>(Service::Truth).map(|s| (b, s)));
            let (_bus, sub) = match sub {
                Ok(x) => {
                    let _ = ready_tx.send(Ok(()));
                    x
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e.to_string()));
                    return (trace, floor);
                }
            };
            while !s.load(Ordering::Relaxed) {
                let mut got = false;
                while let Ok(Some(g)) = sub.try_recv() {
                    got = true;
                    let marker = crate::inputs::pose_from_wxyz(g.marker_mm, g.marker_quaternion);
                    let tool = crate::inputs::pose_from_wxyz(g.tool_mm, g.tool_quaternion);
                    if trace.len() == TRUTH_KEEP {
                        trace.pop_front();
                    }
                    trace.push_back((g.stamp_ns, marker, tool));
                    floor = Some(g.tracker_floor);
                }
                if !got {
                    std::thread::sleep(std::time::Duration::from_millis(1));
                }
            }
            (trace, floor)
        });
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(Self { stop, handle }),
            Ok(Err(e)) => anyhow::bail!("watching the ground truth on domain `{domain}`: {e}"),
            Err(_) => anyhow::bail!("watching the ground truth on domain `{domain}`: the thread ended"),
        }
    }

    /// Stops and returns what was recorded, and the newest tracker floor figures published
    /// with it ([`truepose_bus::GroundTruth::tracker_floor`]).
    pub fn finish(self) -> (TruthTrace, Option<[f64; 4]>) {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap_or_default()
    }
}

/// The true pose just before `stamp_ns` (`tool` or marker).
pub fn truth_before(trace: &TruthTrace, stamp_ns: u64, tool: bool) -> Option<Pose> {
    let k = trace.partition_point(|(t, _, _)| *t <= stamp_ns);
    (k > 0).then(|| if tool { trace[k - 1].2 } else { trace[k - 1].1 })
}

/// How close the robot really came to every finished target: `(targets, mean mm, max mm, max deg)`.
pub fn accuracy(
    trace: &TruthTrace,
    report: &truepose_controller::RunReport,
    program: &[Pose],
    tool: bool,
) -> Option<(usize, f64, f64, f64)> {
    let (mut n, mut sum, mut max, mut max_deg) = (0usize, 0.0, 0.0f64, 0.0f64);
    for t in &report.targets {
        let (Some(goal), Some(truth)) = (program.get(t.index), truth_before(trace, t.done_ns, tool)) else { continue };
        let e = (truth.translation.vector - goal.translation.vector).norm();
        let a = crate::correct::angle_between(&truth.rotation, &goal.rotation).to_degrees();
        n += 1;
        sum += e;
        max = max.max(e);
        max_deg = max_deg.max(a);
    }
    (n > 0).then(|| (n, sum / n as f64, max, max_deg))
}

/// A thread that prints `label: target k/n` on standard error when the controller on `domain`
/// moves to another target, at most once per `every`.
#[derive(Debug)]
pub struct ProgressWatch {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<()>,
}

impl ProgressWatch {
    /// Starts watching; `total` is the program's length.
    pub fn start(domain: &str, label: &str, total: usize, every: std::time::Duration) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let (domain, label) = (domain.to_owned(), label.to_owned());
        let handle = std::thread::spawn(move || {
            let Ok(bus) = Bus::new(&domain, "progress-watch") else { return };
            let Ok(sub) = bus.subscriber::<ControllerStatus>(Service::Status) else { return };
            let (mut shown, mut last) = (None::<u32>, std::time::Instant::now() - every);
            while !s.load(Ordering::Relaxed) {
                let mut newest = None;
                while let Ok(Some(st)) = sub.try_recv() {
                    newest = Some(st.target_index);
                }
                if let Some(k) = newest
                    && shown != Some(k)
                    && last.elapsed() >= every
                {
                    eprintln!("{label}: target {}/{total}", (k as usize + 1).min(total));
                    shown = Some(k);
                    last = std::time::Instant::now();
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
        });
        Self { stop, handle }
    }

    /// Stops the thread.
    pub fn finish(self) {
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.handle.join();
    }
}

/// Waits until a tracker sample arrives on `domain` (a virtual cell's tracker only publishes once
/// its robot does: both are up), at most `timeout`.
pub fn wait_for_tracker(domain: &str, timeout: std::time::Duration) -> Result<()> {
    let bus = Bus::new(domain, "cell-watch")?;
    let sub = bus.subscriber::<truepose_bus::TrackerSample>(Service::Tracker)?;
    let t0 = std::time::Instant::now();
    loop {
        if sub.try_recv()?.is_some() {
            return Ok(());
        }
        if t0.elapsed() > timeout {
            anyhow::bail!("no tracker sample on domain `{domain}` within {:.0} s", timeout.as_secs_f64());
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}
