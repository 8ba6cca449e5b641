//! Drives a [`Controller`] at a fixed rate over a [`RobotLink`] and the tracker service, with
//! telemetry leaving the loop through a bounded channel to a non-real-time thread that keeps the
//! HDR histograms.

use crate::control::{Controller, Event, Fault, TargetReport};
use crossbeam::channel::{Receiver, TrySendError, bounded};
// (TryRecvError is named in full where the consumer polls.)
use hdrhistogram::Histogram;
use nalgebra::SVector;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use truepose_bus::{
    Bus, BusError, ControllerStatus, JointCommand, JointState, Publisher, Service, Subscriber, Target, TrackerSample,
    now_ns, status,
};
use truepose_model::Pose;

/// Why the robot link failed.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum LinkError {
    /// The transport failed.
    #[error("robot link: {0}")]
    Transport(String),
}

impl From<BusError> for LinkError {
    fn from(e: BusError) -> Self {
        LinkError::Transport(e.to_string())
    }
}

/// A robot the controller can command.
pub trait RobotLink {
    /// Feeds every joint state received since the last poll to `f(stamp_ns, q, qd)`.
    ///
    /// # Real-time
    /// Implementations must not block or allocate.
    fn poll(&mut self, f: &mut dyn FnMut(u64, SVector<f64, 6>, SVector<f64, 6>)) -> Result<(), LinkError>;
    /// Sends a joint command (rad).
    fn send(&mut self, q: &SVector<f64, 6>) -> Result<(), LinkError>;
    /// Ends the command stream (the robot holds).
    fn stop(&mut self, q: &SVector<f64, 6>) -> Result<(), LinkError>;
    /// The robot is the clock: the loop waits for its next state ([`RobotLink::wait_state`])
    /// instead of sleeping to a deadline.
    fn paces(&self) -> bool {
        false
    }
    /// Called once before the loop and while it spins before a deadline: connect to peers that
    /// joined and touch what the next [`RobotLink::send`] touches, so that the send after the
    /// deadline neither connects nor finds its memory cold (sends nothing).
    ///
    /// # Real-time
    /// Implementations must not block or allocate.
    fn warm(&mut self) {}
    /// Waits up to `timeout_ns` for the next state (only called when [`RobotLink::paces`]).
    fn wait_state(&mut self, _timeout_ns: u64) {}
    /// What the link counted.
    fn stats(&self) -> LinkStats {
        LinkStats::default()
    }
}

/// What a robot link counted.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq)]
pub struct LinkStats {
    /// Joint states received.
    pub states_received: u64,
    /// Controller cycles whose state never arrived (gaps in the controller's timestamps or sequence numbers).
    pub states_lost: u64,
    /// The robot's cycle (ns; 0 when unknown).
    pub period_ns: u64,
}

/// The robot over iceoryx2 (`truepose virtual-robot`, or any process serving the services).
#[derive(Debug)]
pub struct IceoryxLink {
    command: Publisher<JointCommand>,
    state: Subscriber<JointState>,
    seq: u64,
    received: u64,
    lost: u64,
    last_state_seq: u64,
}

impl IceoryxLink {
    /// Opens the command and state services on `bus`.
    pub fn new(bus: &Bus) -> Result<Self, LinkError> {
        Ok(Self {
            command: bus.publisher(Service::Command)?,
            state: bus.subscriber(Service::State)?,
            seq: 0,
            received: 0,
            lost: 0,
            last_state_seq: 0,
        })
    }
}

impl RobotLink for IceoryxLink {
    fn poll(&mut self, f: &mut dyn FnMut(u64, SVector<f64, 6>, SVector<f64, 6>)) -> Result<(), LinkError> {
        while let Some(s) = self.state.try_recv()? {
            if self.last_state_seq > 0 && s.seq > self.last_state_seq + 1 {
                self.lost += s.seq - self.last_state_seq - 1;
            }
            self.last_state_seq = s.seq;
            self.received += 1;
            f(s.stamp_ns, SVector::from(s.q_rad), SVector::from(s.qd_rad_s));
        }
        Ok(())
    }

    fn stats(&self) -> LinkStats {
        LinkStats { states_received: self.received, states_lost: self.lost, period_ns: 0 }
    }

    fn warm(&mut self) {
        self.state.connect();
        self.command.warm();
    }

    fn send(&mut self, q: &SVector<f64, 6>) -> Result<(), LinkError> {
        self.seq += 1;
        Ok(self.command.send(JointCommand {
            seq: self.seq,
            sent_ns: now_ns(),
            q_rad: (*q).into(),
            flags: 0,
            reserved: 0,
        })?)
    }

    fn stop(&mut self, q: &SVector<f64, 6>) -> Result<(), LinkError> {
        self.seq += 1;
        Ok(self.command.send(JointCommand {
            seq: self.seq,
            sent_ns: now_ns(),
            q_rad: (*q).into(),
            flags: JointCommand::STOP,
            reserved: 0,
        })?)
    }
}

/// Percentiles of one histogram (µs).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, Default)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// p50 (µs).
    pub p50_us: f64,
    /// p99 (µs).
    pub p99_us: f64,
    /// p99.9 (µs).
    pub p999_us: f64,
    /// max (µs).
    pub max_us: f64,
}

fn percentiles(h: &Histogram<u64>) -> Percentiles {
    let q = |x: f64| h.value_at_quantile(x) as f64 / 1e3;
    Percentiles { count: h.len(), p50_us: q(0.5), p99_us: q(0.99), p999_us: q(0.999), max_us: h.max() as f64 / 1e3 }
}

/// How a run ended and what it measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunReport {
    /// `done`, `fault: …`, `stopped`, `robot link: …`.
    pub outcome: String,
    /// One entry per finished target.
    pub targets: Vec<TargetReport>,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that started later than one period after their deadline.
    pub overruns: u64,
    /// Telemetry records dropped because the consumer lagged.
    pub telemetry_dropped: u64,
    /// Compute time per cycle: wake-up to joint command sent (inputs, controller, command).
    pub compute: Percentiles,
    /// Of which: the controller's own tick (feedback law, IK), without any IPC.
    pub tick: Percentiles,
    /// Of which: reading the joint states and tracker samples (IPC receive).
    pub inputs: Percentiles,
    /// Of which: sending the joint command (IPC publish, or the RTDE package).
    pub send: Percentiles,
    /// Not in `compute`: handling the inputs that arrived in the spin before the deadline
    /// (per cycle, the cycles where some did).
    pub inputs_before_deadline: Percentiles,
    /// Not in `compute`: after the command, solving the goal the tick asked for (IK).
    pub prepare: Percentiles,
    /// All the loop's work in a cycle, waiting excluded: inputs before the deadline, compute,
    /// prepare, the status publish and the telemetry record.
    pub work: Percentiles,
    /// Deviation of the cycle period from nominal (|actual − nominal|).
    pub period_jitter: Percentiles,
    /// Age of a tracker sample when used (exposure to use).
    pub sample_age: Percentiles,
    /// Tracker exposure to the command sent in the same cycle.
    pub exposure_to_command: Percentiles,
    /// Newest joint state's arrival to the command sent in the same cycle (the robot round trip
    /// on this side of the wire).
    pub state_to_command: Percentiles,
    /// What the robot link counted (states received, cycles lost on the wire).
    pub link: LinkStats,
    /// Heap allocations the loop thread made in its cycles: from the real-time pool
    /// ([`crate::RtPool`]; iceoryx2 allocates one small block per loaned sample) and from the
    /// system allocator (none when the pool is the global allocator).
    pub loop_allocations: LoopAllocations,
    /// Status flags seen during the run (OR of all cycles).
    pub flags_seen: u32,
}

/// Heap allocations made by the loop thread in its cycles (see [`crate::rt_alloc`]).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
pub struct LoopAllocations {
    /// Served by the real-time pool.
    pub pool: u64,
    /// Served by the system allocator (a `malloc` in the loop).
    pub system: u64,
}

/// How [`run`] runs the loop.
#[derive(Debug, Clone, Copy)]
pub struct RunOptions<'a> {
    /// Loop rate (Hz).
    pub rate_hz: f64,
    /// Spin this long before each deadline instead of sleeping (µs).
    pub spin_us: u64,
    /// Never sleep: poll the inputs the whole cycle, at SCHED_OTHER (nice −20) outside the
    /// `spin_us` window (so the kernel's real-time throttling never sees a busy SCHED_FIFO thread)
    /// and at the thread's real-time priority inside it.
    pub busy: bool,
    /// Write an HdrHistogram interval log here.
    pub hdr_log: Option<&'a std::path::Path>,
    /// Print one line per finished target on standard error (from the telemetry thread).
    pub progress: bool,
    /// The CPU the loop is pinned to ([`harden`]): the helper threads keep off it.
    pub rt_cpu: Option<usize>,
}

#[derive(Debug, Clone, Copy)]
enum Record {
    Cycle {
        compute_ns: u64,
        tick_ns: u64,
        inputs_ns: u64,
        send_ns: u64,
        early_ns: u64,
        prepare_ns: u64,
        work_ns: u64,
        period_ns: u64,
        age_ns: u64,
        latency_ns: u64,
        state_ns: u64,
    },
    Target(TargetReport),
}

/// A histogram for 1 ns … 60 s at 3 significant digits (fixed bounds: recording never allocates).
fn histogram() -> Histogram<u64> {
    Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)
        .unwrap_or_else(|_| Histogram::new(3).unwrap_or_else(|_| unreachable!("3 significant digits are valid")))
}

struct Telemetry {
    compute: Histogram<u64>,
    tick: Histogram<u64>,
    inputs: Histogram<u64>,
    send: Histogram<u64>,
    early: Histogram<u64>,
    prepare: Histogram<u64>,
    work: Histogram<u64>,
    jitter: Histogram<u64>,
    age: Histogram<u64>,
    latency: Histogram<u64>,
    state: Histogram<u64>,
    targets: Vec<TargetReport>,
    /// Per-second interval histograms (offset from the start, compute, exposure→command).
    intervals: Vec<(std::time::Duration, Histogram<u64>, Histogram<u64>)>,
}

impl Telemetry {
    fn empty() -> Self {
        let h = histogram;
        Telemetry {
            compute: h(),
            tick: h(),
            inputs: h(),
            send: h(),
            early: h(),
            prepare: h(),
            work: h(),
            jitter: h(),
            age: h(),
            latency: h(),
            state: h(),
            targets: Vec::new(),
            intervals: Vec::new(),
        }
    }
}

/// Length of one interval of the HdrHistogram interval log.
const INTERVAL: std::time::Duration = std::time::Duration::from_secs(1);

/// Writes the interval log (one compute and one exposure→command histogram per interval, tagged).
fn write_interval_log(path: &std::path::Path, start: std::time::SystemTime, t: &Telemetry) -> std::io::Result<()> {
    use hdrhistogram::serialization::V2DeflateSerializer;
    use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
    let mut buf = Vec::new();
    let mut ser = V2DeflateSerializer::new();
    {
        let mut w = IntervalLogWriterBuilder::new()
            .add_comment("truepose run: controller loop, values in ns")
            .with_start_time(start)
            .with_max_value_divisor(1000.0)
            .begin_log_with(&mut buf, &mut ser)
            .map_err(std::io::Error::other)?;
        for (offset, compute, latency) in &t.intervals {
            for (h, tag) in [(compute, "compute"), (latency, "exposure_to_command")] {
                let tag = Tag::new(tag);
                w.write_histogram(h, *offset, INTERVAL, tag).map_err(|e| std::io::Error::other(format!("{e:?}")))?;
            }
        }
    }
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, &buf)?;
    std::fs::rename(&tmp, path)
}

/// Returns the calling thread to normal scheduling on every CPU but the loop's (`rt_cpu`, when
/// there is another): a thread inherits SCHED_FIFO and the affinity of the real-time thread that
/// spawned it, and must neither compete with it nor leave its caches to it cold.
fn unharden(rt_cpu: Option<usize>) {
    let _ = set_policy(None);
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    let _ = set_affinity((0..n).filter(|&c| n == 1 || Some(c) != rt_cpu));
}

fn progress_line(r: &TargetReport, total: Option<usize>) -> String {
    let total = total.map_or("?".to_owned(), |t| t.to_string());
    let err = match (r.error_mm, r.error_deg) {
        (Some(p), Some(d)) => format!("error {p:.3} mm {d:.4}°"),
        _ => "no measurement".to_owned(),
    };
    let c = r.correction_mm;
    let how = if r.converged {
        "converged"
    } else if r.frozen {
        "feedback frozen"
    } else {
        "not converged"
    };
    format!(
        "truepose run: target {}/{total}: {how}, {} rounds, {err}, correction [{:.3}, {:.3}, {:.3}] mm",
        r.index + 1,
        r.rounds,
        c[0],
        c[1],
        c[2]
    )
}

fn consume(
    rx: Receiver<Record>,
    nominal_period_ns: u64,
    progress: Option<Option<usize>>,
    rt_cpu: Option<usize>,
) -> Telemetry {
    unharden(rt_cpu);
    let h = histogram;
    let mut t = Telemetry::empty();
    let started = std::time::Instant::now();
    let (mut ic, mut il, mut interval_start) = (h(), h(), std::time::Duration::ZERO);
    // Poll rather than block: a blocked receiver makes every `try_send` of the real-time thread
    // a futex wake-up (a syscall in the loop); polling every 5 ms keeps the sender syscall-free.
    loop {
        let r = match rx.try_recv() {
            Ok(r) => r,
            Err(crossbeam::channel::TryRecvError::Empty) => {
                std::thread::sleep(std::time::Duration::from_millis(5));
                continue;
            }
            Err(crossbeam::channel::TryRecvError::Disconnected) => break,
        };
        match r {
            Record::Cycle {
                compute_ns,
                tick_ns,
                inputs_ns,
                send_ns,
                early_ns,
                prepare_ns,
                work_ns,
                period_ns,
                age_ns,
                latency_ns,
                state_ns,
            } => {
                if state_ns > 0 {
                    t.state.saturating_record(state_ns);
                }
                let now = started.elapsed();
                if now - interval_start >= INTERVAL {
                    t.intervals.push((
                        interval_start,
                        std::mem::replace(&mut ic, h()),
                        std::mem::replace(&mut il, h()),
                    ));
                    interval_start = now;
                }
                ic.saturating_record(compute_ns.max(1));
                if latency_ns > 0 {
                    il.saturating_record(latency_ns);
                }
                t.compute.saturating_record(compute_ns.max(1));
                t.tick.saturating_record(tick_ns.max(1));
                t.inputs.saturating_record(inputs_ns.max(1));
                t.send.saturating_record(send_ns.max(1));
                if early_ns > 0 {
                    t.early.saturating_record(early_ns);
                }
                t.prepare.saturating_record(prepare_ns.max(1));
                t.work.saturating_record(work_ns.max(1));
                if period_ns > 0 {
                    t.jitter.saturating_record(period_ns.abs_diff(nominal_period_ns).max(1));
                }
                if age_ns > 0 {
                    t.age.saturating_record(age_ns);
                }
                if latency_ns > 0 {
                    t.latency.saturating_record(latency_ns);
                }
            }
            Record::Target(r) => {
                if let Some(total) = progress {
                    eprintln!("{}", progress_line(&r, total));
                }
                t.targets.push(r);
            }
        }
    }
    t.intervals.push((interval_start, ic, il));
    t
}

/// The loop's inputs: joint states, tracker samples and (streamed programs) targets, with what
/// arrived since the cycle's last [`Inputs::take_cycle`].
struct Inputs<'s> {
    tracker: &'s Subscriber<TrackerSample>,
    targets: Option<&'s Subscriber<Target>>,
    next_target: u64,
    program_id: u64,
    started_ns: u64,
    got_state: bool,
    newest_state_ns: u64,
    newest_age_ns: u64,
}

impl Inputs<'_> {
    /// Hands everything that arrived to the controller; returns whether anything did.
    ///
    /// # Real-time
    /// Non-blocking, allocation-free.
    fn read(&mut self, ctl: &mut Controller<'_>, link: &mut dyn RobotLink, now: u64) -> Result<bool, String> {
        let mut got = false;
        let (got_state, newest) = (&mut self.got_state, &mut self.newest_state_ns);
        link.poll(&mut |t, q, qd| {
            ctl.on_joint_state(t, q, qd);
            *got_state = true;
            *newest = t;
            got = true;
        })
        .map_err(|e| e.to_string())?;
        if let Some(sub) = self.targets {
            got |= take_targets(ctl, sub, &mut self.next_target, &mut self.program_id, self.started_ns)
                .map_err(|e| format!("fault: targets stream: {e}"))?;
        }
        while let Ok(Some(s)) = self.tracker.try_recv() {
            ctl.on_tracker(&s, now);
            self.newest_age_ns = now.saturating_sub(s.exposure_ns);
            got = true;
        }
        Ok(got)
    }

    /// Connects the subscribers to publishers that joined.
    fn connect(&self) {
        self.tracker.connect();
        if let Some(t) = self.targets {
            t.connect();
        }
    }

    /// (a joint state arrived, the newest state's stamp, the newest tracker sample's age) since
    /// the last call.
    fn take_cycle(&mut self) -> (bool, u64, u64) {
        let r = (self.got_state, self.newest_state_ns, self.newest_age_ns);
        (self.got_state, self.newest_state_ns, self.newest_age_ns) = (false, 0, 0);
        r
    }
}

/// Moves every streamed target that has arrived into the controller's program; returns whether any did.
fn take_targets(
    ctl: &mut Controller<'_>,
    sub: &Subscriber<Target>,
    next: &mut u64,
    program_id: &mut u64,
    started_ns: u64,
) -> Result<bool, String> {
    let mut got = false;
    while let Some(t) = sub.try_recv().map_err(|e| e.to_string())? {
        if *next == 0 {
            if t.program_id < started_ns || t.index != 0 {
                continue; // the history of a program sent before this run
            }
            *program_id = t.program_id;
        } else if t.program_id != *program_id {
            return Err(format!("target {} belongs to another program (a second sender?)", t.index));
        }
        if t.index != *next {
            return Err(format!("target {} arrived after {}: targets were lost", t.index, *next - 1));
        }
        let [w, x, y, z] = t.quaternion;
        let q = nalgebra::UnitQuaternion::try_new(nalgebra::Quaternion::new(w, x, y, z), 1e-6)
            .filter(|_| t.position_mm.iter().all(|v| v.is_finite()))
            .ok_or_else(|| format!("target {}: not a pose (position or quaternion invalid)", t.index))?;
        let pose = Pose::from_parts(nalgebra::Vector3::from(t.position_mm).into(), q.to_rotation_matrix());
        ctl.push_target(pose, t.flags & Target::LAST != 0).map_err(|e| format!("target {}: {e}", t.index))?;
        *next += 1;
        got = true;
    }
    Ok(got)
}

/// The command path is warmed this long before the deadline (ns).
const WARM_AHEAD_NS: u64 = 20_000;

/// How the loop waits for its deadline.
#[derive(Debug, Clone, Copy)]
enum Wait {
    /// Sleep until the spin window.
    Sleep,
    /// Poll until the spin window too, at normal priority; `Some(priority)`: the thread's
    /// SCHED_FIFO priority, taken back for the spin window and the cycle.
    Busy(Option<i32>),
}

/// The calling thread's SCHED_FIFO priority, if it runs under SCHED_FIFO.
fn fifo_priority() -> Option<i32> {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pthread_getschedparam writes into the two locals we own.
    #[allow(unsafe_code)]
    let r = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    (r == 0 && policy == libc::SCHED_FIFO).then_some(param.sched_priority)
}

/// Sets the calling thread's policy (SCHED_FIFO at `priority`, or SCHED_OTHER).
fn set_policy(priority: Option<i32>) -> std::io::Result<()> {
    let (policy, p) = priority.map_or((libc::SCHED_OTHER, 0), |p| (libc::SCHED_FIFO, p));
    let param = libc::sched_param { sched_priority: p };
    // SAFETY: a plain syscall on the current thread with a valid parameter.
    #[allow(unsafe_code)]
    let r = unsafe { libc::pthread_setschedparam(libc::pthread_self(), policy, &param) };
    if r == 0 { Ok(()) } else { Err(std::io::Error::from_raw_os_error(r)) }
}

/// Lets the calling thread (and the threads it creates later) run on `cpus` only.
fn set_affinity(cpus: impl IntoIterator<Item = usize>) -> std::io::Result<()> {
    // SAFETY: sched_setaffinity on the calling thread with a cpu_set_t zero-initialised as the C
    // API expects.
    #[allow(unsafe_code)]
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for c in cpus {
            libc::CPU_SET(c, &mut set);
        }
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    }
}

/// Waits until `spin_ns` before the deadline (sleeping, or polling at normal priority), then
/// spins to it calling `poll`: the wake-up latency of a sleeping (virtual) CPU is paid before the
/// deadline instead of after it, and the inputs arriving in the spin are handled when they arrive.
/// Stops at `poll`'s first error.
fn wait_until(
    deadline_ns: u64,
    spin_ns: u64,
    wait: Wait,
    mut poll: impl FnMut() -> Result<(), String>,
) -> Result<(), String> {
    let wake = deadline_ns.saturating_sub(spin_ns);
    match wait {
        Wait::Sleep => {
            let ts = libc::timespec {
                tv_sec: (wake / 1_000_000_000) as libc::time_t,
                tv_nsec: (wake % 1_000_000_000) as libc::c_long,
            };
            // SAFETY: clock_nanosleep reads the timespec we own; a null remainder is allowed with TIMER_ABSTIME.
            #[allow(unsafe_code)]
            unsafe {
                libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut());
            }
        }
        Wait::Busy(priority) => {
            if now_ns() < wake {
                if priority.is_some() {
                    let _ = set_policy(None);
                }
                let mut r: Result<(), String> = Ok(());
                while r.is_ok() && now_ns() < wake {
                    r = poll();
                    std::hint::spin_loop();
                }
                if priority.is_some() {
                    let _ = set_policy(priority); // it held this policy before: permitted
                }
                r?;
            }
        }
    }
    while now_ns() < deadline_ns {
        poll()?;
        std::hint::spin_loop();
    }
    Ok(())
}

/// Pins the calling thread (and the threads it creates later) to `cpu`.
pub fn pin_to_cpu(cpu: usize) -> std::io::Result<()> {
    set_affinity([cpu])
}

/// Real-time hardening of the calling thread: lock memory, SCHED_FIFO, pin to `cpu`.
/// Returns one line per step saying whether it took effect (unprivileged runs are refused).
pub fn harden(priority: i32, cpu: Option<usize>) -> Vec<String> {
    let mut out = Vec::new();
    // SAFETY: mlockall on the current process with valid flags.
    #[allow(unsafe_code)]
    let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    out.push(if r == 0 {
        "mlockall: locked".into()
    } else {
        format!("mlockall: refused ({})", std::io::Error::last_os_error())
    });
    out.push(match set_policy(Some(priority)) {
        Ok(()) => format!("SCHED_FIFO priority {priority}: set"),
        Err(e) => format!("SCHED_FIFO: refused ({e})"),
    });
    if let Some(c) = cpu {
        out.push(match pin_to_cpu(c) {
            Ok(()) => format!("pinned to CPU {c}"),
            Err(e) => format!("affinity: refused ({e})"),
        });
    }
    out
}

/// Runs the controller until the program is done, faults, the link fails or `stop` is set.
/// With `targets`, the program is streamed: targets are appended as they arrive (a gap faults).
/// A watcher thread puts a deadline on the tracker's notifications and marks the tracker dead
/// when its publisher is gone; no joint state for [`Config::robot_timeout_ns`] ends the run.
///
/// [`Config::robot_timeout_ns`]: crate::Config::robot_timeout_ns
#[allow(clippy::too_many_arguments)]
pub fn run(
    ctl: &mut Controller<'_>,
    link: &mut dyn RobotLink,
    bus: &Bus,
    tracker: &Subscriber<TrackerSample>,
    targets: Option<&Subscriber<Target>>,
    status_out: &Publisher<ControllerStatus>,
    opts: &RunOptions<'_>,
    stop: &Arc<AtomicBool>,
) -> RunReport {
    let wall_start = std::time::SystemTime::now();
    let period_ns = (1e9 / opts.rate_hz) as u64;
    let (tx, rx) = bounded::<Record>(4096);
    let mut dropped = 0u64;
    let total = targets.is_none().then(|| ctl.program_len());
    let progress = opts.progress.then_some(total);
    let rt_cpu = opts.rt_cpu;
    let consumer = std::thread::spawn(move || consume(rx, period_ns, progress, rt_cpu));
    let watching = Arc::new(AtomicBool::new(false));
    let tracker_dead = Arc::new(AtomicBool::new(false));
    let watcher = {
        let (domain, quit, dead) = (bus.domain().to_owned(), watching.clone(), tracker_dead.clone());
        let deadline = std::time::Duration::from_nanos(ctl.config().tracker_timeout_ns.max(10_000_000));
        std::thread::spawn(move || {
            unharden(rt_cpu);
            let bus = Bus::new(&domain, "controller-watch")?;
            bus.watch::<TrackerSample>(Service::Tracker, deadline, &quit, |alive| dead.store(!alive, Ordering::Relaxed))
        })
    };
    let robot_timeout_ns = ctl.config().robot_timeout_ns;
    // Sleeps end when asked, not up to 50 µs later (the default slack of a normal thread).
    // SAFETY: prctl on the calling thread with an integer argument.
    #[allow(unsafe_code)]
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
    let wait = if opts.busy { Wait::Busy(fifo_priority()) } else { Wait::Sleep };
    if let Wait::Busy(Some(_)) = wait {
        // Outside the window the thread polls under SCHED_OTHER: at the highest normal priority,
        // so that other normal threads on its CPU take as little of it as the scheduler allows.
        // SAFETY: plain syscalls on the calling thread; a refusal only leaves the nice value.
        #[allow(unsafe_code)]
        unsafe {
            let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
            libc::setpriority(libc::PRIO_PROCESS, tid, -20);
        }
    }
    let mut deadline = now_ns() + period_ns;
    let (mut cycles, mut overruns, mut flags_seen) = (0u64, 0u64, 0u32);
    let mut last_start = 0u64;
    let mut last_state_ns = now_ns();
    let mut last_q: Option<SVector<f64, 6>> = None;
    let mut inputs = Inputs {
        tracker,
        targets,
        next_target: 0,
        program_id: 0,
        started_ns: now_ns(),
        got_state: false,
        newest_state_ns: 0,
        newest_age_ns: 0,
    };
    // Connections to the publishers and subscribers already there are made here, not in a cycle.
    link.warm();
    status_out.warm();
    inputs.connect();
    let allocations_before = crate::rt_alloc::counts();
    crate::rt_alloc::enter();
    let outcome: String = loop {
        // Before the deadline: inputs are taken as they arrive (the spin keeps their code and
        // the shared memory warm), so the cycle itself mostly finds them handled.
        let mut early_ns = 0;
        let mut warmed = false;
        let waited = if link.paces() {
            link.wait_state(2 * period_ns);
            Ok(())
        } else {
            wait_until(deadline, opts.spin_us * 1000, wait, || {
                let t = now_ns();
                let got = inputs.read(ctl, link, t)?;
                if got {
                    early_ns += now_ns() - t;
                }
                // Once, just before the deadline: what the send will touch.
                if !warmed && t + WARM_AHEAD_NS >= deadline {
                    link.warm();
                    // Peers that joined since (a restarted tracker, a monitor) are connected here.
                    status_out.warm();
                    inputs.connect();
                    warmed = true;
                }
                Ok(())
            })
        };
        if let Err(e) = waited {
            break e;
        }
        let start = now_ns();
        if start > deadline + period_ns {
            overruns += 1;
            deadline = start; // do not try to catch up with a burst of cycles
        }
        deadline += period_ns;
        if stop.load(Ordering::Relaxed) {
            break "stopped".into();
        }
        if let Err(e) = inputs.read(ctl, link, start) {
            break e;
        }
        let (got_state, newest_state, newest_age) = inputs.take_cycle();
        if got_state {
            last_state_ns = start;
        } else if start.saturating_sub(last_state_ns) > robot_timeout_ns {
            flags_seen |= status::ROBOT_DEAD;
            break format!("robot link: no joint state for {} ms", robot_timeout_ns / 1_000_000);
        }
        let inputs_done = now_ns();
        ctl.set_tracker_dead(tracker_dead.load(Ordering::Relaxed));
        let tick = ctl.tick(start);
        let tick_done = now_ns();
        flags_seen |= tick.flags;
        if let Some(q) = tick.command {
            if let Err(e) = link.send(&q) {
                break e.to_string();
            }
            last_q = Some(q);
        }
        let sent = now_ns();
        // Off the command's latency: the solve of a goal this tick asked for (the next tick uses it).
        ctl.prepare();
        let prepared = now_ns();
        let c = ctl.correction();
        let _ = status_out.send(ControllerStatus {
            seq: cycles,
            stamp_ns: sent,
            target_index: ctl.target_index() as u32,
            round: ctl.round(),
            flags: tick.flags,
            program_len: ctl.program_len() as u32,
            correction: [c[0], c[1], c[2], c[3], c[4], c[5]],
            error_mm_deg: ctl.last_error().map_or([f64::NAN; 2], |(mm, deg)| [mm, deg]),
        });
        let latency = if tick.used_exposure_ns > 0 { sent.saturating_sub(tick.used_exposure_ns) } else { 0 };
        let end = now_ns();
        let rec = Record::Cycle {
            compute_ns: sent - start,
            tick_ns: tick_done - inputs_done,
            inputs_ns: inputs_done - start,
            send_ns: sent - tick_done,
            early_ns,
            prepare_ns: prepared - sent,
            work_ns: early_ns + (end - start),
            period_ns: if last_start > 0 { start - last_start } else { 0 },
            age_ns: newest_age,
            latency_ns: latency,
            state_ns: if newest_state > 0 && tick.command.is_some() { sent.saturating_sub(newest_state) } else { 0 },
        };
        last_start = start;
        if let Err(TrySendError::Full(_)) = tx.try_send(rec) {
            dropped += 1;
        }
        cycles += 1;
        if let Some(r) = tick.finished
            && let Err(TrySendError::Full(_)) = tx.try_send(Record::Target(r))
        {
            dropped += 1;
        }
        match tick.event {
            Some(Event::TargetDone(_)) | None => {}
            Some(Event::Done) => break "done".into(),
            Some(Event::Faulted(f)) => {
                break match f {
                    Fault::Ik { target, error } => format!("fault: IK failed at target {target}: {error}"),
                    Fault::NotSettling { target } => format!("fault: the robot did not settle at target {target}"),
                };
            }
        }
    };
    crate::rt_alloc::leave();
    let allocations = crate::rt_alloc::counts();
    if let Some(q) = last_q {
        let _ = link.stop(&q);
    }
    drop(tx);
    watching.store(true, Ordering::Relaxed);
    let t = consumer.join().unwrap_or_else(|_| Telemetry::empty());
    let mut outcome = outcome;
    match watcher.join() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => outcome = format!("{outcome} (tracker watch: {e})"),
        Err(_) => outcome = format!("{outcome} (tracker watch panicked)"),
    }
    if let Some(p) = opts.hdr_log
        && let Err(e) = write_interval_log(p, wall_start, &t)
    {
        outcome = format!("{outcome} (hdr log {}: {e})", p.display());
    }
    RunReport {
        outcome,
        targets: t.targets,
        cycles,
        overruns,
        telemetry_dropped: dropped,
        compute: percentiles(&t.compute),
        tick: percentiles(&t.tick),
        inputs: percentiles(&t.inputs),
        send: percentiles(&t.send),
        inputs_before_deadline: percentiles(&t.early),
        prepare: percentiles(&t.prepare),
        work: percentiles(&t.work),
        period_jitter: percentiles(&t.jitter),
        sample_age: percentiles(&t.age),
        exposure_to_command: percentiles(&t.latency),
        state_to_command: percentiles(&t.state),
        link: link.stats(),
        loop_allocations: LoopAllocations {
            pool: allocations.0 - allocations_before.0,
            system: allocations.1 - allocations_before.1,
        },
        flags_seen,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEADLINE_NS: u64 = 30_000_000;
    const SPIN_NS: u64 = 15_000_000;

    /// (first poll, last poll, polls, returned) in ns relative to the call, waiting 30 ms with a
    /// 15 ms spin window (wide: a loaded test machine may wake a sleeper milliseconds late).
    fn waited(wait: Wait) -> (u64, u64, u64, u64) {
        let t0 = now_ns();
        let (mut first, mut last, mut n) = (0, 0, 0u64);
        wait_until(t0 + DEADLINE_NS, SPIN_NS, wait, || {
            let t = now_ns() - t0;
            if n == 0 {
                first = t;
            }
            last = t;
            n += 1;
            Ok(())
        })
        .unwrap();
        (first, last, n, now_ns() - t0)
    }

    #[test]
    fn sleeping_polls_only_in_the_spin_window_and_busy_polls_all_along() {
        let window = DEADLINE_NS - SPIN_NS;
        let (first, last, n, back) = waited(Wait::Sleep);
        assert!(first >= window, "a sleeping wait polls from the window on (first poll at {first} ns)");
        assert!(n >= 1 && back >= DEADLINE_NS, "{n} polls, back at {back} ns");
        assert!(last < back, "no poll after the deadline");
        let (first, _, n, back) = waited(Wait::Busy(None));
        assert!(first < window, "a busy wait polls from the start (first poll at {first} ns)");
        assert!(n > 100 && back >= DEADLINE_NS, "{n} polls, back at {back} ns");
    }

    #[test]
    fn a_failing_poll_ends_the_wait_with_its_error() {
        for wait in [Wait::Sleep, Wait::Busy(None)] {
            let t0 = now_ns();
            let mut n = 0;
            // Sleeping 5 ms, then a 45 ms window: the third poll fails well before the deadline.
            let r = wait_until(t0 + 50_000_000, 45_000_000, wait, || {
                n += 1;
                if n == 3 { Err("link down".to_owned()) } else { Ok(()) }
            });
            assert_eq!(r, Err("link down".to_owned()), "{wait:?}");
            assert_eq!(n, 3, "no poll after the error");
            assert!(now_ns() - t0 < 50_000_000, "the wait ends at the error, not at the deadline");
        }
    }
}
