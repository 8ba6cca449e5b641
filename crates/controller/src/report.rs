//! What a run reports: how it ended and what it measured.

use crate::control::TargetReport;
use crate::link::LinkStats;
use crate::telemetry::Percentiles;
use serde::{Deserialize, Serialize};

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
