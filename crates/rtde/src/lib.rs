//! Universal Robots RTDE, protocol version 2 (TCP 30004), plus the dashboard server (29999) and
//! the script ports (30001–30003): what truepose needs to command a real UR arm and to *be* one on
//! loopback (`truepose virtual-robot --ur`).
//!
//! - [`codec`]: packages, both directions, big-endian; a framer for TCP streams; recipes.
//! - [`types`]: field types and values; the field catalogue (names and types from UR's RTDE guide).
//! - [`client`]: the client handshake (`V` → `v` → `O` → `I` … → `S`), data packages, text
//!   messages interleaved anywhere, timeouts, typed refusals (`NOT_FOUND`, `IN_USE`, version).
//! - [`server`]: the controller side of the protocol over a shared field table, for a simulator.
//! - [`dashboard`]: dashboard client and the replies a controller gives.
//!
//! Every parser returns a typed error on malformed bytes and never panics (fuzz-tested).

pub mod client;
pub mod codec;
pub mod dashboard;
pub mod messages;
pub mod primary;
pub mod recipe;
pub mod server;
pub mod types;

pub use client::{Client, ClientError};
pub use codec::{DecodeError, Framer, Recipe, Reply, Request};
pub use types::{Type, Value};

/// The RTDE port.
pub const RTDE_PORT: u16 = 30004;
/// The dashboard port.
pub const DASHBOARD_PORT: u16 = 29999;
/// Primary, secondary and real-time script ports.
pub const SCRIPT_PORTS: [u16; 3] = [30001, 30002, 30003];
