//! `truepose virtual-robot`: the simulated robot of the virtual cell as its own process — the
//! truth of `--truth` (config/cells/virtual.toml by default) plus its non-geometric effects —
//! serving joint commands and publishing joint states and ground truth; with `--ur`, also a
//! Universal Robots controller ([`super::virtual_ur`]).

use super::virtual_ur::{UrServe, UrSide};
use crate::args::{BusOptions, TruthOptions, pin};
use crate::inputs::wxyz_of;
use crate::process::{sleep_until, stop_flag, within};
use anyhow::{Context, Result};
use nalgebra::SVector;
use std::io::Write as _;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use truepose_bus::{Bus, GroundTruth, JointCommand, JointState, Service, now_ns};
use truepose_sim::robot::{NonGeometric, VirtualRobot};

/// The simulated robot as its own process: serves joint commands, publishes joint states and ground truth.
#[derive(clap::Args, Debug, Clone)]
pub struct VirtualRobotArgs {
    #[command(flatten)]
    pub bus: BusOptions,
    #[command(flatten)]
    pub truth: TruthOptions,
    /// Seed of the repeatability noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Joint-state rate (Hz; a UR controller uses its own: 125 on a CB3, 500 on an e-Series).
    #[arg(long, default_value_t = 500.0, value_parser = rate_hz)]
    pub rate_hz: f64,
    /// Start joints q1..q6 (deg), comma-separated.
    #[arg(long, default_value = crate::args::START_DEG_TEXT, value_parser = crate::args::joints_deg, allow_hyphen_values = true)]
    pub start_deg: [f64; 6],
    /// Scale of the virtual cell's gravity compliance (1 = as the file says, about 0.3 mm at
    /// reach; 0 = none).
    #[arg(long, default_value_t = 1.0)]
    pub compliance: f64,
    /// Final temperature rise of the links (K); the virtual cell's when absent.
    #[arg(long)]
    pub thermal_k: Option<f64>,
    /// Write the ground truth (tool pose per cycle) to this CSV, for tests.
    #[arg(long)]
    pub truth_log: Option<PathBuf>,
    /// Stop after this many seconds (0: on SIGINT/SIGTERM).
    #[arg(long, default_value_t = 0.0)]
    pub duration_s: f64,
    /// Pin the process to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Also be a Universal Robots controller: RTDE, dashboard and script ports; commands then
    /// come over RTDE (truepose's servo program) instead of the bus.
    #[arg(long)]
    pub ur: bool,
    /// Address the UR servers bind to.
    #[arg(long, default_value = "127.0.0.1", requires = "ur")]
    pub host: String,
    /// RTDE port; the dashboard is RTDE − 5 and the script ports RTDE − 3 … − 1, as on a real
    /// controller (30004: 29999, 30001–30003).
    #[arg(long, default_value_t = 30004, requires = "ur", value_parser = clap::value_parser!(u16).range(6..))]
    pub rtde_port: u16,
    /// Controller version: 3.x is a CB3 (125 Hz), 5.x an e-Series (500 Hz).
    #[arg(long, default_value = "5.11.1.108318", requires = "ur", value_parser = crate::args::ur_version)]
    pub ur_version: [u32; 4],
    /// Fault injection (tests): publish --inject-count corrupt joint states (nan: joint 2 NaN;
    /// out-of-limits: joint 1 at 400°) once the controller's status reports --inject-at-target.
    #[arg(long, value_parser = ["nan", "out-of-limits"])]
    pub inject_state: Option<String>,
    /// The target index at which --inject-state starts.
    #[arg(long, default_value_t = 1)]
    pub inject_at_target: u32,
    /// Corrupt joint states to publish with --inject-state.
    #[arg(long, default_value_t = 50)]
    pub inject_count: u32,
    /// Fault injection (tests): close every RTDE connection this many seconds after start.
    #[arg(long, requires = "ur")]
    pub drop_clients_after_s: Option<f64>,
}

fn rate_hz(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}`: a number"))?;
    if (1.0..=10_000.0).contains(&v) { Ok(v) } else { Err(format!("{v}: 1 … 10000 Hz")) }
}

/// `truepose virtual-robot`: the simulated UR10 (the demo's true geometry plus non-geometric
/// effects) serving joint commands and publishing joint states and ground truth.
pub fn run(args: &VirtualRobotArgs) -> Result<String> {
    pin(args.cpu)?;
    let stop = stop_flag()?;
    let spec = args.truth.load()?;
    let effects = NonGeometric {
        compliance_j2_rad: spec.effects.compliance_j2_rad * args.compliance,
        compliance_j3_rad: spec.effects.compliance_j3_rad * args.compliance,
        thermal_rise_k: args.thermal_k.unwrap_or(spec.effects.thermal_rise_k),
        ..spec.effects
    };
    let start = SVector::<f64, 6>::from_fn(|i, _| args.start_deg[i].to_radians());
    let mut robot = VirtualRobot::new(&spec.robot, &spec.frames(), &spec.errors, effects, start, args.seed)?;
    let bus = Bus::new(&args.bus.domain, "virtual-robot")?;
    let ur_serve = args.ur.then(|| UrServe {
        host: args.host.clone(),
        rtde_port: args.rtde_port,
        version: args.ur_version,
        drop_clients_after_s: args.drop_clients_after_s,
    });
    let mut ur = ur_serve.as_ref().map(|u| UrSide::start(u, &spec.belief())).transpose()?;
    let rate_hz = ur.as_ref().map_or(args.rate_hz, |u| u.rtde.rate_hz());
    let commands = bus.subscriber::<JointCommand>(Service::Command)?;
    let status = bus.subscriber::<truepose_bus::ControllerStatus>(Service::Status)?;
    let (mut at_target, mut injected) = (None::<u32>, 0u32);
    let states = bus.publisher::<JointState>(Service::State)?;
    let truth = bus.publisher::<GroundTruth>(Service::Truth)?;
    let mut log = match &args.truth_log {
        Some(p) => {
            let inputs: Vec<&std::path::Path> = args.truth.truth.iter().map(|p| p.as_path()).collect();
            let p = &truepose_io::check_output(p, &inputs)?;
            let f = std::fs::File::create(p).with_context(|| format!("{}: cannot create", p.display()))?;
            let mut w = std::io::BufWriter::new(f);
            writeln!(w, "stamp_ns,tool_x_mm,tool_y_mm,tool_z_mm,tool_qw,tool_qx,tool_qy,tool_qz")?;
            Some(w)
        }
        None => None,
    };
    eprintln!(
        "virtual-robot: {} (preset {}) on domain `{}` at {rate_hz} Hz{}",
        spec.origin,
        spec.preset,
        args.bus.domain,
        ur_serve.as_ref().map_or(String::new(), |u| format!(
            ", UR {}.{}.{} on {}:{} (dashboard {}, script {})",
            u.version[0],
            u.version[1],
            u.version[2],
            u.host,
            u.rtde_port,
            u.rtde_port - 5,
            u.rtde_port - 2
        ))
    );
    let period = (1e9 / rate_hz) as u64;
    let t0 = now_ns();
    let mut deadline = t0;
    // The arm moves in real time whatever this process's scheduling: each cycle steps it by the
    // time since the last (a cycle late after the process was descheduled steps further), so a
    // state stamped `now` is the arm at `now`. Stepping a fixed period instead made a late
    // process publish states bunched in time, each a period apart in motion: the motion jerked
    // against the stamps, and the tracker, the states and the clock estimate with it.
    let mut stepped = t0;
    let (mut seq, mut cmd_seq) = (0u64, 0u64);
    while !stop.load(Ordering::Relaxed) && within(args.duration_s, t0) {
        deadline += period;
        sleep_until(deadline);
        // Late by more than a period (descheduled): no burst of cycles to catch up.
        // (Not `now`: the timer's usual overshoot would then slow every cycle, 500 Hz to ~470.)
        deadline = deadline.max(now_ns().saturating_sub(period));
        while let Some(c) = commands.try_recv()? {
            if ur.is_some() {
                continue; // a UR takes its commands over RTDE only
            }
            cmd_seq = c.seq;
            if c.flags & JointCommand::STOP != 0 {
                let q = robot.joints();
                robot.command(q);
            } else if c.q_rad.iter().all(|v| v.is_finite()) {
                // In effect the servo's dead time after it was sent (a stamp from the future
                // counts as now): simulated time runs with CLOCK_MONOTONIC from `t0`.
                let sent = c.sent_ns.min(now_ns()).saturating_sub(t0);
                robot.command_sent_at(SVector::from(c.q_rad), sent as f64 * 1e-9);
            }
        }
        let stamp = now_ns();
        // In steps of at most 0.1 s (after a long stop, SIGSTOP: the servo's integration stays
        // stable).
        let mut left = stamp.saturating_sub(stepped) as f64 * 1e-9;
        while left > 0.0 {
            let h = left.min(0.1);
            robot.step(h);
            left -= h;
        }
        stepped = stamp;
        if let Some(u) = ur.as_mut() {
            u.cycle(&mut robot);
        }
        seq += 1;
        let mut state = JointState {
            seq,
            stamp_ns: stamp,
            q_rad: robot.joints().into(),
            qd_rad_s: robot.velocities().into(),
            command_seq: cmd_seq,
        };
        while let Some(st) = status.try_recv()? {
            at_target = Some(st.target_index);
        }
        if let Some(kind) = &args.inject_state
            && at_target.is_some_and(|t| t >= args.inject_at_target)
            && injected < args.inject_count
        {
            injected += 1;
            match kind.as_str() {
                "nan" => state.q_rad[1] = f64::NAN,
                _ => state.q_rad[0] = 400f64.to_radians(),
            }
        }
        states.send(state)?;
        let (m, t) = (robot.tracker_from_marker(), robot.tracker_from_tool());
        let r = nalgebra::UnitQuaternion::from_rotation_matrix(&m.rotation);
        let angle = spec.tracker.noise.angle_factor(truepose_sim::facing_cos(
            &m.translation.vector,
            &r,
            &spec.tracker.marker_normal,
        ));
        let f = spec.tracker.field.spec();
        truth.send(GroundTruth {
            tracker_floor: [
                f.rms_mm,
                f.rms_deg,
                3f64.sqrt() * spec.tracker.noise.position_sigma_mm(m.translation.vector.norm()) * angle,
                3f64.sqrt() * spec.tracker.noise.orientation_sigma_deg * angle,
            ],
            seq,
            stamp_ns: stamp,
            marker_mm: m.translation.vector.into(),
            marker_quaternion: wxyz_of(&m),
            tool_mm: t.translation.vector.into(),
            tool_quaternion: wxyz_of(&t),
        })?;
        if let Some(w) = log.as_mut() {
            let p = t.translation.vector;
            let q = wxyz_of(&t);
            writeln!(w, "{stamp},{:.6},{:.6},{:.6},{:.9},{:.9},{:.9},{:.9}", p.x, p.y, p.z, q[0], q[1], q[2], q[3])?;
        }
    }
    if let Some(mut w) = log {
        w.flush()?;
    }
    let programs = ur.as_ref().map_or(String::new(), |u| {
        format!(", {} servo programs run, {} RTDE packages sent", u.programs_run, u.rtde.sent.load(Ordering::Relaxed))
    });
    let inj = if injected > 0 { format!(", {injected} corrupt joint states injected") } else { String::new() };
    Ok(format!("virtual-robot: stopped after {seq} cycles{programs}{inj}\n"))
}
