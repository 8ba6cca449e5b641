//! The online processes: `truepose virtual-robot`, `truepose tracker-sim` and `truepose run`,
//! each its own OS process, talking over iceoryx2 (`truepose-bus`).

use crate::scenario::Scenario;
use anyhow::{Context, Result, anyhow, bail};
use nalgebra::{SVector, UnitQuaternion, Vector3};
use rand::RngExt;
use std::io::Write as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use truepose_bus::{
    Bus, ControllerStatus, GroundTruth, JointCommand, JointState, Service, Target, TrackerSample, now_ns,
};
use truepose_controller::runner::IceoryxLink;
use truepose_controller::{Config, Controller};
use truepose_ik::{Branch, Solver, UrGeometry};
use truepose_io::calfile::CalibrationFile;
use truepose_model::{Kinematics, NominalFrames, Point, Pose};
use truepose_sim::robot::{NonGeometric, VirtualRobot};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Installs SIGINT/SIGTERM handlers that set a flag (async-signal-safe: one atomic store).
pub fn install_signal_handlers() -> Arc<AtomicBool> {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    #[allow(unsafe_code)]
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    std::thread::spawn(move || {
        while !STOP.load(Ordering::SeqCst) {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        f.store(true, Ordering::SeqCst);
    });
    flag
}

fn quat(p: &Pose) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(&p.rotation);
    [q.w, q.i, q.j, q.k]
}

fn sleep_until(deadline_ns: u64) {
    let now = now_ns();
    if deadline_ns > now {
        std::thread::sleep(std::time::Duration::from_nanos(deadline_ns - now));
    }
}

/// Options of `truepose virtual-robot`.
#[derive(Debug, Clone)]
pub struct RobotArgs {
    /// Bus domain.
    pub domain: String,
    /// Seed of the repeatability noise.
    pub seed: u64,
    /// State rate (Hz).
    pub rate_hz: f64,
    /// Start joints (rad).
    pub start: SVector<f64, 6>,
    /// Non-geometric effects.
    pub effects: NonGeometric,
    /// Write the ground truth here (CSV), for tests.
    pub truth_log: Option<PathBuf>,
    /// Stop after this many seconds (0: on SIGINT/SIGTERM only).
    pub duration_s: f64,
    /// Also be a UR controller (RTDE, dashboard, script ports); commands then come over RTDE.
    pub ur: Option<UrServe>,
}

/// Where and as what `virtual-robot --ur` serves.
#[derive(Debug, Clone)]
pub struct UrServe {
    /// Address to bind.
    pub host: String,
    /// RTDE port; dashboard = RTDE − 5, script ports = RTDE − 3 … − 1 (as on a real controller).
    pub rtde_port: u16,
    /// Controller version (major, minor, bugfix, build): 3.x is a CB3 at 125 Hz, 5.x an e-Series at 500 Hz.
    pub version: [u32; 4],
    /// Fault injection: close every RTDE connection this many seconds after start.
    pub drop_clients_after_s: Option<f64>,
}

/// The UR side of the virtual robot: RTDE, dashboard and script servers, and the servo
/// program's semantics (targets from registers, watchdog, stop).
struct UrSide {
    rtde: Arc<truepose_rtde::server::Controller>,
    dashboard: Arc<std::sync::Mutex<truepose_rtde::dashboard::State>>,
    program: Arc<std::sync::Mutex<Option<String>>>,
    stop: Arc<AtomicBool>,
    running: bool,
    started_at: std::time::Instant,
    cycles: u64,
    period_s: f64,
    drop_at: Option<f64>,
    nominal: Kinematics<6>,
    programs_run: u64,
}

impl UrSide {
    fn start(ur: &UrServe) -> Result<Self> {
        use std::net::TcpListener;
        let rtde = truepose_rtde::server::Controller::new(ur.version);
        let v = ur.version;
        let dashboard = Arc::new(std::sync::Mutex::new(truepose_rtde::dashboard::State::new(&format!(
            "{}.{}.{}.{}",
            v[0], v[1], v[2], v[3]
        ))));
        let program = Arc::new(std::sync::Mutex::new(None::<String>));
        let stop = Arc::new(AtomicBool::new(false));
        let bind = |port: u16| {
            TcpListener::bind((ur.host.as_str(), port))
                .with_context(|| format!("virtual-robot --ur: bind {}:{port}", ur.host))
        };
        let l = bind(ur.rtde_port)?;
        let r = rtde.clone();
        std::thread::spawn(move || r.serve(l));
        let l = bind(ur.rtde_port - 5)?;
        let (d, st) = (dashboard.clone(), stop.clone());
        std::thread::spawn(move || truepose_rtde::dashboard::serve(l, d, st));
        for off in [3u16, 2, 1] {
            let l = bind(ur.rtde_port - off)?;
            let p = program.clone();
            let f: Arc<dyn Fn(String) + Send + Sync> = Arc::new(move |text: String| {
                if let Ok(mut slot) = p.lock() {
                    *slot = Some(text);
                }
            });
            let st = stop.clone();
            std::thread::spawn(move || truepose_rtde::server::serve_scripts(l, st, f));
        }
        let period_s = 1.0 / rtde.rate_hz();
        let nominal = Kinematics::<6>::new(
            &truepose_model::builtin::ur10(),
            &NominalFrames::paper(),
            &truepose_model::ErrorParams::zeros(6),
        )?;
        Ok(Self {
            rtde,
            dashboard,
            program,
            stop,
            running: false,
            started_at: std::time::Instant::now(),
            cycles: 0,
            period_s,
            drop_at: ur.drop_clients_after_s,
            nominal,
            programs_run: 0,
        })
    }

    /// One control cycle: the servo program's semantics, then the outputs.
    fn cycle(&mut self, robot: &mut VirtualRobot) {
        use truepose_rtde::Value;
        use truepose_rtde::dashboard::{robot_mode, runtime_state};
        // The servo program's registers, as the RTDE link writes and reads them.
        use truepose_controller::rtde_link::{INPUTS, OUTPUTS};
        let mut dash = self.dashboard.lock().unwrap_or_else(|p| p.into_inner());
        if std::mem::take(&mut dash.stop_requested) && self.running {
            self.running = false;
            robot.command(robot.joints());
        }
        if let Some(text) = self.program.lock().ok().and_then(|mut p| p.take()) {
            // A new program replaces the running one, as on a real controller.
            let ours = text.contains("def truepose_servo():");
            self.running = ours && dash.robot_mode == robot_mode::RUNNING;
            if self.running {
                self.programs_run += 1;
            } else {
                robot.command(robot.joints());
            }
        }
        let watchdog_ok = self.rtde.since_last_input().is_some_and(|d| d < std::time::Duration::from_millis(100));
        let rtde = self.rtde.clone();
        let running = &mut self.running;
        if self.drop_at.is_some_and(|t| self.started_at.elapsed().as_secs_f64() >= t) {
            self.drop_at = None;
            self.rtde.drop_clients();
        }
        // The controller's clock advances by one period per control cycle.
        self.cycles += 1;
        let t = self.cycles as f64 * self.period_s;
        rtde.cycle(|f| {
            if *running {
                let cmd = f.i32(INPUTS[7]);
                if !watchdog_ok || cmd == 2 {
                    // The watchdog ("stop") or the program's own end: hold where the arm is.
                    *running = false;
                    robot.command(robot.joints());
                } else if cmd == 1 {
                    let q: [f64; 6] = std::array::from_fn(|i| f.f64(INPUTS[i]));
                    if q.iter().all(|v| v.is_finite()) {
                        robot.command(SVector::from(q));
                    }
                }
            }
            dash.runtime_state = if *running { runtime_state::PLAYING } else { runtime_state::STOPPED };
            let q = robot.joints();
            let flange = self.nominal.base_from_flange(&q);
            let rv = nalgebra::Rotation3::from_matrix_unchecked(*flange.rotation.matrix()).scaled_axis();
            let p = flange.translation.vector / 1000.0;
            f.set("timestamp", Value::Double(t));
            f.set("actual_q", Value::Vector6d(q.into()));
            f.set("actual_qd", Value::Vector6d(robot.velocities().into()));
            f.set("target_q", Value::Vector6d(robot.target().into()));
            f.set("actual_TCP_pose", Value::Vector6d([p.x, p.y, p.z, rv.x, rv.y, rv.z]));
            f.set("robot_mode", Value::Int32(dash.robot_mode));
            f.set("safety_mode", Value::Int32(dash.safety_mode));
            f.set("runtime_state", Value::Uint32(dash.runtime_state));
            f.set("safety_status_bits", Value::Uint32(u32::from(dash.safety_mode == 1)));
            let powered = dash.robot_mode != robot_mode::POWER_OFF;
            f.set("robot_status_bits", Value::Uint32(u32::from(powered) | (u32::from(*running) << 1)));
            f.set(OUTPUTS[4], Value::Int32(i32::from(*running)));
        });
    }
}

impl Drop for UrSide {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.rtde.shutdown();
    }
}

/// The default start: elbow up, tool pointing down, above the multi-hole plate.
pub fn default_start() -> SVector<f64, 6> {
    SVector::from([0.2, -1.3, 1.5, -1.8, -1.57, 0.0])
}

/// `truepose virtual-robot`: the simulated UR10 (the demo's true geometry plus non-geometric
/// effects) serving joint commands and publishing joint states and ground truth.
pub fn virtual_robot(args: &RobotArgs) -> Result<String> {
    let stop = install_signal_handlers();
    let sc = Scenario::tilted([0.12, -0.08], truepose_model::builtin::ur10());
    let frames = NominalFrames::from_cell(&sc.cell, NominalFrames::paper().tracker_from_base);
    let mut robot = VirtualRobot::new(&sc.truth_robot, &frames, &sc.truth_errors, args.effects, args.start, args.seed)?;
    let bus = Bus::new(&args.domain, "virtual-robot")?;
    let mut ur = args.ur.as_ref().map(UrSide::start).transpose()?;
    let rate_hz = ur.as_ref().map_or(args.rate_hz, |u| u.rtde.rate_hz());
    let commands = bus.subscriber::<JointCommand>(Service::Command)?;
    let states = bus.publisher::<JointState>(Service::State)?;
    let truth = bus.publisher::<GroundTruth>(Service::Truth)?;
    let mut log = match &args.truth_log {
        Some(p) => {
            let f = std::fs::File::create(p).with_context(|| format!("{}: cannot create", p.display()))?;
            let mut w = std::io::BufWriter::new(f);
            writeln!(w, "stamp_ns,tool_x_mm,tool_y_mm,tool_z_mm,tool_qw,tool_qx,tool_qy,tool_qz")?;
            Some(w)
        }
        None => None,
    };
    let period = (1e9 / rate_hz) as u64;
    let dt = 1.0 / rate_hz;
    let t0 = now_ns();
    let mut deadline = t0;
    let (mut seq, mut cmd_seq) = (0u64, 0u64);
    while !stop.load(Ordering::Relaxed) && (args.duration_s <= 0.0 || (now_ns() - t0) as f64 * 1e-9 < args.duration_s) {
        deadline += period;
        sleep_until(deadline);
        while let Some(c) = commands.try_recv()? {
            if ur.is_some() {
                continue; // a UR takes its commands over RTDE only
            }
            cmd_seq = c.seq;
            if c.flags & JointCommand::STOP != 0 {
                let q = robot.joints();
                robot.command(q);
            } else if c.q_rad.iter().all(|v| v.is_finite()) {
                robot.command(SVector::from(c.q_rad));
            }
        }
        robot.step(dt);
        if let Some(u) = ur.as_mut() {
            u.cycle(&mut robot);
        }
        let stamp = now_ns();
        seq += 1;
        states.send(JointState {
            seq,
            stamp_ns: stamp,
            q_rad: robot.joints().into(),
            qd_rad_s: robot.velocities().into(),
            command_seq: cmd_seq,
        })?;
        let (m, t) = (robot.tracker_from_marker(), robot.tracker_from_tool());
        truth.send(GroundTruth {
            seq,
            stamp_ns: stamp,
            marker_mm: m.translation.vector.into(),
            marker_quaternion: quat(&m),
            tool_mm: t.translation.vector.into(),
            tool_quaternion: quat(&t),
        })?;
        if let Some(w) = log.as_mut() {
            let p = t.translation.vector;
            let q = quat(&t);
            writeln!(w, "{stamp},{:.6},{:.6},{:.6},{:.9},{:.9},{:.9},{:.9}", p.x, p.y, p.z, q[0], q[1], q[2], q[3])?;
        }
    }
    if let Some(mut w) = log {
        w.flush()?;
    }
    let programs = ur.as_ref().map_or(String::new(), |u| {
        format!(", {} servo programs run, {} RTDE packages sent", u.programs_run, u.rtde.sent.load(Ordering::Relaxed))
    });
    Ok(format!("virtual-robot: stopped after {seq} cycles{programs}\n"))
}

/// Options of `truepose tracker-sim`.
#[derive(Debug, Clone)]
pub struct TrackerArgs {
    /// Bus domain.
    pub domain: String,
    /// Seed of the noise.
    pub seed: u64,
    /// Sample rate (Hz).
    pub rate_hz: f64,
    /// Exposure-to-publish latency (ms).
    pub latency_ms: f64,
    /// Probability of an occluded (invalid) sample.
    pub dropout: f64,
    /// Orientation noise, 1σ per axis (deg).
    pub orientation_sigma_deg: f64,
    /// After this many seconds, keep publishing the same old sample (a frozen camera).
    pub freeze_after_s: Option<f64>,
    /// At this time, add `outlier_mm` along x to `outlier_count` samples.
    pub outlier_at_s: Option<f64>,
    /// Size of the outlier burst (mm).
    pub outlier_mm: f64,
    /// Samples in the burst.
    pub outlier_count: u32,
    /// Stop after this many seconds (0: on SIGINT/SIGTERM only).
    pub duration_s: f64,
    /// Serve the samples as OptiTrack NatNet (instead of publishing them on the bus).
    pub natnet: Option<NatNetServe>,
}

/// How `tracker-sim --natnet` serves.
#[derive(Debug, Clone)]
pub struct NatNetServe {
    /// Command socket address (port 1510 on Motive).
    pub addr: std::net::SocketAddr,
    /// Stream version (3.x or 4.x).
    pub version: [u8; 4],
    /// Multicast: group, data port, interface; unicast when absent.
    pub multicast: Option<(std::net::Ipv4Addr, u16, std::net::Ipv4Addr)>,
}

/// Where samples go: the bus, or a NatNet stream in the cell's NatNet frame.
#[allow(clippy::large_enum_variant)] // one per process, never moved
enum TrackerOut {
    Bus(truepose_bus::Publisher<TrackerSample>),
    NatNet { server: truepose_natnet::Server, natnet_from_tracker: Pose, rigid_body_id: i32 },
}

impl TrackerOut {
    fn send(&mut self, s: &TrackerSample) -> Result<()> {
        match self {
            TrackerOut::Bus(p) => Ok(p.send(*s)?),
            TrackerOut::NatNet { server, natnet_from_tracker, rigid_body_id } => {
                server.poll()?;
                let [w, x, y, z] = s.quaternion;
                let r = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(w, x, y, z));
                let pose = *natnet_from_tracker
                    * Pose::from_parts(Vector3::from(s.position_mm).into(), r.to_rotation_matrix());
                let p = pose.translation.vector / 1000.0;
                let q = UnitQuaternion::from_rotation_matrix(&pose.rotation);
                let frame = truepose_natnet::Frame {
                    frame_number: s.seq as i32,
                    rigid_bodies: vec![truepose_natnet::RigidBody {
                        id: *rigid_body_id,
                        position_m: [p.x as f32, p.y as f32, p.z as f32],
                        quaternion_xyzw: [q.i as f32, q.j as f32, q.k as f32, q.w as f32],
                        mean_error_m: 0.0001,
                        params: i16::from(s.valid != 0),
                    }],
                    timestamp_s: s.exposure_ns as f64 * 1e-9,
                    // Ticks of CLOCK_MONOTONIC ns (the server info says 1e9 ticks/s).
                    mid_exposure_ticks: s.exposure_ns,
                    data_received_ticks: s.publish_ns,
                    transmit_ticks: now_ns(),
                    ..Default::default()
                };
                server.send_frame(&frame)?;
                Ok(())
            }
        }
    }
}

/// 1σ per position axis by distance from the tracker (method.md: 0.08 / 0.14 / 0.21 mm for
/// 2–3 / 3–4 / 4–5 m, read as the 3-D accuracy, so per axis divided by √3).
pub fn position_sigma_mm(distance_mm: f64) -> f64 {
    let band = if distance_mm < 3000.0 {
        0.08
    } else if distance_mm < 4000.0 {
        0.14
    } else {
        0.21
    };
    band / 3f64.sqrt()
}

/// `truepose tracker-sim`: observes the virtual robot's true marker pose, adds noise by distance,
/// latency and dropouts, and publishes tracker samples with their exposure time.
pub fn tracker_sim(args: &TrackerArgs) -> Result<String> {
    let stop = install_signal_handlers();
    let bus = Bus::new(&args.domain, "tracker-sim")?;
    let truth = bus.subscriber::<GroundTruth>(Service::Truth)?;
    let mut out = match &args.natnet {
        None => TrackerOut::Bus(bus.publisher::<TrackerSample>(Service::Tracker)?),
        Some(n) => {
            let cell = truepose_model::builtin::paper_cell();
            let m = cell.natnet.ok_or_else(|| anyhow!("the demo cell has no [natnet] table"))?;
            let server = truepose_natnet::Server::bind(n.addr, n.version, 1_000_000_000, n.multicast)
                .with_context(|| format!("tracker-sim --natnet: bind {}", n.addr))?;
            TrackerOut::NatNet {
                server,
                natnet_from_tracker: m.tracker_from_natnet().inverse(),
                rigid_body_id: m.rigid_body_id,
            }
        }
    };
    let mut rng = truepose_sim::rng(args.seed);
    let period = (1e9 / args.rate_hz) as u64;
    let latency = (args.latency_ms * 1e6) as u64;
    let mut ring: Vec<GroundTruth> = Vec::with_capacity(1024);
    let t0 = now_ns();
    let mut deadline = t0;
    let (mut seq, mut frozen, mut burst) = (0u64, None::<TrackerSample>, 0u32);
    let normal = |rng: &mut rand::rngs::StdRng, s: f64| -> f64 {
        let z: f64 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, rng);
        z * s
    };
    while !stop.load(Ordering::Relaxed) && (args.duration_s <= 0.0 || (now_ns() - t0) as f64 * 1e-9 < args.duration_s) {
        deadline += period;
        sleep_until(deadline);
        while let Some(g) = truth.try_recv()? {
            if ring.len() == ring.capacity() {
                ring.remove(0);
            }
            ring.push(g);
        }
        let elapsed = (now_ns() - t0) as f64 * 1e-9;
        if let Some(f) = frozen {
            out.send(&TrackerSample { publish_ns: now_ns(), ..f })?;
            continue;
        }
        // The exposure happened `latency` ago: take the truth nearest to it.
        let exposure = now_ns().saturating_sub(latency);
        let Some(g) = ring.iter().min_by_key(|g| g.stamp_ns.abs_diff(exposure)) else { continue };
        seq += 1;
        let p = Vector3::from(g.marker_mm);
        let sigma = position_sigma_mm(p.norm());
        let valid = !rng.random_bool(args.dropout.clamp(0.0, 1.0));
        let mut pos = p + Vector3::new(normal(&mut rng, sigma), normal(&mut rng, sigma), normal(&mut rng, sigma));
        if args.outlier_at_s.is_some_and(|t| elapsed >= t) && burst < args.outlier_count {
            pos.x += args.outlier_mm;
            burst += 1;
        }
        let [w, x, y, z] = g.marker_quaternion;
        let r = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(w, x, y, z));
        let s = args.orientation_sigma_deg.to_radians();
        let noisy = UnitQuaternion::from_scaled_axis(Vector3::new(
            normal(&mut rng, s),
            normal(&mut rng, s),
            normal(&mut rng, s),
        )) * r;
        let sample = TrackerSample {
            seq,
            exposure_ns: g.stamp_ns,
            publish_ns: now_ns(),
            position_mm: pos.into(),
            quaternion: [noisy.w, noisy.i, noisy.j, noisy.k],
            valid: u32::from(valid),
            reserved: 0,
        };
        out.send(&sample)?;
        if args.freeze_after_s.is_some_and(|t| elapsed >= t) {
            frozen = Some(sample);
        }
    }
    Ok(format!("tracker-sim: stopped after {seq} samples\n"))
}

/// Options of `truepose run`.
#[derive(Debug, Clone)]
pub struct RunArgs {
    /// Bus domain.
    pub domain: String,
    /// Calibration file.
    pub calibration: PathBuf,
    /// Program: tool (or marker) targets in the tracker frame (the targets CSV of `compensate`);
    /// `None`: the program is streamed over the targets service (`truepose send-program`).
    pub program: Option<PathBuf>,
    /// Room for a streamed program (targets).
    pub program_capacity: usize,
    /// One line per finished target on standard error.
    pub progress: bool,
    /// A UR controller to command over RTDE; `None`: the robot on the bus.
    pub robot: Option<truepose_controller::UrAddress>,
    /// Largest joint speed commanded (rad/s); the step per cycle is this over the loop rate.
    pub max_joint_speed_rad_s: f64,
    /// Point the targets refer to.
    pub point: Point,
    /// IK branch.
    pub branch: Option<Branch>,
    /// Loop rate (Hz).
    pub rate_hz: f64,
    /// Controller settings.
    pub config: Config,
    /// Write the run report (targets, percentiles) here.
    pub report_json: Option<PathBuf>,
    /// Wait this long for the robot's first state (s).
    pub connect_timeout_s: f64,
    /// Spin this long before each deadline instead of sleeping (µs).
    pub spin_us: u64,
    /// Poll the whole cycle instead of sleeping (real-time priority only in the spin window).
    pub busy_poll: bool,
    /// Real-time hardening: SCHED_FIFO priority and CPU (mlockall too).
    pub realtime: Option<(i32, Option<usize>)>,
    /// Write an HdrHistogram interval log here (1 s intervals, compute and exposure→command).
    pub hdr_log: Option<PathBuf>,
}

/// `truepose run`: the online controller.
pub fn run(args: &RunArgs) -> Result<(String, bool)> {
    let stop = install_signal_handlers();
    let cal = CalibrationFile::load(&args.calibration)?;
    let model: Kinematics<6> = cal.model().map_err(|e| anyhow!("{}: {e}", args.calibration.display()))?;
    let program: Option<Vec<Pose>> = match &args.program {
        Some(p) => Some(truepose_io::read_poses(p)?.into_iter().map(|(p, _)| p).collect()),
        None => None,
    };
    let solver = Solver::new(&model, args.point, UrGeometry::from_robot(&cal.robot_description));
    let marker_from_point = match args.point {
        Point::Tool => model.flange_from_marker().inverse() * model.flange_from_tool(),
        Point::Marker => Pose::identity(),
        Point::Flange => model.flange_from_marker().inverse(),
    };
    let bus = Bus::new(&args.domain, "controller")?;
    let mut link: Box<dyn truepose_controller::RobotLink> = match &args.robot {
        Some(addr) => Box::new(
            truepose_controller::RtdeLink::connect(addr, std::time::Duration::from_secs_f64(args.connect_timeout_s))
                .map_err(|e| anyhow!("{}: {e}", addr.rtde()))?,
        ),
        None => Box::new(IceoryxLink::new(&bus)?),
    };
    let tracker = bus.subscriber::<TrackerSample>(Service::Tracker)?;
    let status_out = bus.publisher::<ControllerStatus>(Service::Status)?;
    let targets = if program.is_none() { Some(bus.subscriber::<Target>(Service::Targets)?) } else { None };
    // Wait for the robot.
    let t0 = now_ns();
    let mut seen = false;
    while !seen {
        if link.paces() {
            link.wait_state(2_000_000);
        } else {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        link.poll(&mut |_, _, _| seen = true)?;
        if (now_ns() - t0) as f64 * 1e-9 > args.connect_timeout_s {
            let from =
                args.robot.as_ref().map_or(format!("on domain `{}`", args.domain), |a| format!("at {}", a.rtde()));
            bail!("no joint state from the robot {from} within {} s", args.connect_timeout_s);
        }
    }
    // A robot that paces the loop sets its rate (125 Hz on a CB3, 500 Hz on an e-Series), and the
    // joint step per cycle follows from the speed limit.
    let rate_hz = match link.stats().period_ns {
        p if link.paces() && p > 0 => 1e9 / p as f64,
        _ => args.rate_hz,
    };
    // The spin runs at the loop's priority: the kernel's real-time throttling (95% by default)
    // and everything else on that CPU need the rest of the cycle.
    let cycle_us = 1e6 / rate_hz;
    if args.spin_us as f64 > 0.8 * cycle_us {
        bail!("--spin-us {}: at most 80% of the {cycle_us:.0} µs cycle ({:.0} µs)", args.spin_us, 0.8 * cycle_us);
    }
    let config = truepose_controller::Config { max_step_rad: args.max_joint_speed_rad_s / rate_hz, ..args.config };
    let mut ctl = match &program {
        Some(p) => Controller::new(config, solver, args.branch, p, marker_from_point),
        None => Controller::streaming(config, solver, args.branch, args.program_capacity, marker_from_point),
    };
    let mut hardening = String::new();
    if let Some((prio, cpu)) = args.realtime {
        for line in truepose_controller::harden(prio, cpu) {
            hardening.push_str(&format!("  real-time: {line}\n"));
        }
    }
    let opts = truepose_controller::RunOptions {
        rate_hz,
        spin_us: args.spin_us,
        busy: args.busy_poll,
        hdr_log: args.hdr_log.as_deref(),
        progress: args.progress,
        rt_cpu: args.realtime.and_then(|(_, cpu)| cpu),
    };
    let report =
        truepose_controller::run(&mut ctl, link.as_mut(), &bus, &tracker, targets.as_ref(), &status_out, &opts, &stop);
    if let Some(p) = &args.report_json {
        truepose_io::write_atomic(p, (serde_json::to_string_pretty(&report)? + "\n").as_bytes())
            .with_context(|| format!("{}: cannot write", p.display()))?;
    }
    let ok = report.outcome == "done";
    let converged = report.targets.iter().filter(|t| t.converged).count();
    let mut s = hardening;
    s.push_str(&format!(
        "truepose run: {} — {} of {} targets done ({} converged), {} cycles, {} overruns, telemetry dropped {}\n",
        report.outcome,
        report.targets.len(),
        ctl.program_len(),
        converged,
        report.cycles,
        report.overruns,
        report.telemetry_dropped
    ));
    s.push_str(&format!(
        "  robot link: {} states received, {} lost on the wire; state → command p50 {:.1} µs p99.9 {:.1} µs\n",
        report.link.states_received,
        report.link.states_lost,
        report.state_to_command.p50_us,
        report.state_to_command.p999_us
    ));
    let (c, w, j, a) = (&report.compute, &report.work, &report.period_jitter, &report.loop_allocations);
    s.push_str(&format!(
        "  cycle compute (deadline → command) p50 {:.2} µs p99.9 {:.2} µs; all work p50 {:.2} µs p99.9 {:.2} µs\n",
        c.p50_us, c.p999_us, w.p50_us, w.p999_us
    ));
    s.push_str(&format!(
        "  period jitter p50 {:.1} µs p99.9 {:.1} µs; exposure→command p50 {:.0} µs; loop allocations: {} from the real-time pool, {} from the system\n",
        j.p50_us, j.p999_us, report.exposure_to_command.p50_us, a.pool, a.system
    ));
    Ok((s, ok))
}

/// A cell of three processes (virtual robot, tracker simulator, controller) started from this
/// binary, as `truepose demo` and the benchmarks run it.
#[derive(Debug)]
pub struct CellRun {
    /// The controller's report.
    pub report: truepose_controller::RunReport,
    /// The controller's summary line(s).
    pub summary: String,
    /// Ground truth: (stamp, tool pose) per robot cycle.
    pub truth: Vec<(u64, Pose)>,
}

fn terminate(child: &mut std::process::Child) {
    // SAFETY: signalling our own child.
    #[allow(unsafe_code)]
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let _ = child.wait();
}

/// Runs `program` on a fresh domain: starts `exe virtual-robot` and `exe tracker-sim` (1 kHz),
/// then `exe run` with `run_extra`, waits for it, stops the others, and reads the report and the
/// ground truth. `exe` is the `truepose` binary; `sim_extra` goes to both simulators.
pub fn run_cell(
    exe: &std::path::Path,
    dir: &std::path::Path,
    tag: &str,
    calibration: &std::path::Path,
    program: &std::path::Path,
    run_extra: &[&str],
    sim_extra: &[&str],
) -> Result<CellRun> {
    let domain = format!("c{}{tag}", std::process::id());
    let truth_path = dir.join(format!("truth-{tag}.csv"));
    let report_path = dir.join(format!("run-{tag}.json"));
    let quiet = || std::process::Stdio::null();
    let mut robot = std::process::Command::new(exe)
        .args(["virtual-robot", "--domain", &domain, "--truth-log"])
        .arg(&truth_path)
        .args(sim_extra)
        .stdout(quiet())
        .spawn()
        .context("starting virtual-robot")?;
    let mut tracker = std::process::Command::new(exe)
        .args(["tracker-sim", "--domain", &domain, "--rate-hz", "1000"])
        .args(sim_extra)
        .stdout(quiet())
        .spawn()
        .context("starting tracker-sim")?;
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut cmd = std::process::Command::new(exe);
    cmd.args(["run", "--quiet", "--domain", &domain, "--branch", "right,up,noflip", "--calibration"])
        .arg(calibration)
        .arg("--program")
        .arg(program)
        .arg("--report-json")
        .arg(&report_path);
    cmd.args(run_extra);
    let out = cmd.output().context("running the controller")?;
    terminate(&mut tracker);
    terminate(&mut robot);
    let summary = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    let text =
        std::fs::read_to_string(&report_path).with_context(|| format!("{}: no report", report_path.display()))?;
    let report: truepose_controller::RunReport = serde_json::from_str(&text)?;
    let truth = std::fs::read_to_string(&truth_path)?
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<f64> = l.split(',').filter_map(|x| x.parse().ok()).collect();
            (f.len() == 8).then(|| {
                let q = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(f[4], f[5], f[6], f[7]));
                (f[0] as u64, Pose::from_parts(Vector3::new(f[1], f[2], f[3]).into(), q.to_rotation_matrix()))
            })
        })
        .collect();
    Ok(CellRun { report, summary, truth })
}

impl CellRun {
    /// The true tool pose just before target `index` was finished.
    pub fn truth_at_target(&self, index: usize) -> Option<Pose> {
        let done = self.report.targets.iter().find(|t| t.index == index)?.done_ns;
        self.truth.iter().filter(|(s, _)| *s < done).max_by_key(|(s, _)| *s).map(|(_, p)| *p)
    }
}

/// `truepose send-program`: streams a targets CSV to the controller over the targets service,
/// keeping at most [`SEND_AHEAD`] targets ahead of what the controller reports received.
pub fn send_program(domain: &str, program: &std::path::Path, timeout_s: f64) -> Result<String> {
    let stop = install_signal_handlers();
    let poses = truepose_io::read_poses(program)?;
    if poses.is_empty() {
        bail!("{}: no targets", program.display());
    }
    let bus = Bus::new(domain, "send-program")?;
    let out = bus.publisher::<Target>(Service::Targets)?;
    let status = bus.subscriber::<ControllerStatus>(Service::Status)?;
    // The program's id is the time the controller was first heard: after the controller's start,
    // which is how it tells this program from an older one in the service's history.
    let mut program_id = 0;
    let t0 = now_ns();
    let (mut sent, mut received) = (0usize, None::<usize>);
    while sent < poses.len() {
        if stop.load(Ordering::Relaxed) {
            bail!("stopped after sending {sent} of {} targets", poses.len());
        }
        while let Some(s) = status.try_recv()? {
            if s.stamp_ns > t0 {
                received = Some(s.program_len as usize);
            }
        }
        if received.is_some() && program_id == 0 {
            program_id = now_ns();
        }
        let Some(have) = received else {
            if (now_ns() - t0) as f64 * 1e-9 > timeout_s {
                bail!("no controller on domain `{domain}` within {timeout_s} s");
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
            continue;
        };
        while sent < poses.len() && sent < have + SEND_AHEAD {
            let (p, _) = &poses[sent];
            out.send(Target {
                index: sent as u64,
                program_id,
                position_mm: p.translation.vector.into(),
                quaternion: quat(p),
                flags: if sent + 1 == poses.len() { Target::LAST } else { 0 },
                reserved: 0,
            })?;
            sent += 1;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    Ok(format!("send-program: {sent} targets sent to domain `{domain}`\n"))
}

/// Targets `send-program` keeps in flight (half the targets service's queue).
pub const SEND_AHEAD: usize = 256;

/// Options of `truepose tracker-bridge`.
#[derive(Debug, Clone)]
pub struct BridgeArgs {
    /// Bus domain.
    pub domain: String,
    /// The NatNet server's command address (Motive: port 1510).
    pub server: std::net::SocketAddr,
    /// Multicast group, data port and interface; unicast when absent.
    pub multicast: Option<(std::net::Ipv4Addr, u16, std::net::Ipv4Addr)>,
    /// Cell file whose `[natnet]` table maps the stream (the demo cell when absent).
    pub cell: Option<PathBuf>,
    /// Stop after this many seconds (0: on SIGINT/SIGTERM only).
    pub duration_s: f64,
}

/// `truepose tracker-bridge`: reads the marker's rigid body from a NatNet stream and publishes it
/// on the bus as tracker samples in the cell's tracker frame (mm), with the exposure time on this
/// host's monotonic clock (arrival minus the server's own exposure-to-transmit latency).
pub fn tracker_bridge(args: &BridgeArgs) -> Result<String> {
    let stop = install_signal_handlers();
    let cell = match &args.cell {
        Some(p) => truepose_model::CellDescription::from_file(p)?,
        None => truepose_model::builtin::paper_cell(),
    };
    let origin = args.cell.as_ref().map_or("the demo cell".to_owned(), |p| p.display().to_string());
    let m = cell.natnet.ok_or_else(|| anyhow!("{origin}: no [natnet] table (rigid_body_id, tracker_from_natnet)"))?;
    let tracker_from_natnet = m.tracker_from_natnet();
    let transport = match args.multicast {
        None => truepose_natnet::Transport::Unicast,
        Some((group, port, iface)) => truepose_natnet::Transport::Multicast { group, port, iface },
    };
    let mut client = truepose_natnet::Client::connect(args.server, transport, std::time::Duration::from_secs(5))
        .with_context(|| format!("tracker-bridge: NatNet server {}", args.server))?;
    let freq = client.info().clock_frequency;
    let bus = Bus::new(&args.domain, "tracker-bridge")?;
    let out = bus.publisher::<TrackerSample>(Service::Tracker)?;
    let t0 = now_ns();
    let (mut published, mut missing) = (0u64, 0u64);
    while !stop.load(Ordering::Relaxed) && (args.duration_s <= 0.0 || (now_ns() - t0) as f64 * 1e-9 < args.duration_s) {
        let f = match client.recv_frame(std::time::Duration::from_millis(200)) {
            Ok(f) => f,
            Err(truepose_natnet::ClientError::Timeout(_)) => continue,
            Err(e) => return Err(e.into()),
        };
        let arrived = now_ns();
        let Some(rb) = f.rigid_bodies.iter().find(|b| b.id == m.rigid_body_id) else {
            missing += 1;
            continue;
        };
        let latency_ns = if freq > 0 && f.transmit_ticks >= f.mid_exposure_ticks {
            ((f.transmit_ticks - f.mid_exposure_ticks) as f64 * 1e9 / freq as f64) as u64
        } else {
            0
        };
        let [qx, qy, qz, qw] = rb.quaternion_xyzw.map(f64::from);
        let r = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(qw, qx, qy, qz));
        let p = Vector3::new(f64::from(rb.position_m[0]), f64::from(rb.position_m[1]), f64::from(rb.position_m[2]))
            * 1000.0;
        let pose = tracker_from_natnet * Pose::from_parts(p.into(), r.to_rotation_matrix());
        let finite = p.iter().all(|v| v.is_finite()) && r.coords.iter().all(|v| v.is_finite());
        out.send(TrackerSample {
            seq: f.frame_number as u64,
            exposure_ns: arrived.saturating_sub(latency_ns),
            publish_ns: now_ns(),
            position_mm: pose.translation.vector.into(),
            quaternion: quat(&pose),
            valid: u32::from(rb.tracking_valid() && finite),
            reserved: 0,
        })?;
        published += 1;
    }
    Ok(format!(
        "tracker-bridge: {published} samples published, {missing} frames without rigid body {}, {} malformed packets skipped\n",
        m.rigid_body_id, client.malformed
    ))
}
