//! Robot links: what the loop needs of a robot ([`RobotLink`]) and one file per transport.
//!
//! A new link is one new file here implementing [`RobotLink`], plus one line where `truepose run`
//! chooses the link (`crates/cli/src/cmd/run.rs`, `open_link`).
//!
//! # Real-time
//! [`RobotLink::poll`], [`RobotLink::send`] and [`RobotLink::warm`] are called from the loop: they
//! must not block or allocate.

pub mod iceoryx;
pub mod rtde;

pub use iceoryx::IceoryxLink;
pub use rtde::{RtdeLink, UrAddress};

use nalgebra::SVector;
use serde::{Deserialize, Serialize};
use truepose_bus::BusError;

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
