//! The online compensation controller.
//!
//! [`Controller`] is the loop's logic, free of I/O: feed it joint states and tracker samples,
//! call [`Controller::tick`] once per cycle, send the command it returns. It solves calibrated IK
//! for the current target with the current correction applied (warm-started), limits the joint
//! step, and in *static* mode runs correction rounds per target: wait until the robot has settled,
//! average tracker samples matched to the robot state at their exposure time, compute the tool
//! error, update the correction with a bounded gain, repeat until the error is within tolerance.
//! [`run`] drives it over a [`RobotLink`] and the tracker service at a fixed rate.
//!
//! Safety: the correction is clamped; stale samples or a dead tracker freeze it (the robot goes
//! on with the calibrated model alone and a status flag says why); a sample far beyond the noise
//! is rejected; an IK failure holds the last command and stops the program with a fault.
//!
//! # Real-time
//! [`Controller::tick`] and the `on_*` feeds allocate nothing (counted in `tests/alloc.rs`), take
//! no locks and do bounded work; telemetry leaves the loop through a bounded channel.

#![cfg_attr(test, allow(clippy::expect_used, clippy::unwrap_used))]

pub mod control;
pub mod rtde_link;
pub mod runner;

pub use control::{Config, Controller, Event, Fault, Mode, PushError, TargetReport, Tick};
pub use rtde_link::{RtdeLink, UrAddress};
pub use runner::{LinkError, LinkStats, RobotLink, RunOptions, RunReport, harden, run};
