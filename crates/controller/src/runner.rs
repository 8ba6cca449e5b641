//! The fixed-rate loop: waits for each deadline (taking inputs as they arrive in the spin before
//! it), ticks the [`Controller`], sends its command over the [`RobotLink`], publishes the status,
//! solves the next goal after the send, and hands telemetry to [`crate::telemetry`]. Thread set-up
//! and the wait itself are in [`crate::rt_thread`].

use crate::control::{Controller, Event};
use crate::link::{CommandGuard, Guarded, LinkError, RobotLink};
use crate::report::{LoopAllocations, Outcome, Rejections, RunReport};
use crate::rt_thread::{self, Wait};
use crate::stages::Stage;
use crate::telemetry::{LogRequest, Record, Telemetry, consume, percentiles};
use crossbeam::channel::{TrySendError, bounded};
use inputs::Inputs;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use truepose_bus::{Bus, ControllerStatus, Publisher, Service, Subscriber, Target, TrackerSample, now_ns, status};

mod inputs;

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
    /// Write an HdrHistogram interval log here (tagged: compute, exposure_to_command).
    pub hdr_log: Option<&'a std::path::Path>,
    /// Write one HdrHistogram interval log per [`Stage`] in this (existing) directory:
    /// `<stage>.hlog`.
    pub hdr_dir: Option<&'a std::path::Path>,
    /// End the run after this long (ns) with [`Outcome::DurationReached`] (the robot holds).
    pub duration_ns: Option<u64>,
    /// Print one line per finished target on standard error (from the telemetry thread).
    pub progress: bool,
    /// The CPU the loop is pinned to ([`harden`]): the helper threads keep off it.
    pub rt_cpu: Option<usize>,
    /// The command guard every command passes just before it leaves.
    pub guard: Option<CommandGuard>,
    /// Fault injection (tests of the guard): corrupt the command at a target.
    pub inject: Option<Inject>,
    /// Every finished target's report is also offered here, as it finishes (from the telemetry
    /// thread, never the loop; `try_send`: a full channel loses the copy, not the report's own).
    pub targets_out: Option<&'a crossbeam::channel::Sender<crate::TargetReport>>,
}

/// Fault injection for tests: the command of the first cycle at `target` is corrupted, as a
/// faulty controller would send it, so that the command guard can be seen to refuse it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Inject {
    /// The target index whose first command is corrupted.
    pub target: usize,
    /// How.
    pub kind: InjectKind,
}

/// How an injected command is corrupt.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InjectKind {
    /// Joint 1 becomes NaN.
    NonFinite,
    /// Joint 1 goes 10° beyond its upper limit.
    OutOfLimits,
    /// Joint 1 steps by ten cycles' worth of motion at the speed limit.
    Step,
}

impl InjectKind {
    /// Parses `non-finite`, `out-of-limits`, `step`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "non-finite" => Some(InjectKind::NonFinite),
            "out-of-limits" => Some(InjectKind::OutOfLimits),
            "step" => Some(InjectKind::Step),
            _ => None,
        }
    }
}

impl Default for RunOptions<'_> {
    fn default() -> Self {
        Self {
            rate_hz: crate::config::DEFAULT_RATE_HZ,
            spin_us: 0,
            busy: false,
            hdr_log: None,
            hdr_dir: None,
            duration_ns: None,
            progress: false,
            rt_cpu: None,
            guard: None,
            inject: None,
            targets_out: None,
        }
    }
}

/// What the loop talks to: the robot, the bus and its services, and the stop flag.
pub struct Ports<'a> {
    /// The robot.
    pub link: &'a mut dyn RobotLink,
    /// The bus of the cell's domain (the tracker watcher opens its own node on it).
    pub bus: &'a Bus,
    /// Tracker samples.
    pub tracker: &'a Subscriber<TrackerSample>,
    /// Streamed targets (`run --program-service`); `None` for a fixed program.
    pub targets: Option<&'a Subscriber<Target>>,
    /// The controller's status, published every cycle.
    pub status: &'a Publisher<ControllerStatus>,
    /// Set by a signal handler: the loop ends at the next cycle ("stopped").
    pub stop: &'a Arc<AtomicBool>,
}

impl std::fmt::Debug for Ports<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ports").field("domain", &self.bus.domain()).field("streamed", &self.targets.is_some()).finish()
    }
}

/// The command path is warmed this long before the deadline (ns).
const WARM_AHEAD_NS: u64 = 20_000;

/// Runs the controller until the program is done, faults, the link fails or `stop` is set.
/// With `targets`, the program is streamed: targets are appended as they arrive (a gap faults).
/// A watcher thread puts a deadline on the tracker's notifications and marks the tracker dead
/// when its publisher is gone; no joint state for [`Config::robot_timeout_ns`] ends the run.
///
/// [`Config::robot_timeout_ns`]: crate::Config::robot_timeout_ns
pub fn run(ctl: &mut Controller<'_>, ports: Ports<'_>, opts: &RunOptions<'_>) -> RunReport {
    let Ports { link: raw_link, bus, tracker, targets, status: status_out, stop } = ports;
    // The guard wraps the link: the last code before a command leaves. Without one given, the
    // controller's own configuration on the model's joint limits.
    let guard = opts.guard.unwrap_or_else(|| {
        let l = ctl.limits();
        ctl.config().guard(l, opts.rate_hz)
    });
    let mut guarded = Guarded::new(raw_link, guard);
    let link: &mut Guarded<'_> = &mut guarded;
    let mut injected = false;
    // Targets finished without a measurement (counted here, not from the telemetry, which may
    // drop records).
    let (mut unrefined, mut not_converged) = (0usize, 0usize);
    let wall_start = std::time::SystemTime::now();
    let period_ns = (1e9 / opts.rate_hz) as u64;
    let (tx, rx) = bounded::<Record>(4096);
    let mut dropped = 0u64;
    let total = targets.is_none().then(|| ctl.program_len());
    let progress = opts.progress.then_some(total);
    let rt_cpu = opts.rt_cpu;
    let logs = LogRequest { start: wall_start, tagged: opts.hdr_log.is_some(), per_stage: opts.hdr_dir.is_some() };
    let sink = opts.targets_out.cloned();
    let consumer = std::thread::spawn(move || consume(rx, period_ns, progress, rt_cpu, logs, sink));
    let watching = Arc::new(AtomicBool::new(false));
    let tracker_dead = Arc::new(AtomicBool::new(false));
    let watcher = {
        let (domain, quit, dead) = (bus.domain().to_owned(), watching.clone(), tracker_dead.clone());
        let deadline = std::time::Duration::from_nanos(ctl.config().tracker_timeout_ns().max(10_000_000));
        std::thread::spawn(move || {
            rt_thread::unharden(rt_cpu);
            let bus = Bus::new(&domain, "controller-watch")?;
            bus.watch::<TrackerSample>(Service::Tracker, deadline, &quit, |alive| dead.store(!alive, Ordering::Relaxed))
        })
    };
    let robot_timeout_ns = ctl.config().robot_timeout_ns;
    // Sleeps end when asked, not up to 50 µs later (the default slack of a normal thread).
    let _ = rt_thread::set_timer_slack_ns(1);
    let wait = if opts.busy { Wait::Busy(rt_thread::fifo_priority()) } else { Wait::Sleep };
    if let Wait::Busy(Some(_)) = wait {
        // Outside the window the thread polls under SCHED_OTHER: at the highest normal priority,
        // so that other normal threads on its CPU take as little of it as the scheduler allows.
        // A refusal only leaves the nice value.
        let _ = rt_thread::set_nice(-20);
    }
    let mut deadline = now_ns() + period_ns;
    let (mut cycles, mut overruns, mut flags_seen) = (0u64, 0u64, 0u32);
    let mut last_start = 0u64;
    let mut last_state_ns = now_ns();
    let mut inputs = Inputs {
        tx: &tx,
        dropped: 0,
        sample_records: [(0, 0); 32],
        pending_samples: 0,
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
    let loop_started_ns = now_ns();
    let end_ns = opts.duration_ns.map(|d| loop_started_ns.saturating_add(d));
    let allocations_before = crate::rt_alloc::counts();
    crate::rt_alloc::enter();
    let outcome: Outcome = loop {
        // Before the deadline: inputs are taken as they arrive (the spin keeps their code and
        // the shared memory warm), so the cycle itself mostly finds them handled.
        let mut early_ns = 0;
        let mut warmed = false;
        let waited = if link.paces() {
            link.wait_state(2 * period_ns);
            Ok(())
        } else {
            rt_thread::wait_until(deadline, opts.spin_us * 1000, wait, || {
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
        // The cycle's intended start: its deadline (the robot's state when the robot paces).
        let deadline_of_cycle = deadline.min(start);
        if start > deadline + period_ns {
            overruns += 1;
            deadline = start; // do not try to catch up with a burst of cycles
        }
        deadline += period_ns;
        if stop.load(Ordering::Relaxed) {
            break Outcome::Stopped;
        }
        if end_ns.is_some_and(|e| start >= e) {
            break Outcome::DurationReached { ms: opts.duration_ns.unwrap_or(0) / 1_000_000 };
        }
        if let Err(e) = inputs.read(ctl, link, start) {
            break e;
        }
        let (got_state, newest_state, newest_age) = inputs.take_cycle();
        if got_state {
            last_state_ns = start;
        } else if start.saturating_sub(last_state_ns) > robot_timeout_ns {
            flags_seen |= status::ROBOT_DEAD;
            break Outcome::RobotLost { timeout_ms: robot_timeout_ns / 1_000_000 };
        }
        let inputs_done = now_ns();
        ctl.set_tracker_dead(tracker_dead.load(Ordering::Relaxed));
        let tick = ctl.tick(start);
        let tick_done = now_ns();
        flags_seen |= tick.flags;
        // The target finished in this tick is on record whatever becomes of the command.
        if let Some(r) = tick.finished {
            unrefined += usize::from(r.frozen);
            // Measured, refined round after round, and still outside the tolerance.
            not_converged += usize::from(r.rounds > 0 && !r.frozen && !r.converged);
            if let Err(TrySendError::Full(_)) = tx.try_send(Record::Target(r)) {
                dropped += 1;
            }
        }
        // A fault is the outcome: nothing more is sent in its tick (the robot holds below).
        if let Some(Event::Faulted(f)) = tick.event {
            break Outcome::Fault(f);
        }
        if tick.command.is_none()
            && let Err(e) = link.keep_alive()
        {
            break Outcome::RobotLink(e);
        }
        if let Some(mut q) = tick.command {
            if let Some(inj) = opts.inject
                && !injected
                && ctl.target_index() == inj.target
            {
                injected = true;
                q[0] = match inj.kind {
                    crate::runner::InjectKind::NonFinite => f64::NAN,
                    crate::runner::InjectKind::OutOfLimits => guard.limits_rad[0].1 + 10f64.to_radians(),
                    // Ten cycles' worth of motion in one: beyond the guard at any rate.
                    crate::runner::InjectKind::Step => q[0] + 10.0 * guard.max_speed_rad_s / opts.rate_hz,
                };
            }
            match link.send(&q) {
                Ok(()) => {}
                Err(LinkError::Refused(reason)) => {
                    flags_seen |= status::COMMAND_REFUSED | status::FAULTED;
                    break Outcome::CommandRefused { target: ctl.target_index(), reason };
                }
                Err(e) => break Outcome::RobotLink(e),
            }
        }
        let sent = now_ns();
        // Off the command's latency: the solve of a goal this tick asked for (the next tick uses it).
        ctl.prepare();
        let prepared = now_ns();
        let c = ctl.correction();
        let (rs, rj) = ctl.rejections();
        let _ = status_out.send(ControllerStatus {
            seq: cycles,
            stamp_ns: sent,
            target_index: ctl.target_index() as u32,
            round: ctl.round(),
            flags: tick.flags,
            program_len: ctl.program_len() as u32,
            correction: [c[0], c[1], c[2], c[3], c[4], c[5]],
            error_mm_deg: ctl.last_error().map_or([f64::NAN; 2], |(mm, deg)| [mm, deg]),
            rejected_samples: rs.map(|n| n.min(u32::MAX as u64) as u32),
            rejected_states: rj.map(|n| n.min(u32::MAX as u64) as u32),
            phase: ctl.phase_code(),
        });
        let latency = if tick.used_exposure_ns > 0 { sent.saturating_sub(tick.used_exposure_ns) } else { 0 };
        let end = now_ns();
        let intended = match (link.paces(), newest_state) {
            (false, _) => deadline_of_cycle,
            (true, 0) => start,
            (true, t) => t.min(start),
        };
        let rec = Record::Cycle {
            compute_ns: sent - start,
            deadline_ns: sent - intended,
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
        inputs.flush_samples();
        cycles += 1;
        match tick.event {
            Some(Event::TargetDone(_)) | None => {}
            Some(Event::Done) => break Outcome::Done,
            Some(Event::Faulted(f)) => break Outcome::Fault(f),
        }
    };
    let ended_ns = now_ns();
    inputs.flush_samples();
    dropped += inputs.dropped;
    crate::rt_alloc::leave();
    let allocations = crate::rt_alloc::counts();
    // The robot holds at the last command that passed the guard (a UR's servo program stops).
    let _ = link.hold();
    drop(tx);
    watching.store(true, Ordering::Relaxed);
    let mut t = consumer.join().unwrap_or_else(|_| Telemetry::empty());
    let mut problems = Vec::new();
    match watcher.join() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => problems.push(format!("tracker watch: {e}")),
        Err(_) => problems.push("tracker watch panicked".to_owned()),
    }
    if let Some(e) = &t.log_error {
        problems.push(format!("HDR interval logs: {e}"));
    }
    for (stage, text) in &t.logs {
        let path = match (stage, opts.hdr_log, opts.hdr_dir) {
            (None, Some(p), _) => p.to_owned(),
            (Some(s), _, Some(d)) => d.join(format!("{}.hlog", s.name())),
            _ => continue,
        };
        if let Err(e) = truepose_io::write_atomic(&path, text) {
            problems.push(format!("{}: cannot write the HDR log: {e}", path.display()));
        }
    }
    // Feedback optional: the targets finished without a measurement make the run "unrefined".
    // Static targets that used every round without converging are not done as asked.
    let outcome = match outcome {
        Outcome::Done if ctl.config().feedback && !ctl.config().feedback_required && unrefined > 0 => {
            Outcome::DoneUnrefined { unrefined }
        }
        Outcome::Done if ctl.config().mode == crate::Mode::Static && not_converged > 0 => {
            Outcome::DoneNotConverged { not_converged }
        }
        o => o,
    };
    let (rs, rj) = ctl.rejections();
    RunReport {
        outcome: outcome.record(),
        result: Some(outcome),
        branch: ctl.branch().map(|b| b.to_string()),
        rejections: Rejections::from_counts(&rs, &rj),
        started_ns: loop_started_ns,
        ended_ns,
        last_sample_ns: ctl.last_sample_ns(),
        tracker_clock: {
            let (offset_ns, drift_ppm, blocks) = ctl.tracker_clock(ended_ns);
            crate::report::TrackerClockReport {
                offset_ms: offset_ns * 1e-6,
                drift_ppm,
                blocks,
                sigma_ms: Some(ctl.tracker_clock_sigma_ns(ended_ns).0 * 1e-6).filter(|s| s.is_finite()),
                applied: ctl.tracker_clock_sigma_ns(ended_ns).1,
                at_ns: ended_ns,
                estimated: ctl.config().estimate_clock,
                refused_blocks: ctl.tracker_clock_estimator().refused_blocks(),
                restarts: ctl.tracker_clock_estimator().restarts(),
            }
        },
        problems,
        targets: std::mem::take(&mut t.targets),
        cycles,
        overruns,
        telemetry_dropped: dropped,
        compute: percentiles(t.stage(Stage::Compute)),
        deadline_to_command: percentiles(t.stage(Stage::DeadlineToCommand)),
        exposure_to_bus: percentiles(t.stage(Stage::ExposureToBus)),
        bus_to_input: percentiles(t.stage(Stage::BusToInput)),
        exposure_to_input: percentiles(t.stage(Stage::ExposureToInput)),
        tick: percentiles(&t.tick),
        inputs: percentiles(&t.inputs),
        send: percentiles(&t.send),
        inputs_before_deadline: percentiles(&t.early),
        prepare: percentiles(&t.prepare),
        work: percentiles(&t.work),
        period_jitter: percentiles(t.stage(Stage::PeriodJitter)),
        sample_age: percentiles(&t.age),
        exposure_to_command: percentiles(t.stage(Stage::ExposureToCommand)),
        state_to_command: percentiles(t.stage(Stage::StateToCommand)),
        link: link.stats(),
        loop_allocations: LoopAllocations {
            pool: allocations.0 - allocations_before.0,
            system: allocations.1 - allocations_before.1,
        },
        flags_seen,
    }
}
