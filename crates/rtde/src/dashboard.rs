//! The dashboard server (TCP 29999): one ASCII command per line, one reply per line, after the
//! greeting `Connected: Universal Robots Dashboard Server`. [`State`] gives the replies a
//! controller gives; [`serve`] runs a server over it; [`Client`] talks to a real or virtual one.

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The greeting line.
pub const GREETING: &str = "Connected: Universal Robots Dashboard Server";

/// `robot_mode` values (RTDE `robot_mode`).
pub mod robot_mode {
    /// POWER_OFF.
    pub const POWER_OFF: i32 = 3;
    /// IDLE (powered, brakes engaged).
    pub const IDLE: i32 = 5;
    /// RUNNING (brakes released).
    pub const RUNNING: i32 = 7;
}

/// `runtime_state` values.
pub mod runtime_state {
    /// STOPPED.
    pub const STOPPED: u32 = 1;
    /// PLAYING.
    pub const PLAYING: u32 = 2;
    /// PAUSED.
    pub const PAUSED: u32 = 4;
}

/// What the dashboard shows and changes.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    /// RTDE `robot_mode`.
    pub robot_mode: i32,
    /// RTDE `safety_mode` (1 NORMAL).
    pub safety_mode: i32,
    /// RTDE `runtime_state`.
    pub runtime_state: u32,
    /// Loaded program path.
    pub loaded: String,
    /// Polyscope version text.
    pub version: String,
    /// A `play` was requested since the last check (the simulator starts the program).
    pub play_requested: bool,
    /// A `stop` was requested.
    pub stop_requested: bool,
}

impl State {
    /// A powered-off controller with `version` (e.g. `5.11.1.108318`).
    pub fn new(version: &str) -> Self {
        Self {
            robot_mode: robot_mode::POWER_OFF,
            safety_mode: 1,
            runtime_state: runtime_state::STOPPED,
            loaded: "<unnamed>".into(),
            version: version.into(),
            play_requested: false,
            stop_requested: false,
        }
    }

    fn mode_name(&self) -> &'static str {
        match self.robot_mode {
            robot_mode::POWER_OFF => "POWER_OFF",
            robot_mode::IDLE => "IDLE",
            robot_mode::RUNNING => "RUNNING",
            _ => "NO_CONTROLLER",
        }
    }

    fn program_state(&self) -> &'static str {
        match self.runtime_state {
            runtime_state::PLAYING => "PLAYING",
            runtime_state::PAUSED => "PAUSED",
            _ => "STOPPED",
        }
    }

    /// The reply to one command line (without its newline).
    pub fn reply(&mut self, line: &str) -> String {
        let cmd = line.trim();
        let lower = cmd.to_ascii_lowercase();
        match lower.as_str() {
            "power on" => {
                if self.robot_mode == robot_mode::POWER_OFF {
                    self.robot_mode = robot_mode::IDLE;
                }
                "Powering on".into()
            }
            "power off" => {
                self.robot_mode = robot_mode::POWER_OFF;
                self.runtime_state = runtime_state::STOPPED;
                "Powering off".into()
            }
            "brake release" => {
                if self.robot_mode == robot_mode::IDLE {
                    self.robot_mode = robot_mode::RUNNING;
                }
                "Brake releasing".into()
            }
            "play" => {
                if self.robot_mode != robot_mode::RUNNING {
                    "Failed to execute: play".into()
                } else {
                    self.play_requested = true;
                    self.runtime_state = runtime_state::PLAYING;
                    "Starting program".into()
                }
            }
            "stop" => {
                self.stop_requested = true;
                self.runtime_state = runtime_state::STOPPED;
                "Stopped".into()
            }
            "pause" => {
                self.runtime_state = runtime_state::PAUSED;
                "Pausing program".into()
            }
            "quit" => "Disconnected".into(),
            "running" => format!("Program running: {}", self.runtime_state == runtime_state::PLAYING),
            "robotmode" => format!("Robotmode: {}", self.mode_name()),
            "programstate" => format!("{} {}", self.program_state(), self.loaded),
            "safetymode" => format!("Safetymode: {}", if self.safety_mode == 1 { "NORMAL" } else { "FAULT" }),
            "safetystatus" => format!("Safetystatus: {}", if self.safety_mode == 1 { "NORMAL" } else { "FAULT" }),
            "get loaded program" => format!("Loaded program: {}", self.loaded),
            "polyscopeversion" => format!("URSoftware {} (virtual)", self.version),
            "is in remote control" => "true".into(),
            "get serial number" => "20185500001".into(),
            "unlock protective stop" => "Protective stop releasing".into(),
            "close safety popup" => "closing safety popup".into(),
            "close popup" => "closing popup".into(),
            "restart safety" => "Restarting safety".into(),
            _ if lower.starts_with("load ") => {
                self.loaded = cmd[5..].trim().to_owned();
                format!("Loading program: {}", self.loaded)
            }
            _ if lower.starts_with("popup ") => "showing popup".into(),
            _ => format!("could not understand: '{cmd}'"),
        }
    }
}

/// Serves the dashboard on `listener` until `stop`; every connection shares `state`.
pub fn serve(listener: TcpListener, state: Arc<Mutex<State>>, stop: Arc<AtomicBool>) -> std::io::Result<()> {
    listener.set_nonblocking(true)?;
    while !stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                stream.set_nonblocking(false)?;
                let state = state.clone();
                std::thread::spawn(move || {
                    let Ok(mut w) = stream.try_clone() else { return };
                    if writeln!(w, "{GREETING}").is_err() {
                        return;
                    }
                    for line in BufReader::new(stream).lines() {
                        let Ok(line) = line else { return };
                        let reply = state.lock().unwrap_or_else(|p| p.into_inner()).reply(&line);
                        if writeln!(w, "{reply}").is_err() || reply == "Disconnected" {
                            return;
                        }
                    }
                });
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(Duration::from_millis(10)),
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// Why a dashboard command failed.
#[derive(Debug, thiserror::Error)]
pub enum DashboardError {
    /// I/O.
    #[error("dashboard: {0}")]
    Io(#[from] std::io::Error),
    /// Not a dashboard server.
    #[error("dashboard: unexpected greeting `{0}`")]
    Greeting(String),
    /// The controller refused.
    #[error("dashboard: `{command}` answered `{reply}`")]
    Refused {
        /// Command.
        command: String,
        /// Reply.
        reply: String,
    },
}

/// A dashboard client.
#[derive(Debug)]
pub struct Client {
    reader: BufReader<TcpStream>,
    writer: TcpStream,
}

impl Client {
    /// Connects and checks the greeting.
    pub fn connect(addr: impl ToSocketAddrs, timeout: Duration) -> Result<Self, DashboardError> {
        let a = addr.to_socket_addrs()?.next().ok_or_else(|| std::io::Error::other("no address"))?;
        let s = TcpStream::connect_timeout(&a, timeout)?;
        s.set_read_timeout(Some(timeout))?;
        let mut c = Client { reader: BufReader::new(s.try_clone()?), writer: s };
        let g = c.line()?;
        if !g.starts_with("Connected: Universal Robots Dashboard Server") {
            return Err(DashboardError::Greeting(g));
        }
        Ok(c)
    }

    fn line(&mut self) -> Result<String, DashboardError> {
        let mut l = String::new();
        if self.reader.read_line(&mut l)? == 0 {
            return Err(std::io::Error::from(std::io::ErrorKind::UnexpectedEof).into());
        }
        Ok(l.trim_end().to_owned())
    }

    /// Sends a command, returns the reply line.
    pub fn command(&mut self, cmd: &str) -> Result<String, DashboardError> {
        writeln!(self.writer, "{cmd}")?;
        self.line()
    }

    /// Sends a command whose reply must start with `expect`.
    pub fn expect(&mut self, cmd: &str, expect: &str) -> Result<String, DashboardError> {
        let r = self.command(cmd)?;
        if r.starts_with(expect) { Ok(r) } else { Err(DashboardError::Refused { command: cmd.into(), reply: r }) }
    }

    /// Power on, wait for IDLE, release the brakes, wait for RUNNING (each within `timeout`).
    pub fn power_up(&mut self, timeout: Duration) -> Result<(), DashboardError> {
        self.expect("power on", "Powering on")?;
        self.wait_mode("IDLE", timeout)?;
        self.expect("brake release", "Brake releasing")?;
        self.wait_mode("RUNNING", timeout)
    }

    fn wait_mode(&mut self, mode: &str, timeout: Duration) -> Result<(), DashboardError> {
        let until = std::time::Instant::now() + timeout;
        loop {
            let r = self.command("robotmode")?;
            if r == format!("Robotmode: {mode}") || (mode == "IDLE" && r == "Robotmode: RUNNING") {
                return Ok(());
            }
            if std::time::Instant::now() > until {
                return Err(DashboardError::Refused { command: format!("wait for {mode}"), reply: r });
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// `safetystatus` is NORMAL.
    pub fn safety_normal(&mut self) -> Result<bool, DashboardError> {
        Ok(self.command("safetystatus")?.ends_with("NORMAL"))
    }
}
