//! The robot over RTDE (a Universal Robots controller, real or `truepose virtual-robot --ur`):
//! the dashboard powers the arm up, the RTDE output recipe streams joint states at the
//! controller's rate, the input recipe carries joint targets into registers, and truepose's servo
//! program (`config/urscript/truepose_servo.script`) runs `servoj` on them under a watchdog.
//!
//! The loop's thread waits on the socket for the controller's state (the robot is the clock),
//! stamps it on arrival, and writes its inputs (one small TCP write per cycle). A dropped
//! connection, or the servo program stopping on the controller, is a [`LinkError`] at the next
//! poll: the runner stops and sends nothing more.

use super::{ConnectError, LinkError, LinkStats, RobotLink};
use nalgebra::SVector;
use std::time::Duration;
use truepose_bus::now_ns;
use truepose_rtde::client::{Reader, Writer};
use truepose_rtde::{Client, Recipe, Value, dashboard, server};

/// The servo program, with `{{step_s}}` and `{{watchdog_hz}}` placeholders.
pub const SERVO_SCRIPT: &str = include_str!("../../../../config/urscript/truepose_servo.script");

/// The watchdog rate the servo program demands (Hz).
pub const WATCHDOG_HZ: u32 = 10;

/// Output fields read every cycle, in this order.
pub const OUTPUTS: [&str; 6] =
    ["timestamp", "actual_q", "actual_qd", "runtime_state", "output_int_register_24", "safety_status_bits"];

/// Input fields written every cycle: six joint targets, the watchdog counter, the command.
pub const INPUTS: [&str; 8] = [
    "input_double_register_24",
    "input_double_register_25",
    "input_double_register_26",
    "input_double_register_27",
    "input_double_register_28",
    "input_double_register_29",
    "input_int_register_24",
    "input_int_register_25",
];

/// Where a UR controller listens: the RTDE port, and the others derived from it the way a real
/// controller has them (dashboard 29999 = RTDE − 5, secondary script port 30002 = RTDE − 2).
#[derive(Debug, Clone)]
pub struct UrAddress {
    /// Host name or address.
    pub host: String,
    /// RTDE port (30004 on a real controller).
    pub rtde_port: u16,
}

impl UrAddress {
    /// Parses `ur://HOST[:RTDE_PORT]`.
    pub fn parse(url: &str) -> Result<Self, String> {
        let rest = url.strip_prefix("ur://").ok_or_else(|| format!("`{url}`: expected ur://HOST[:RTDE_PORT]"))?;
        let rest = rest.trim_end_matches('/');
        let (host, port) = match rest.rsplit_once(':') {
            Some((h, p)) => (h, p.parse::<u16>().map_err(|_| format!("`{url}`: bad port `{p}`"))?),
            None => (rest, truepose_rtde::RTDE_PORT),
        };
        if host.is_empty() || port < 10 {
            return Err(format!("`{url}`: expected ur://HOST[:RTDE_PORT]"));
        }
        Ok(Self { host: host.to_owned(), rtde_port: port })
    }

    /// `host:port` of the RTDE server.
    pub fn rtde(&self) -> String {
        format!("{}:{}", self.host, self.rtde_port)
    }

    /// `host:port` of the dashboard server.
    pub fn dashboard(&self) -> String {
        format!("{}:{}", self.host, self.rtde_port - 5)
    }

    /// `host:port` of the secondary script port.
    pub fn script(&self) -> String {
        format!("{}:{}", self.host, self.rtde_port - 2)
    }
}

type State = (u64, [f64; 6], [f64; 6]);

/// States kept between two polls (a loop that lags by more drops the oldest).
const PENDING: usize = 64;

/// The RTDE robot link. The loop's own thread reads the socket ([`RobotLink::wait_state`]):
/// no hand-over to another thread between the robot's state and the command it causes.
#[derive(Debug)]
pub struct RtdeLink {
    reader: Reader,
    out: Recipe,
    fields: Vec<Value>,
    pending: std::collections::VecDeque<State>,
    lost: Option<LinkError>,
    received: u64,
    gaps: u64,
    last_t: Option<f64>,
    writer: Writer,
    inputs: Recipe,
    values: [Value; 8],
    counter: i32,
    version: [u32; 4],
    period_ns: u64,
}

/// `map_err` for a step of the connection: "{what}: {error}".
fn err<E: std::fmt::Display>(what: impl std::fmt::Display) -> impl FnOnce(E) -> ConnectError {
    move |e| ConnectError::Step { step: what.to_string(), message: e.to_string() }
}

/// A joint vector of the state package; a field that does not decode is an error, never zeros.
fn joints(v: &[Value], i: usize) -> Result<[f64; 6], LinkError> {
    v.get(i).and_then(Value::as_vector6).ok_or(LinkError::Field(OUTPUTS[i]))
}

/// The input recipe's values: joint targets, watchdog counter, command.
fn input_values(q: &[f64; 6], counter: i32, cmd: i32) -> [Value; 8] {
    let mut a = [Value::Int32(0); 8];
    for (slot, v) in a.iter_mut().zip(q) {
        *slot = Value::Double(*v);
    }
    a[6] = Value::Int32(counter);
    a[7] = Value::Int32(cmd);
    a
}

impl RtdeLink {
    /// Powers the robot up (dashboard), sets up RTDE at the controller's full rate, uploads the
    /// servo program and waits until it runs, holding the current joints.
    pub fn connect(addr: &UrAddress, timeout: Duration) -> Result<Self, ConnectError> {
        let mut dash = dashboard::Client::connect(addr.dashboard(), timeout)
            .map_err(err(format!("dashboard {}", addr.dashboard())))?;
        dash.power_up(timeout).map_err(err("dashboard"))?;
        if !dash.safety_normal().map_err(err("dashboard"))? {
            return Err(ConnectError::Refused("the robot's safety status is not NORMAL"));
        }
        let mut c = Client::connect(addr.rtde(), timeout).map_err(err(addr.rtde()))?;
        let version = c.controller_version();
        // An e-Series takes programs from the network only in remote control.
        if version[0] >= 5 && dash.command("is in remote control").map_err(err("dashboard"))? == "false" {
            return Err(ConnectError::Refused(
                "the robot is in local control: switch the teach pendant to remote control",
            ));
        }
        let hz = c.max_frequency();
        let out = c.setup_outputs(hz, &OUTPUTS).map_err(err("RTDE outputs"))?;
        let inputs = c.setup_inputs(&INPUTS).map_err(err("RTDE inputs"))?;
        c.start().map_err(err("RTDE start"))?;
        let mut v = Vec::with_capacity(OUTPUTS.len());
        c.recv_data(&mut v).map_err(err("RTDE first state"))?;
        let q = joints(&v, 1).map_err(err("RTDE first state"))?;
        // Targets = the current joints before the program starts (it servos to them at once).
        c.send_inputs(&inputs, &input_values(&q, 1, 1)).map_err(err("RTDE inputs"))?;
        let step = 1.0 / hz;
        let script =
            SERVO_SCRIPT.replace("{{step_s}}", &format!("{step}")).replace("{{watchdog_hz}}", &WATCHDOG_HZ.to_string());
        server::send_script(&addr.script(), &script, timeout).map_err(err(format!("script port {}", addr.script())))?;
        let until = std::time::Instant::now() + timeout;
        let mut counter = 1;
        loop {
            c.recv_data(&mut v).map_err(err("RTDE"))?;
            counter += 1;
            let q = joints(&v, 1).map_err(err("RTDE state"))?;
            c.send_inputs(&inputs, &input_values(&q, counter, 1)).map_err(err("RTDE inputs"))?;
            if v[4].as_i64() == Some(1) {
                break;
            }
            if std::time::Instant::now() > until {
                return Err(ConnectError::Refused("the servo program did not start (output_int_register_24 ≠ 1)"));
            }
        }
        let (reader, writer) = c.into_split();
        Ok(Self {
            reader,
            out,
            fields: Vec::with_capacity(OUTPUTS.len()),
            pending: std::collections::VecDeque::with_capacity(PENDING),
            lost: None,
            received: 0,
            gaps: 0,
            last_t: None,
            writer,
            inputs,
            values: input_values(&q, counter, 1),
            counter,
            version,
            period_ns: (1e9 / hz) as u64,
        })
    }

    /// The controller version: major, minor, bugfix, build.
    pub fn controller_version(&self) -> [u32; 4] {
        self.version
    }

    fn write(&mut self, q: &SVector<f64, 6>, cmd: i32) -> Result<(), LinkError> {
        self.counter = self.counter.wrapping_add(1);
        self.values = input_values(&(*q).into(), self.counter, cmd);
        self.writer.send_inputs(&self.inputs, &self.values).map_err(|_| self.failure())
    }

    fn failure(&self) -> LinkError {
        self.lost.unwrap_or(LinkError::ConnectionLost)
    }

    /// Takes every buffered data package into `pending`.
    fn take_buffered(&mut self, stamp: u64) {
        loop {
            match self.reader.next_buffered(&self.out, &mut self.fields) {
                Ok(true) => {}
                Ok(false) => return,
                Err(_) => {
                    self.lost = Some(LinkError::Malformed);
                    return;
                }
            }
            let v = &self.fields;
            self.received += 1;
            let Some(t) = v[0].as_f64() else {
                self.lost = Some(LinkError::Field(OUTPUTS[0]));
                return;
            };
            if let Some(l) = self.last_t {
                let missed = ((t - l) / (self.period_ns as f64 * 1e-9)).round() as i64 - 1;
                if missed > 0 {
                    self.gaps += missed as u64;
                }
            }
            self.last_t = Some(t);
            if v[3].as_i64() != Some(2) || v[4].as_i64() != Some(1) {
                self.lost = Some(LinkError::ProgramStopped);
                return;
            }
            if self.pending.len() == PENDING {
                self.pending.pop_front();
            }
            match (joints(v, 1), joints(v, 2)) {
                (Ok(q), Ok(qd)) => self.pending.push_back((stamp, q, qd)),
                (Err(e), _) | (_, Err(e)) => {
                    self.lost = Some(e);
                    return;
                }
            }
        }
    }
}

impl RobotLink for RtdeLink {
    fn poll(&mut self, f: &mut dyn FnMut(u64, SVector<f64, 6>, SVector<f64, 6>)) -> Result<(), LinkError> {
        for (t, q, qd) in self.pending.drain(..) {
            f(t, SVector::from(q), SVector::from(qd));
        }
        if self.lost.is_some() {
            return Err(self.failure());
        }
        Ok(())
    }

    fn send(&mut self, q: &SVector<f64, 6>) -> Result<(), LinkError> {
        if self.lost.is_some() {
            return Err(self.failure());
        }
        self.write(q, 1)
    }

    fn stop(&mut self, q: &SVector<f64, 6>) -> Result<(), LinkError> {
        if self.lost.is_some() {
            return Ok(()); // nothing more goes to a robot whose link is gone
        }
        let r = self.write(q, 2);
        self.writer.shutdown();
        r
    }

    fn keep_alive(&mut self) -> Result<(), LinkError> {
        if self.lost.is_some() {
            return Err(self.failure());
        }
        // The last inputs again, the watchdog counter bumped: the targets are what the program
        // already servos to (the joints at connect, or the last command).
        self.counter = self.counter.wrapping_add(1);
        self.values[6] = Value::Int32(self.counter);
        self.writer.send_inputs(&self.inputs, &self.values).map_err(|_| self.failure())
    }

    fn paces(&self) -> bool {
        true
    }

    fn wait_state(&mut self, timeout_ns: u64) {
        if self.lost.is_some() {
            return;
        }
        // Packages may already be buffered from the last read.
        self.take_buffered(now_ns());
        if !self.pending.is_empty() {
            return;
        }
        match self.reader.read_some(Duration::from_nanos(timeout_ns)) {
            Ok(true) => self.take_buffered(now_ns()),
            Ok(false) => {}
            Err(_) => self.lost = Some(LinkError::ConnectionLost),
        }
    }

    fn stats(&self) -> LinkStats {
        LinkStats { states_received: self.received, states_lost: self.gaps, period_ns: self.period_ns }
    }
}
