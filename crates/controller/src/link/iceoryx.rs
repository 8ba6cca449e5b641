//! The robot over iceoryx2 (`truepose virtual-robot`, or any process serving the command and
//! state services of a domain).

use super::{ConnectError, LinkError, LinkStats, RobotLink};
use nalgebra::SVector;
use truepose_bus::{Bus, JointCommand, JointState, Publisher, Service, Subscriber, now_ns};

/// The robot over iceoryx2.
#[derive(Debug)]
pub struct IceoryxLink {
    command: Publisher<JointCommand>,
    state: Subscriber<JointState>,
    seq: u64,
    received: u64,
    lost: u64,
    last_state_seq: u64,
}

impl IceoryxLink {
    /// Opens the command and state services on `bus`.
    pub fn new(bus: &Bus) -> Result<Self, ConnectError> {
        Ok(Self {
            command: bus.publisher(Service::Command)?,
            state: bus.subscriber(Service::State)?,
            seq: 0,
            received: 0,
            lost: 0,
            last_state_seq: 0,
        })
    }

    fn command(&mut self, q: &SVector<f64, 6>, flags: u32) -> Result<(), LinkError> {
        self.seq += 1;
        Ok(self.command.send(JointCommand {
            seq: self.seq,
            sent_ns: now_ns(),
            q_rad: (*q).into(),
            flags,
            reserved: 0,
        })?)
    }
}

impl RobotLink for IceoryxLink {
    fn poll(&mut self, f: &mut dyn FnMut(u64, SVector<f64, 6>, SVector<f64, 6>)) -> Result<(), LinkError> {
        while let Some(s) = self.state.try_recv()? {
            if self.last_state_seq > 0 && s.seq > self.last_state_seq + 1 {
                self.lost += s.seq - self.last_state_seq - 1;
            }
            self.last_state_seq = s.seq;
            self.received += 1;
            f(s.stamp_ns, SVector::from(s.q_rad), SVector::from(s.qd_rad_s));
        }
        Ok(())
    }

    fn stats(&self) -> LinkStats {
        LinkStats { states_received: self.received, states_lost: self.lost, period_ns: 0 }
    }

    fn warm(&mut self) {
        self.state.connect();
        self.command.warm();
    }

    fn send(&mut self, q: &SVector<f64, 6>) -> Result<(), LinkError> {
        self.command(q, 0)
    }

    fn stop(&mut self, q: &SVector<f64, 6>) -> Result<(), LinkError> {
        self.command(q, JointCommand::STOP)
    }
}
