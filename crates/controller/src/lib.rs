//! The online compensation controller.
//!
//! [`Controller`] is the loop's logic, free of I/O: feed it joint states and tracker samples,
//! call [`Controller::tick`] once per cycle, send the command it returns, then call
//! [`Controller::prepare`]. The tick limits the joint step towards the goal and decides; a new
//! goal (the current target with the current correction applied, or the path's reference) is
//! solved by calibrated IK (warm-started) in `prepare`, after the command is out, so the IK never
//! delays a command and the next tick steps towards it. In *static* mode the controller runs
//! correction rounds per target: wait until the robot has settled,
//! average tracker samples matched to the robot state at their exposure time, compute the tool
//! error, update the correction with a bounded gain, repeat until the error is within tolerance.
//! [`run`] drives it over a [`RobotLink`] and the tracker service at a fixed rate.
//!
//! Safety: every input is validated where it enters (`truepose_bus::validate`: tracker samples,
//! joint states, streamed targets; a NaN fails every gate) and every refusal is counted by
//! reason; every command passes the command guard ([`link::Guarded`]: finite, within the joint
//! limits, a step the speed limit allows, based on a fresh robot state) just before it leaves,
//! and one that fails is never sent. With feedback the robot does not move before the tracker
//! has delivered; a tracker lost mid-program, a target whose samples are all refused, an IK
//! failure or a refused command fault the program and the robot holds its last command
//! ([`Outcome`], with documented exit statuses). The correction is clamped; a sample far beyond
//! the noise is rejected as an outlier.
//!
//! # Real-time
//! [`Controller::tick`], [`Controller::prepare`] and the `on_*` feeds allocate nothing (counted in
//! `tests/alloc.rs`), take no locks and do bounded work; telemetry leaves the loop through a
//! bounded channel. [`run`] spends the spin before a deadline taking the inputs as they arrive
//! and warming the command's path, so the cycle after the deadline is the tick and the send.

#![cfg_attr(test, allow(clippy::expect_used, clippy::unwrap_used))]

pub mod config;
pub mod control;
pub mod events;
pub mod link;
pub mod report;
pub mod rt_alloc;
pub mod rt_thread;
pub mod runner;
pub mod stages;
pub mod telemetry;

pub use config::{Config, Mode};
pub use control::Controller;
pub use events::{Event, Fault, PushError, TargetReport, Tick};
pub use link::{
    CommandGuard, ConnectError, GuardError, Guarded, IceoryxLink, LinkError, LinkStats, RobotLink, RtdeLink, UrAddress,
};
pub use report::{LoopAllocations, Outcome, OutcomeRecord, Rejections, RunReport, StreamError, TrackerClockReport};
pub use rt_alloc::RtPool;
pub use rt_thread::{harden, pin_to_cpu};
pub use runner::{Inject, InjectKind, Ports, RunOptions, run};
pub use stages::{IntervalLog, Stage, read_interval_log};
pub use telemetry::{Percentiles, percentiles};
