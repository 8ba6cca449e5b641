//! The fixed-rate loop: waits for each deadline (taking inputs as they arrive in the spin before
//! it), ticks the [`Controller`], sends its command over the [`RobotLink`], publishes the status,
//! solves the next goal after the send, and hands telemetry to [`crate::telemetry`]. Thread set-up
//! and the wait itself are in [`crate::rt_thread`].

use crate::control::{Controller, Event, Fault};
use crate::link::RobotLink;
use crate::report::{LoopAllocations, RunReport};
use crate::rt_thread::{self, Wait};
use crate::telemetry::{Record, Telemetry, consume, percentiles, write_interval_log};
use crossbeam::channel::{TrySendError, bounded};
use nalgebra::SVector;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use truepose_bus::{Bus, ControllerStatus, Publisher, Service, Subscriber, Target, TrackerSample, now_ns, status};
use truepose_model::Pose;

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

impl Default for RunOptions<'_> {
    fn default() -> Self {
        Self {
            rate_hz: crate::config::DEFAULT_RATE_HZ,
            spin_us: 0,
            busy: false,
            hdr_log: None,
            progress: false,
            rt_cpu: None,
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
    let Ports { link, bus, tracker, targets, status: status_out, stop } = ports;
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
