//! OptiTrack NatNet (Motive's streaming protocol) over UDP, versions 3.x and 4.x: what truepose
//! needs to read a rigid body (the marker) from a real tracker, and to serve one from the
//! simulator (`truepose tracker-sim --natnet`) so the whole chain runs on loopback.
//!
//! Units on the wire: metres, quaternion x, y, z, w, little-endian. Parsers return a typed error
//! on any malformed packet and never panic (fuzz-tested).

pub mod codec;
pub mod net;

pub use codec::{DecodeError, Frame, Message, RigidBody, ServerInfo};
pub use net::{Client, ClientError, Server, Transport};
