//! The UR primary interface (port 30001): the controller's robot-state packets, of which
//! truepose reads the kinematics (sub-package `KINEMATICS_INFO`: the calibrated DH rows and
//! their checksums). RTDE does not carry them.
//!
//! Framing (big-endian; URCL `primary_parser.h`, `kinematics_info.cpp`): a packet is `int32
//! length` (the whole packet) and `uint8 type` (`ROBOT_STATE` = 16); a robot-state packet is a
//! run of sub-packages, each `uint32 length` (header included), `uint8 subtype`, payload.
//! `KINEMATICS_INFO` (5) has 220 payload bytes: `uint32 checksum[6]`, `f64 dh_theta[6]`,
//! `dh_a[6]`, `dh_d[6]`, `dh_alpha[6]`, `uint32 calibration_status`. Unknown packets and
//! sub-packages are skipped by their length.

use std::io::Read;
use std::net::{TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

/// Packet type of a robot-state message.
pub const ROBOT_STATE: u8 = 16;
/// Packet type of a robot message (version, text, …).
pub const ROBOT_MESSAGE: u8 = 20;
/// Sub-package type of the kinematics.
pub const KINEMATICS_INFO: u8 = 5;
/// Payload bytes of `KINEMATICS_INFO`.
pub const KINEMATICS_INFO_LEN: usize = 220;
/// The largest packet accepted (a real controller's are a few kB).
pub const MAX_PACKET: usize = 1 << 16;

/// The controller's kinematics (SI units, as it sends them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicsInfo {
    /// Per-joint checksums.
    pub checksum: [u32; 6],
    /// θ (rad).
    pub dh_theta: [f64; 6],
    /// a (m).
    pub dh_a: [f64; 6],
    /// d (m).
    pub dh_d: [f64; 6],
    /// α (rad).
    pub dh_alpha: [f64; 6],
    /// Calibration status.
    pub calibration_status: u32,
}

/// Why the kinematics could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PrimaryError {
    /// No connection.
    #[error("{addr}: cannot connect to the primary interface: {source}")]
    Connect {
        /// Address.
        addr: String,
        /// OS error.
        #[source]
        source: std::io::Error,
    },
    /// The stream ended or failed.
    #[error("{addr}: the primary interface stopped: {source}")]
    Io {
        /// Address.
        addr: String,
        /// OS error.
        #[source]
        source: std::io::Error,
    },
    /// A packet that does not decode.
    #[error("{addr}: bad primary-interface packet: {message}")]
    Malformed {
        /// Address.
        addr: String,
        /// What is wrong.
        message: String,
    },
    /// No kinematics within the time.
    #[error("{addr}: no kinematics information within {seconds} s (a controller before software 3.6 does not send it)")]
    Timeout {
        /// Address.
        addr: String,
        /// Seconds waited.
        seconds: f64,
    },
}

impl KinematicsInfo {
    /// The sub-package (header included).
    pub fn encode(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(5 + KINEMATICS_INFO_LEN);
        b.extend_from_slice(&((5 + KINEMATICS_INFO_LEN) as u32).to_be_bytes());
        b.push(KINEMATICS_INFO);
        for c in self.checksum {
            b.extend_from_slice(&c.to_be_bytes());
        }
        for v in [self.dh_theta, self.dh_a, self.dh_d, self.dh_alpha] {
            for x in v {
                b.extend_from_slice(&x.to_be_bytes());
            }
        }
        b.extend_from_slice(&self.calibration_status.to_be_bytes());
        b
    }

    /// From a `KINEMATICS_INFO` payload (at least 220 bytes; more are ignored, as URCL does).
    pub fn decode(p: &[u8]) -> Option<Self> {
        if p.len() < KINEMATICS_INFO_LEN {
            return None;
        }
        let u32_at = |o: usize| u32::from_be_bytes([p[o], p[o + 1], p[o + 2], p[o + 3]]);
        let f64_at = |o: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&p[o..o + 8]);
            f64::from_be_bytes(b)
        };
        let six = |o: usize| -> [f64; 6] { std::array::from_fn(|i| f64_at(o + 8 * i)) };
        Some(Self {
            checksum: std::array::from_fn(|i| u32_at(4 * i)),
            dh_theta: six(24),
            dh_a: six(72),
            dh_d: six(120),
            dh_alpha: six(168),
            calibration_status: u32_at(216),
        })
    }
}

/// A robot-state packet holding `subpackages` (each with its header).
pub fn robot_state_packet(subpackages: &[Vec<u8>]) -> Vec<u8> {
    let len = 5 + subpackages.iter().map(Vec::len).sum::<usize>();
    let mut b = Vec::with_capacity(len);
    b.extend_from_slice(&(len as i32).to_be_bytes());
    b.push(ROBOT_STATE);
    for s in subpackages {
        b.extend_from_slice(s);
    }
    b
}

/// The kinematics in one packet (type and body after the length), if it has them.
pub fn kinematics_in(packet_type: u8, body: &[u8]) -> Result<Option<KinematicsInfo>, String> {
    if packet_type != ROBOT_STATE {
        return Ok(None);
    }
    let mut at = 0usize;
    while at < body.len() {
        if body.len() - at < 5 {
            return Err(format!("a sub-package header cut at byte {at}"));
        }
        let len = u32::from_be_bytes([body[at], body[at + 1], body[at + 2], body[at + 3]]) as usize;
        if len < 5 || len > body.len() - at {
            return Err(format!("sub-package length {len} at byte {at} of a {}-byte packet", body.len()));
        }
        if body[at + 4] == KINEMATICS_INFO {
            return KinematicsInfo::decode(&body[at + 5..at + len]).map(Some).ok_or_else(|| {
                format!("kinematics sub-package of {} bytes, expected {}", len - 5, KINEMATICS_INFO_LEN)
            });
        }
        at += len;
    }
    Ok(None)
}

/// Connects to the primary interface at `addr` and returns the first kinematics it sends.
pub fn read_kinematics(addr: &str, timeout: Duration) -> Result<KinematicsInfo, PrimaryError> {
    let connect = |source| PrimaryError::Connect { addr: addr.to_owned(), source };
    let sa = addr
        .to_socket_addrs()
        .map_err(connect)?
        .next()
        .ok_or_else(|| connect(std::io::Error::new(std::io::ErrorKind::NotFound, "no address")))?;
    let mut s = TcpStream::connect_timeout(&sa, timeout).map_err(connect)?;
    let start = Instant::now();
    let io = |source| PrimaryError::Io { addr: addr.to_owned(), source };
    loop {
        let left = timeout.saturating_sub(start.elapsed());
        if left.is_zero() {
            return Err(PrimaryError::Timeout { addr: addr.to_owned(), seconds: timeout.as_secs_f64() });
        }
        s.set_read_timeout(Some(left)).map_err(io)?;
        let mut head = [0u8; 5];
        match s.read_exact(&mut head) {
            Ok(()) => {}
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                return Err(PrimaryError::Timeout { addr: addr.to_owned(), seconds: timeout.as_secs_f64() });
            }
            Err(e) => return Err(io(e)),
        }
        let len = i32::from_be_bytes([head[0], head[1], head[2], head[3]]);
        if len < 5 || len as usize > MAX_PACKET {
            return Err(PrimaryError::Malformed { addr: addr.to_owned(), message: format!("packet length {len}") });
        }
        let mut body = vec![0u8; len as usize - 5];
        s.read_exact(&mut body).map_err(io)?;
        match kinematics_in(head[4], &body) {
            Ok(Some(k)) => return Ok(k),
            Ok(None) => {}
            Err(message) => return Err(PrimaryError::Malformed { addr: addr.to_owned(), message }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[allow(clippy::approx_constant)]
    fn sample() -> KinematicsInfo {
        KinematicsInfo {
            checksum: [u32::MAX; 6],
            dh_theta: [0.0; 6],
            dh_a: [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0],
            dh_d: [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996],
            // URSim's own "pi/2".
            dh_alpha: [1.570796327, 0.0, 0.0, 1.570796327, -1.570796327, 0.0],
            calibration_status: 0,
        }
    }

    #[test]
    fn a_robot_state_packet_round_trips_among_other_sub_packages() {
        let other = vec![0, 0, 0, 12, 1, 1, 2, 3, 4, 5, 6, 7];
        let p = robot_state_packet(&[other.clone(), sample().encode(), other]);
        assert_eq!(sample().encode().len(), 225);
        assert_eq!(kinematics_in(p[4], &p[5..]), Ok(Some(sample())));
        assert_eq!(kinematics_in(ROBOT_MESSAGE, &p[5..]), Ok(None));
    }

    #[test]
    fn cut_and_forged_packets_are_errors_not_panics() {
        let p = robot_state_packet(&[sample().encode()]);
        for cut in [6, 9, 100, p.len() - 1] {
            assert!(kinematics_in(ROBOT_STATE, &p[5..cut]).is_err(), "cut at {cut}");
        }
        let mut bad = p.clone();
        bad[5..9].copy_from_slice(&u32::MAX.to_be_bytes());
        assert!(kinematics_in(ROBOT_STATE, &bad[5..]).is_err());
        let mut short = p.clone();
        short[5..9].copy_from_slice(&20u32.to_be_bytes());
        assert!(kinematics_in(ROBOT_STATE, &short[5..25]).is_err());
    }
}
