//! The payloads: `#[repr(C)]`, self-contained, `Copy`, with stable type names so that separately
//! built binaries agree. Units in the field names (mm, rad, ns).

use iceoryx2::prelude::*;

/// One tracker measurement of the marker, in the tracker frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("truepose::TrackerSample")]
#[repr(C)]
pub struct TrackerSample {
    /// Sequence number, +1 per exposure (gaps are dropouts or overflow).
    pub seq: u64,
    /// Exposure time (CLOCK_MONOTONIC ns).
    pub exposure_ns: u64,
    /// Publish time (CLOCK_MONOTONIC ns).
    pub publish_ns: u64,
    /// Marker origin (mm).
    pub position_mm: [f64; 3],
    /// Marker orientation, unit quaternion `[w, x, y, z]`.
    pub quaternion: [f64; 4],
    /// 1 when the marker was tracked, 0 when occluded (position and orientation meaningless).
    pub valid: u32,
    /// Padding.
    pub reserved: u32,
}

/// A joint command to the robot.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("truepose::JointCommand")]
#[repr(C)]
pub struct JointCommand {
    /// Sequence number.
    pub seq: u64,
    /// Send time (CLOCK_MONOTONIC ns).
    pub sent_ns: u64,
    /// Joint targets (rad).
    pub q_rad: [f64; 6],
    /// [`JointCommand::STOP`] ends the stream (the robot holds its position).
    pub flags: u32,
    /// Padding.
    pub reserved: u32,
}

impl JointCommand {
    /// Flag: stop streaming, hold position.
    pub const STOP: u32 = 1;
}

/// The robot's joint state.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("truepose::JointState")]
#[repr(C)]
pub struct JointState {
    /// Sequence number.
    pub seq: u64,
    /// Sample time (CLOCK_MONOTONIC ns).
    pub stamp_ns: u64,
    /// Measured joint angles (rad).
    pub q_rad: [f64; 6],
    /// Measured joint velocities (rad/s).
    pub qd_rad_s: [f64; 6],
    /// Sequence number of the last command applied.
    pub command_seq: u64,
}

/// The virtual robot's true pose (simulation only: the tracker simulator observes it, tests check
/// against it; a real cell has no such service).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("truepose::GroundTruth")]
#[repr(C)]
pub struct GroundTruth {
    /// Sequence number.
    pub seq: u64,
    /// Time of this pose (CLOCK_MONOTONIC ns).
    pub stamp_ns: u64,
    /// True marker origin in the tracker frame (mm).
    pub marker_mm: [f64; 3],
    /// True marker orientation `[w, x, y, z]`.
    pub marker_quaternion: [f64; 4],
    /// True tool centre point in the tracker frame (mm).
    pub tool_mm: [f64; 3],
    /// True tool orientation `[w, x, y, z]`.
    pub tool_quaternion: [f64; 4],
    /// The virtual cell's tracker here, as its file states it: the systematic field's 3-D RMS
    /// (mm, deg) and one sample's 3-D noise at this marker pose (mm, deg) — what bounds the
    /// accuracy a tracker-fed controller can reach.
    pub tracker_floor: [f64; 4],
}

/// The controller's status, once per cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("truepose::ControllerStatus")]
#[repr(C)]
pub struct ControllerStatus {
    /// Sequence number (cycle count).
    pub seq: u64,
    /// Cycle time (CLOCK_MONOTONIC ns).
    pub stamp_ns: u64,
    /// Index of the current target in the program.
    pub target_index: u32,
    /// Correction round of the current target.
    pub round: u32,
    /// [`status`] bits.
    pub flags: u32,
    /// Targets received so far (a streamed program's flow control).
    pub program_len: u32,
    /// Current correction, translation (mm) and rotation vector (rad), tracker frame.
    pub correction: [f64; 6],
    /// Last measured tool position error (mm) and orientation error (deg) of the current target
    /// (static mode: the last round's tracker average; path mode: what the correction did not hold
    /// at the last sample); NaN before the first measurement of a target.
    pub error_mm_deg: [f64; 2],
    /// Tracker samples refused so far, by reason (`validate::SampleReject::index`: occluded,
    /// non-finite, out of range, not unit, future, out of order, stale, and 7: outlier).
    pub rejected_samples: [u32; 8],
    /// Joint states refused so far, by reason (`validate::StateReject::index`: non-finite, out of
    /// limits, too fast).
    pub rejected_states: [u32; 3],
    /// The controller's phase (`status::PHASE_*`).
    pub phase: u32,
}

/// One target of a program streamed to the controller (`truepose send-program` → `truepose run
/// --program-service`): a tool (or marker) pose in the tracker frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("truepose::Target")]
#[repr(C)]
pub struct Target {
    /// Position in the program, from 0; the controller faults on a gap.
    pub index: u64,
    /// Identifies the program: when the sender first heard the controller (CLOCK_MONOTONIC ns). A controller ignores
    /// programs sent before it started (the service's history) and faults on a second sender.
    pub program_id: u64,
    /// Position (mm).
    pub position_mm: [f64; 3],
    /// Orientation, unit quaternion `[w, x, y, z]`.
    pub quaternion: [f64; 4],
    /// [`Target::LAST`].
    pub flags: u32,
    /// Padding.
    pub reserved: u32,
}

impl Target {
    /// The program's last target.
    pub const LAST: u32 = 1;
}

/// Bits of [`ControllerStatus::flags`].
pub mod status {
    /// The tracker's samples are older than the limit: correction frozen.
    pub const TRACKER_STALE: u32 = 1 << 0;
    /// The tracker publisher is gone (dead or absent): correction frozen.
    pub const TRACKER_DEAD: u32 = 1 << 1;
    /// A sample jumped far beyond the noise and was rejected.
    pub const OUTLIER_REJECTED: u32 = 1 << 2;
    /// The correction reached its clamp.
    pub const CLAMPED: u32 = 1 << 3;
    /// IK failed: last command held, program stopped.
    pub const IK_FAULT: u32 = 1 << 4;
    /// The program finished.
    pub const DONE: u32 = 1 << 5;
    /// Stopped on a signal.
    pub const STOPPED: u32 = 1 << 6;
    /// The robot's state stream is gone.
    pub const ROBOT_DEAD: u32 = 1 << 7;
    /// A command failed the command guard and was not sent.
    pub const COMMAND_REFUSED: u32 = 1 << 8;
    /// A faulted program: the robot holds its last command.
    pub const FAULTED: u32 = 1 << 9;

    /// [`super::ControllerStatus::phase`]: waiting for the robot's state or the tracker's samples.
    pub const PHASE_STARTING: u32 = 0;
    /// Going to a static goal.
    pub const PHASE_MOVING: u32 = 1;
    /// Settled at a static goal, averaging tracker samples.
    pub const PHASE_MEASURING: u32 = 2;
    /// Path mode: following the path.
    pub const PHASE_TRACKING: u32 = 3;
    /// A streamed program waits for its next target.
    pub const PHASE_WAITING: u32 = 4;
    /// The program is done.
    pub const PHASE_DONE: u32 = 5;
    /// The program faulted.
    pub const PHASE_FAULTED: u32 = 6;
}
