//! NatNet messages: a 4-byte header (`u16` message id, `u16` payload size), then the payload;
//! every field little-endian, packed. Frames ([`Frame`]) are decoded for NatNet 3.x and 4.x:
//! every data block is walked (3.x has no block sizes) or skipped by its size (4.1+), and rigid
//! bodies are kept. Encoding writes rigid bodies and empty other blocks.

/// Message ids.
pub mod id {
    /// NAT_CONNECT.
    pub const CONNECT: u16 = 0;
    /// NAT_SERVERINFO.
    pub const SERVER_INFO: u16 = 1;
    /// NAT_REQUEST.
    pub const REQUEST: u16 = 2;
    /// NAT_RESPONSE.
    pub const RESPONSE: u16 = 3;
    /// NAT_REQUEST_MODELDEF.
    pub const REQUEST_MODELDEF: u16 = 4;
    /// NAT_MODELDEF.
    pub const MODELDEF: u16 = 5;
    /// NAT_FRAMEOFDATA.
    pub const FRAME_OF_DATA: u16 = 7;
    /// NAT_MESSAGESTRING.
    pub const MESSAGE_STRING: u16 = 8;
    /// NAT_DISCONNECT.
    pub const DISCONNECT: u16 = 9;
    /// NAT_KEEPALIVE.
    pub const KEEPALIVE: u16 = 10;
    /// NAT_UNRECOGNIZED_REQUEST.
    pub const UNRECOGNIZED: u16 = 100;
}

/// Why bytes are not a valid NatNet message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The packet ends inside a field.
    #[error("NatNet: truncated at byte {at} reading {what}")]
    Truncated {
        /// Offset in the payload.
        at: usize,
        /// The field.
        what: &'static str,
    },
    /// The header's payload size disagrees with the packet.
    #[error("NatNet: header says {said} payload bytes, the packet has {has}")]
    BadSize {
        /// Size in the header.
        said: usize,
        /// Bytes present.
        has: usize,
    },
    /// A count or size that cannot be right.
    #[error("NatNet: implausible {what} {value}")]
    Implausible {
        /// The field.
        what: &'static str,
        /// Its value.
        value: i64,
    },
    /// A NatNet version this decoder does not handle.
    #[error("NatNet: stream version {0}.{1} is not supported (3.x and 4.x are)")]
    Version(u8, u8),
}

/// A little-endian reader over a payload.
struct Rd<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Rd<'a> {
    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], DecodeError> {
        let s = self.b.get(self.at..self.at.checked_add(n).ok_or(DecodeError::Truncated { at: self.at, what })?);
        let s = s.ok_or(DecodeError::Truncated { at: self.at, what })?;
        self.at += n;
        Ok(s)
    }
    fn arr<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], DecodeError> {
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }
    fn i16(&mut self, w: &'static str) -> Result<i16, DecodeError> {
        Ok(i16::from_le_bytes(self.arr(w)?))
    }
    fn u16(&mut self, w: &'static str) -> Result<u16, DecodeError> {
        Ok(u16::from_le_bytes(self.arr(w)?))
    }
    fn i32(&mut self, w: &'static str) -> Result<i32, DecodeError> {
        Ok(i32::from_le_bytes(self.arr(w)?))
    }
    fn u32(&mut self, w: &'static str) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.arr(w)?))
    }
    fn u64(&mut self, w: &'static str) -> Result<u64, DecodeError> {
        Ok(u64::from_le_bytes(self.arr(w)?))
    }
    fn f32(&mut self, w: &'static str) -> Result<f32, DecodeError> {
        Ok(f32::from_le_bytes(self.arr(w)?))
    }
    fn f64(&mut self, w: &'static str) -> Result<f64, DecodeError> {
        Ok(f64::from_le_bytes(self.arr(w)?))
    }
    /// A count: non-negative and small enough that `count × min_item` bytes could follow.
    fn count(&mut self, what: &'static str, min_item: usize) -> Result<usize, DecodeError> {
        let n = self.i32(what)?;
        let left = self.b.len() - self.at;
        if n < 0 || (n as usize).saturating_mul(min_item.max(1)) > left {
            return Err(DecodeError::Implausible { what, value: i64::from(n) });
        }
        Ok(n as usize)
    }
    fn cstring(&mut self, what: &'static str) -> Result<String, DecodeError> {
        let rest = &self.b[self.at..];
        let end = rest.iter().position(|&c| c == 0).ok_or(DecodeError::Truncated { at: self.at, what })?;
        let s = String::from_utf8_lossy(&rest[..end]).into_owned();
        self.at += end + 1;
        Ok(s)
    }
}

/// One rigid body of a frame (NatNet units: metres; quaternion x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBody {
    /// Streaming id.
    pub id: i32,
    /// Position (m).
    pub position_m: [f32; 3],
    /// Orientation `[x, y, z, w]`.
    pub quaternion_xyzw: [f32; 4],
    /// Mean marker error (m).
    pub mean_error_m: f32,
    /// Params; bit 0 = tracking valid.
    pub params: i16,
}

impl RigidBody {
    /// Tracking valid (params bit 0).
    pub fn tracking_valid(&self) -> bool {
        self.params & 1 != 0
    }
}

/// A frame of data: its rigid bodies and timing.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    /// Frame number.
    pub frame_number: i32,
    /// Rigid bodies (skeleton bones and assets are not included).
    pub rigid_bodies: Vec<RigidBody>,
    /// SMPTE timecode and sub-frame.
    pub timecode: (u32, u32),
    /// Software timestamp (s).
    pub timestamp_s: f64,
    /// Camera mid-exposure, in ticks of the server's high-resolution clock.
    pub mid_exposure_ticks: u64,
    /// Camera data received (ticks).
    pub data_received_ticks: u64,
    /// Transmit time (ticks).
    pub transmit_ticks: u64,
    /// PTP precision timestamp (seconds, fraction), 4.1+; zero when unavailable.
    pub precision: (u32, u32),
    /// Frame params (bit 0 recording, bit 1 tracked models changed).
    pub params: i16,
}

/// The server's description (NAT_SERVERINFO).
#[derive(Debug, Clone, PartialEq)]
pub struct ServerInfo {
    /// Application name (at most 255 bytes).
    pub app_name: String,
    /// Application version.
    pub app_version: [u8; 4],
    /// NatNet stream version: major, minor, build, revision.
    pub natnet_version: [u8; 4],
    /// Ticks per second of the clock of the frame timestamps.
    pub clock_frequency: u64,
    /// Data port.
    pub data_port: u16,
    /// Frames go to a multicast group.
    pub multicast: bool,
    /// The group.
    pub multicast_group: [u8; 4],
}

/// A NatNet message.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// NAT_CONNECT (payload kept raw: clients send different things).
    Connect(Vec<u8>),
    /// NAT_SERVERINFO.
    ServerInfo(ServerInfo),
    /// NAT_KEEPALIVE.
    KeepAlive,
    /// NAT_FRAMEOFDATA (needs the stream version to decode: see [`decode_frame`]).
    Frame(Vec<u8>),
    /// NAT_REQUEST: a command string.
    Request(String),
    /// NAT_RESPONSE: raw.
    Response(Vec<u8>),
    /// Any other message id, raw.
    Other(u16, Vec<u8>),
}

fn header(id: u16, payload: &[u8], out: &mut Vec<u8>) {
    out.extend_from_slice(&id.to_le_bytes());
    out.extend_from_slice(&(payload.len().min(u16::MAX as usize) as u16).to_le_bytes());
    out.extend_from_slice(&payload[..payload.len().min(u16::MAX as usize)]);
}

impl Message {
    /// The message's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        match self {
            Message::Connect(p) => header(id::CONNECT, p, &mut out),
            Message::ServerInfo(s) => {
                let mut p = vec![0u8; 256];
                let n = s.app_name.len().min(255);
                p[..n].copy_from_slice(&s.app_name.as_bytes()[..n]);
                p.extend_from_slice(&s.app_version);
                p.extend_from_slice(&s.natnet_version);
                p.extend_from_slice(&s.clock_frequency.to_le_bytes());
                p.extend_from_slice(&s.data_port.to_le_bytes());
                p.push(u8::from(s.multicast));
                p.extend_from_slice(&s.multicast_group);
                header(id::SERVER_INFO, &p, &mut out);
            }
            Message::KeepAlive => header(id::KEEPALIVE, &[], &mut out),
            Message::Frame(p) => header(id::FRAME_OF_DATA, p, &mut out),
            Message::Request(s) => {
                let mut p = s.as_bytes().to_vec();
                p.push(0);
                header(id::REQUEST, &p, &mut out);
            }
            Message::Response(p) => header(id::RESPONSE, p, &mut out),
            Message::Other(i, p) => header(*i, p, &mut out),
        }
        out
    }
}

/// Decodes one UDP packet.
pub fn decode(packet: &[u8]) -> Result<Message, DecodeError> {
    let mut r = Rd { b: packet, at: 0 };
    let mid = r.u16("message id")?;
    let size = r.u16("payload size")? as usize;
    let p = &packet[4..];
    if p.len() < size {
        return Err(DecodeError::BadSize { said: size, has: p.len() });
    }
    let p = &p[..size];
    Ok(match mid {
        id::CONNECT => Message::Connect(p.to_vec()),
        id::SERVER_INFO => {
            let mut r = Rd { b: p, at: 0 };
            let name = r.take(256, "application name")?;
            let end = name.iter().position(|&c| c == 0).unwrap_or(256);
            let app_name = String::from_utf8_lossy(&name[..end]).into_owned();
            let app_version = r.arr("application version")?;
            let natnet_version = r.arr("NatNet version")?;
            // Pre-3.0 servers stop here.
            let (clock_frequency, data_port, multicast, multicast_group) = if r.at < p.len() {
                (r.u64("clock frequency")?, r.u16("data port")?, r.arr::<1>("multicast")?[0] != 0, r.arr("group")?)
            } else {
                (0, 1511, false, [0; 4])
            };
            Message::ServerInfo(ServerInfo {
                app_name,
                app_version,
                natnet_version,
                clock_frequency,
                data_port,
                multicast,
                multicast_group,
            })
        }
        id::KEEPALIVE => Message::KeepAlive,
        id::FRAME_OF_DATA => Message::Frame(p.to_vec()),
        id::REQUEST => {
            let end = p.iter().position(|&c| c == 0).unwrap_or(p.len());
            Message::Request(String::from_utf8_lossy(&p[..end]).into_owned())
        }
        id::RESPONSE => Message::Response(p.to_vec()),
        other => Message::Other(other, p.to_vec()),
    })
}

fn rigid_body(r: &mut Rd<'_>) -> Result<RigidBody, DecodeError> {
    Ok(RigidBody {
        id: r.i32("rigid body id")?,
        position_m: [r.f32("x")?, r.f32("y")?, r.f32("z")?],
        quaternion_xyzw: [r.f32("qx")?, r.f32("qy")?, r.f32("qz")?, r.f32("qw")?],
        mean_error_m: r.f32("mean error")?,
        params: r.i16("rigid body params")?,
    })
}

const RB_SIZE: usize = 38;

/// Decodes a frame payload of a NatNet `major.minor` stream.
pub fn decode_frame(payload: &[u8], major: u8, minor: u8) -> Result<Frame, DecodeError> {
    if !(major == 3 || major == 4) {
        return Err(DecodeError::Version(major, minor));
    }
    let sized = major >= 4 && (major > 4 || minor >= 1);
    let mut r = Rd { b: payload, at: 0 };
    let mut f = Frame { frame_number: r.i32("frame number")?, ..Frame::default() };
    let size_of = |r: &mut Rd<'_>, what| -> Result<Option<usize>, DecodeError> {
        if sized {
            let n = r.i32(what)?;
            if n < 0 || n as usize > r.b.len() - r.at {
                return Err(DecodeError::Implausible { what, value: i64::from(n) });
            }
            Ok(Some(n as usize))
        } else {
            Ok(None)
        }
    };
    // Marker sets.
    let n = r.count("marker set count", 5)?;
    match size_of(&mut r, "marker set bytes")? {
        Some(b) => {
            r.take(b, "marker sets")?;
        }
        None => {
            for _ in 0..n {
                r.cstring("marker set name")?;
                let m = r.count("marker count", 12)?;
                r.take(12 * m, "markers")?;
            }
        }
    }
    // Legacy unlabeled markers.
    let n = r.count("unlabeled marker count", 12)?;
    match size_of(&mut r, "unlabeled marker bytes")? {
        Some(b) => r.take(b, "unlabeled markers").map(|_| ())?,
        None => r.take(12 * n, "unlabeled markers").map(|_| ())?,
    }
    // Rigid bodies (always parsed).
    let n = r.count("rigid body count", RB_SIZE)?;
    let _ = size_of(&mut r, "rigid body bytes")?;
    for _ in 0..n {
        f.rigid_bodies.push(rigid_body(&mut r)?);
    }
    // Skeletons.
    let n = r.count("skeleton count", 8)?;
    match size_of(&mut r, "skeleton bytes")? {
        Some(b) => r.take(b, "skeletons").map(|_| ())?,
        None => {
            for _ in 0..n {
                r.i32("skeleton id")?;
                let m = r.count("skeleton rigid body count", RB_SIZE)?;
                r.take(RB_SIZE * m, "skeleton rigid bodies")?;
            }
        }
    }
    // Assets (4.1+).
    if sized {
        let _ = r.count("asset count", 0)?;
        let b = size_of(&mut r, "asset bytes")?.unwrap_or(0);
        r.take(b, "assets")?;
    }
    // Labeled markers: id, xyz, size, params (2.6+), residual (3.0+) = 26 bytes.
    let n = r.count("labeled marker count", 26)?;
    match size_of(&mut r, "labeled marker bytes")? {
        Some(b) => r.take(b, "labeled markers").map(|_| ())?,
        None => r.take(26 * n, "labeled markers").map(|_| ())?,
    }
    // Force plates, then devices: id, channels × (frames × f32).
    for what in ["force plate", "device"] {
        let n = r.count(if what == "device" { "device count" } else { "force plate count" }, 8)?;
        match size_of(&mut r, "plate or device bytes")? {
            Some(b) => r.take(b, "plates or devices").map(|_| ())?,
            None => {
                for _ in 0..n {
                    r.i32("plate or device id")?;
                    let ch = r.count("channel count", 4)?;
                    for _ in 0..ch {
                        let fr = r.count("channel frame count", 4)?;
                        r.take(4 * fr, "channel data")?;
                    }
                }
            }
        }
    }
    f.timecode = (r.u32("timecode")?, r.u32("timecode sub")?);
    f.timestamp_s = r.f64("timestamp")?;
    f.mid_exposure_ticks = r.u64("mid-exposure")?;
    f.data_received_ticks = r.u64("data received")?;
    f.transmit_ticks = r.u64("transmit")?;
    if sized {
        f.precision = (r.u32("precision seconds")?, r.u32("precision fraction")?);
    }
    f.params = r.i16("frame params")?;
    Ok(f)
}

/// Encodes a frame payload for a NatNet `major.minor` stream (3.x or 4.x).
pub fn encode_frame(f: &Frame, major: u8, minor: u8) -> Vec<u8> {
    let sized = major >= 4 && (major > 4 || minor >= 1);
    let mut p = Vec::with_capacity(128 + RB_SIZE * f.rigid_bodies.len());
    let i32_ = |p: &mut Vec<u8>, v: i32| p.extend_from_slice(&v.to_le_bytes());
    i32_(&mut p, f.frame_number);
    let empty = |p: &mut Vec<u8>| {
        i32_(p, 0);
        if sized {
            i32_(p, 0);
        }
    };
    empty(&mut p); // marker sets
    empty(&mut p); // unlabeled markers
    i32_(&mut p, f.rigid_bodies.len() as i32);
    if sized {
        i32_(&mut p, (RB_SIZE * f.rigid_bodies.len()) as i32);
    }
    for b in &f.rigid_bodies {
        i32_(&mut p, b.id);
        for v in b.position_m.iter().chain(&b.quaternion_xyzw).chain(std::iter::once(&b.mean_error_m)) {
            p.extend_from_slice(&v.to_le_bytes());
        }
        p.extend_from_slice(&b.params.to_le_bytes());
    }
    empty(&mut p); // skeletons
    if sized {
        empty(&mut p); // assets
    }
    empty(&mut p); // labeled markers
    empty(&mut p); // force plates
    empty(&mut p); // devices
    p.extend_from_slice(&f.timecode.0.to_le_bytes());
    p.extend_from_slice(&f.timecode.1.to_le_bytes());
    p.extend_from_slice(&f.timestamp_s.to_le_bytes());
    p.extend_from_slice(&f.mid_exposure_ticks.to_le_bytes());
    p.extend_from_slice(&f.data_received_ticks.to_le_bytes());
    p.extend_from_slice(&f.transmit_ticks.to_le_bytes());
    if sized {
        p.extend_from_slice(&f.precision.0.to_le_bytes());
        p.extend_from_slice(&f.precision.1.to_le_bytes());
    }
    p.extend_from_slice(&f.params.to_le_bytes());
    i32_(&mut p, 0); // end-of-data tag
    p
}
