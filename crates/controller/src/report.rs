//! What a run reports: how it ended and what it measured.

use crate::control::TargetReport;
use crate::events::{Fault, PushError};
use crate::link::{GuardError, LinkError, LinkStats};
use crate::telemetry::Percentiles;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// How a run ended (`Copy`: decided in the loop). [`Outcome::exit_code`] is `truepose run`'s
/// exit status.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Outcome {
    /// Every target done; with feedback, every one refined.
    Done,
    /// Every target done, but feedback was optional and some targets went unrefined.
    DoneUnrefined {
        /// Targets finished without a measurement.
        unrefined: usize,
    },
    /// Every target done, but some static targets used every correction round without reaching
    /// the tolerance (`converge_mm`, `converge_deg`): the robot is not where it was asked to be.
    DoneNotConverged {
        /// Targets finished outside the tolerance.
        not_converged: usize,
    },
    /// Stopped by a signal (SIGINT, SIGTERM).
    Stopped,
    /// Ran for the duration asked for (`run --duration-s`); the robot holds.
    DurationReached {
        /// The duration (ms).
        ms: u64,
    },
    /// The controller faulted (IK, settling, the tracker).
    Fault(Fault),
    /// A command failed the command guard and was not sent.
    CommandRefused {
        /// The target the command was for.
        target: usize,
        /// Why.
        reason: GuardError,
    },
    /// No valid joint state for the robot timeout.
    RobotLost {
        /// The timeout (ms).
        timeout_ms: u64,
    },
    /// The robot link failed.
    RobotLink(LinkError),
    /// A streamed program was inconsistent.
    TargetsStream(StreamError),
}

/// What was wrong with a streamed program.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum StreamError {
    /// A target of another program arrived (a second sender?).
    #[error("target {0} belongs to another program (a second sender?)")]
    Foreign(u64),
    /// Targets were lost in between.
    #[error("target {got} arrived after {after}: targets were lost")]
    Lost {
        /// The target that arrived.
        got: u64,
        /// The last one before it.
        after: u64,
    },
    /// A target is not a pose (non-finite, or not a unit quaternion).
    #[error("target {0}: not a pose (position or quaternion invalid)")]
    NotAPose(u64),
    /// The program buffer refused it.
    #[error("target {target}: {error}")]
    Push {
        /// The target.
        target: u64,
        /// Why.
        error: PushError,
    },
    /// The targets service failed.
    #[error("targets stream: {0}")]
    Bus(truepose_bus::IoError),
}

impl Outcome {
    /// A stable snake_case name.
    pub fn name(&self) -> &'static str {
        match self {
            Outcome::Done => "done",
            Outcome::DoneUnrefined { .. } => "done_unrefined",
            Outcome::DoneNotConverged { .. } => "done_not_converged",
            Outcome::Stopped => "stopped",
            Outcome::DurationReached { .. } => "duration_reached",
            Outcome::Fault(Fault::Ik { .. }) => "ik_failed",
            Outcome::Fault(Fault::NotSettling { .. }) => "not_settling",
            Outcome::Fault(Fault::TrackerAbsent { .. }) => "tracker_absent",
            Outcome::Fault(Fault::TrackerLost { .. }) => "tracker_lost",
            Outcome::Fault(Fault::MeasureTimeout { .. }) => "measure_timeout",
            Outcome::CommandRefused { .. } => "command_refused",
            Outcome::RobotLost { .. } => "robot_lost",
            Outcome::RobotLink(_) => "robot_link",
            Outcome::TargetsStream(_) => "targets_stream",
        }
    }

    /// `truepose run`'s exit status: 0 done (every target refined, or feedback off) or ran for
    /// the duration asked for, 1 a fault of
    /// any kind (the robot holds), 3 done but some targets unrefined (only with feedback
    /// optional), 4 done but some static targets not converged within the rounds, 130 stopped by
    /// a signal.
    pub fn exit_code(&self) -> u8 {
        match self {
            Outcome::Done | Outcome::DurationReached { .. } => 0,
            Outcome::DoneUnrefined { .. } => 3,
            Outcome::DoneNotConverged { .. } => 4,
            Outcome::Stopped => 130,
            _ => 1,
        }
    }

    /// The target it happened at, where there is one.
    pub fn target(&self) -> Option<usize> {
        match self {
            Outcome::Fault(f) => f.target(),
            Outcome::CommandRefused { target, .. } => Some(*target),
            _ => None,
        }
    }

    /// The record written to the report.
    pub fn record(&self) -> OutcomeRecord {
        OutcomeRecord {
            kind: self.name().to_owned(),
            message: self.to_string(),
            target: self.target(),
            exit_code: self.exit_code(),
        }
    }
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Outcome::Done => write!(f, "done"),
            Outcome::DoneUnrefined { unrefined } => {
                write!(f, "done, {unrefined} targets unrefined (feedback was optional and the tracker was lost)")
            }
            Outcome::DoneNotConverged { not_converged } => write!(
                f,
                "done, {not_converged} targets not converged within the rounds (outside the tolerance at the end)"
            ),
            Outcome::Stopped => write!(f, "stopped"),
            Outcome::DurationReached { ms } => write!(f, "ran for the {:.1} s asked for", *ms as f64 / 1e3),
            Outcome::Fault(x) => write!(f, "fault: {x}"),
            Outcome::CommandRefused { target, reason } => {
                write!(f, "fault: {reason} (at target {target}); not sent, the robot holds")
            }
            Outcome::RobotLost { timeout_ms } => write!(f, "robot link: no joint state for {timeout_ms} ms"),
            Outcome::RobotLink(e) => write!(f, "{e}"),
            Outcome::TargetsStream(e) => write!(f, "fault: targets stream: {e}"),
        }
    }
}

/// [`Outcome`] as the report writes it: a stable name, the message, the target, the exit status.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct OutcomeRecord {
    /// `done`, `done_unrefined`, `done_not_converged`, `stopped`, `duration_reached`, `ik_failed`, `not_settling`, `tracker_absent`,
    /// `tracker_lost`, `measure_timeout`, `command_refused`, `robot_lost`, `robot_link`,
    /// `targets_stream`.
    pub kind: String,
    /// In words.
    pub message: String,
    /// The target it happened at, where there is one.
    pub target: Option<usize>,
    /// `truepose run`'s exit status for it.
    pub exit_code: u8,
}

/// Inputs refused, by payload and reason (stable snake_case names).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rejections {
    /// Tracker samples: `occluded`, `non_finite`, `out_of_range`, `not_unit`, `future`,
    /// `out_of_order`, `stale`, `outlier`.
    pub tracker_sample: BTreeMap<String, u64>,
    /// Joint states: `non_finite`, `out_of_limits`, `too_fast`.
    pub joint_state: BTreeMap<String, u64>,
}

impl Rejections {
    /// From the controller's counters.
    pub fn from_counts(samples: &[u64; crate::control::REJECT_SLOTS], states: &[u64; 3]) -> Self {
        use truepose_bus::validate::{SampleReject, StateReject};
        let mut r = Rejections::default();
        for reason in SampleReject::ALL {
            r.tracker_sample.insert(reason.name().to_owned(), samples[reason.index()]);
        }
        r.tracker_sample.insert("outlier".to_owned(), samples[crate::control::OUTLIER_SLOT]);
        for (i, name) in StateReject::NAMES.iter().enumerate() {
            r.joint_state.insert((*name).to_owned(), states[i]);
        }
        r
    }

    /// All refusals.
    pub fn total(&self) -> u64 {
        self.tracker_sample.values().chain(self.joint_state.values()).sum()
    }
}

/// The tracker clock's offset from the robot's as the controller estimated it from the motion.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackerClockReport {
    /// Offset at `at_ns` (ms; positive: the tracker's clock is ahead).
    pub offset_ms: f64,
    /// Drift (ppm; positive: the tracker's clock runs fast).
    pub drift_ppm: f64,
    /// Blocks of motion the estimate rests on (0: none; the clocks were taken to agree).
    pub blocks: usize,
    /// 1σ of the offset (ms; null before any block).
    pub sigma_ms: Option<f64>,
    /// Whether the estimate was precise enough (1σ ≤ 0.25 ms) to be used; until then the clocks
    /// were taken to agree.
    #[serde(default)]
    pub applied: bool,
    /// When (CLOCK_MONOTONIC ns, the robot's time).
    pub at_ns: u64,
    /// Whether it was estimated (`run --no-clock-estimate`: false).
    pub estimated: bool,
    /// Blocks of motion refused as far from the estimate in use.
    #[serde(default)]
    pub refused_blocks: usize,
    /// Times the estimate was dropped and learnt again (blocks refused in a row, or an arrival
    /// proving it wrong: a tracker whose clock jumped).
    #[serde(default)]
    pub restarts: usize,
}

/// How a run ended and what it measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunReport {
    /// How it ended ([`Outcome::record`]).
    pub outcome: OutcomeRecord,
    /// How it ended, for callers in the same process (not in the file).
    #[serde(skip)]
    pub result: Option<Outcome>,
    /// The IK branch used (`shoulder,elbow,wrist`), given or chosen for the first target.
    pub branch: Option<String>,
    /// Inputs refused by the validators, by reason.
    pub rejections: Rejections,
    /// When the loop started (CLOCK_MONOTONIC ns).
    #[serde(default)]
    pub started_ns: u64,
    /// When the loop ended (CLOCK_MONOTONIC ns): a fault's time.
    pub ended_ns: u64,
    /// When the last valid tracker sample arrived (CLOCK_MONOTONIC ns; 0: none).
    pub last_sample_ns: u64,
    /// The tracker clock against the robot's, estimated online, at the end of the run.
    #[serde(default)]
    pub tracker_clock: TrackerClockReport,
    /// What the run could not do besides its program (the HDR log not written, the tracker
    /// watcher failed): a run with any is not a success.
    pub problems: Vec<String>,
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
    /// The cycle's intended start (its deadline; the robot state when the robot paces the loop)
    /// to the command sent, corrected for coordinated omission.
    #[serde(default)]
    pub deadline_to_command: Percentiles,
    /// Tracker exposure → sample published on the bus, per sample.
    #[serde(default)]
    pub exposure_to_bus: Percentiles,
    /// Sample published → taken by the controller, per sample.
    #[serde(default)]
    pub bus_to_input: Percentiles,
    /// Tracker exposure → taken by the controller, per sample.
    #[serde(default)]
    pub exposure_to_input: Percentiles,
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
