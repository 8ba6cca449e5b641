//! `truepose run`: the online controller — calibrated IK on every target plus a bounded
//! correction from tracker feedback, in a fixed-rate loop over a robot link.
//!
//! Every tuning parameter has one default, in `truepose_controller::Config` (or the loop's
//! `RunOptions`); the flags' defaults are taken from there. `--config FILE` reads the same
//! parameters from a TOML file (each key is the flag's name with underscores, units in the
//! name; `config/controller.toml` lists them all); a flag given on the command line wins over
//! the file, the file over the default. `--print-config` prints what is in force.

use crate::args::BusOptions;
use crate::inputs::DOF;
use anyhow::{Context, Result, anyhow, bail};
use clap::parser::ValueSource;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use truepose_bus::{Bus, ControllerStatus, Service, Target, TrackerSample, now_ns};
use truepose_controller::{Config, Controller, IceoryxLink, RobotLink, RtdeLink, RunOptions, UrAddress};
use truepose_ik::{Branch, Solver, UrGeometry};
use truepose_io::calfile::CalibrationFile;
use truepose_model::{Kinematics, Point, Pose};

fn defaults() -> Config {
    Config::default()
}
fn loop_defaults() -> RunOptions<'static> {
    RunOptions::default()
}
fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

/// static: converge at every target; path: follow the targets as a path.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunMode {
    /// Converge at every target (insertion).
    Static,
    /// Follow the targets as a path, correcting continuously.
    Path,
}

/// Point the targets refer to.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunPoint {
    /// The tool centre point T (the cell's tool).
    Tool,
    /// The marker frame R.
    Marker,
}

/// The controller's tuning parameters: flags, and keys of `--config FILE`.
#[derive(clap::Args, Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunParams {
    /// static: converge at every target (insertion); path: follow the targets as a path,
    /// correcting continuously.
    #[arg(long, value_enum, default_value = "static")]
    pub mode: RunMode,
    /// Path mode: speed along the path (mm/s).
    #[arg(long, default_value_t = defaults().path_speed_mm_s)]
    pub path_speed_mm_s: f64,
    /// Path mode: rotation speed along the path (deg/s).
    #[arg(long, default_value_t = defaults().path_speed_deg_s)]
    pub path_speed_deg_s: f64,
    /// Path mode: time constant of the correction filter (ms).
    #[arg(long, default_value_t = ms(defaults().path_tau_ns))]
    pub path_tau_ms: f64,
    /// No joint state for this long stops the program (ms).
    #[arg(long, default_value_t = ms(defaults().robot_timeout_ns))]
    pub robot_timeout_ms: f64,
    /// Largest joint speed commanded (deg/s); the joint step per cycle is this over the rate.
    #[arg(long, default_value_t = defaults().max_joint_speed_rad_s.to_degrees().round())]
    pub max_joint_speed_deg_s: f64,
    /// Loop rate (Hz): 125, 500 or 1000 (a UR sets its own).
    #[arg(long, default_value_t = loop_defaults().rate_hz)]
    pub rate_hz: f64,
    /// Calibrated model only, no tracker feedback.
    #[arg(long)]
    pub no_feedback: bool,
    /// Feedback if the tracker delivers: a lost tracker freezes the correction and the program
    /// goes on (exit status 3 when targets went unrefined) instead of faulting.
    #[arg(long, conflicts_with = "no_feedback")]
    pub feedback_optional: bool,
    /// With feedback, wait this long before the start for a valid tracker sample (ms); none is a
    /// fault, and the robot is not moved.
    #[arg(long, default_value_t = ms(defaults().tracker_wait_ns))]
    pub tracker_wait_ms: f64,
    /// A static target (or the path) that gets no accepted tracker sample for this long faults (ms).
    #[arg(long, default_value_t = ms(defaults().measure_timeout_ns))]
    pub measure_timeout_ms: f64,
    /// Correction rounds per target, at most.
    #[arg(long, default_value_t = defaults().max_rounds)]
    pub rounds: u32,
    /// Tracker samples averaged per round.
    #[arg(long, default_value_t = defaults().samples_per_round)]
    pub samples: u32,
    /// Largest correction, translation (mm).
    #[arg(long, default_value_t = defaults().clamp_mm)]
    pub clamp_mm: f64,
    /// Largest correction, rotation (deg).
    #[arg(long, default_value_t = defaults().clamp_deg)]
    pub clamp_deg: f64,
    /// Samples older than this are not used (ms); the tracker counts as stale after 3×.
    #[arg(long, default_value_t = ms(defaults().max_sample_age_ns))]
    pub max_sample_age_ms: f64,
    /// Spin this long before each cycle's deadline instead of sleeping, taking the inputs as
    /// they arrive (µs, at most 80% of the cycle; burns CPU, cuts jitter and the cycle's latency).
    #[arg(long, default_value_t = loop_defaults().spin_us)]
    pub spin_us: u64,
    /// Never sleep: poll the inputs the whole cycle, at normal priority (nice −20) until the
    /// --spin-us window and at the real-time priority in it (burns the CPU; keeps its caches
    /// and TLB warm and the wake-up latency out of the cycle).
    #[arg(long)]
    pub busy_poll: bool,
    /// Real-time hardening: mlockall, SCHED_FIFO at this priority (reported when refused).
    #[arg(long)]
    pub rt_priority: Option<i32>,
    /// Pin the loop to this CPU (with --rt-priority).
    #[arg(long)]
    pub rt_cpu: Option<usize>,
    /// Room for a streamed program (targets; allocated before the loop starts).
    #[arg(long, default_value_t = truepose_controller::config::DEFAULT_PROGRAM_CAPACITY)]
    pub program_capacity: usize,
}

/// `--config FILE`: any subset of [`RunParams`]' keys.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ParamsFile {
    mode: Option<RunMode>,
    path_speed_mm_s: Option<f64>,
    path_speed_deg_s: Option<f64>,
    path_tau_ms: Option<f64>,
    robot_timeout_ms: Option<f64>,
    max_joint_speed_deg_s: Option<f64>,
    rate_hz: Option<f64>,
    no_feedback: Option<bool>,
    feedback_optional: Option<bool>,
    tracker_wait_ms: Option<f64>,
    measure_timeout_ms: Option<f64>,
    rounds: Option<u32>,
    samples: Option<u32>,
    clamp_mm: Option<f64>,
    clamp_deg: Option<f64>,
    max_sample_age_ms: Option<f64>,
    spin_us: Option<u64>,
    busy_poll: Option<bool>,
    rt_priority: Option<i32>,
    rt_cpu: Option<usize>,
    program_capacity: Option<usize>,
}

impl RunParams {
    /// The file's values where the command line did not give the flag (`matches`: the `run`
    /// subcommand's; `None` takes every flag as given).
    fn merge_file(&mut self, path: &std::path::Path, matches: Option<&clap::ArgMatches>) -> Result<()> {
        let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
        let f: ParamsFile = toml::from_str(&text).map_err(|e| anyhow!("{}: {e}", path.display()))?;
        let from_file = |id: &str| matches.is_some_and(|m| m.value_source(id) != Some(ValueSource::CommandLine));
        macro_rules! take {
            ($($field:ident),*) => {$(
                if let Some(v) = f.$field && from_file(stringify!($field)) {
                    self.$field = v;
                }
            )*};
        }
        take!(
            mode,
            path_speed_mm_s,
            path_speed_deg_s,
            path_tau_ms,
            robot_timeout_ms,
            max_joint_speed_deg_s,
            rate_hz,
            no_feedback,
            feedback_optional,
            tracker_wait_ms,
            measure_timeout_ms,
            rounds,
            samples,
            clamp_mm,
            clamp_deg,
            max_sample_age_ms,
            spin_us,
            busy_poll,
            program_capacity
        );
        for (v, id, file) in [(&mut self.rt_priority, "rt_priority", f.rt_priority)] {
            if file.is_some() && from_file(id) {
                *v = file;
            }
        }
        if f.rt_cpu.is_some() && from_file("rt_cpu") {
            self.rt_cpu = f.rt_cpu;
        }
        Ok(())
    }

    /// Range checks, naming the flag (and the file key, which is the same name).
    fn validate(&self) -> Result<()> {
        if !(1.0..=1000.0).contains(&self.rate_hz) {
            bail!("--rate-hz {}: 1 … 1000 Hz (the robot's rate: 125, 500 or 1000)", self.rate_hz);
        }
        for (name, v) in [
            ("--path-speed-mm-s", self.path_speed_mm_s),
            ("--path-speed-deg-s", self.path_speed_deg_s),
            ("--path-tau-ms", self.path_tau_ms),
            ("--robot-timeout-ms", self.robot_timeout_ms),
            ("--max-sample-age-ms", self.max_sample_age_ms),
            ("--max-joint-speed-deg-s", self.max_joint_speed_deg_s),
            ("--tracker-wait-ms", self.tracker_wait_ms),
            ("--measure-timeout-ms", self.measure_timeout_ms),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                bail!("{name} {v}: must be positive");
            }
        }
        for (name, v) in [("--clamp-mm", self.clamp_mm), ("--clamp-deg", self.clamp_deg)] {
            if !(v >= 0.0 && v.is_finite()) {
                bail!("{name} {v}: must be finite and not negative");
            }
        }
        if self.no_feedback && self.feedback_optional {
            bail!("--no-feedback and --feedback-optional: choose one");
        }
        Ok(())
    }

    /// The controller's settings (the loop rate sets the joint step later).
    pub fn config(&self) -> Config {
        Config {
            mode: match self.mode {
                RunMode::Static => truepose_controller::Mode::Static,
                RunMode::Path => truepose_controller::Mode::Path,
            },
            path_speed_mm_s: self.path_speed_mm_s,
            path_speed_deg_s: self.path_speed_deg_s,
            path_tau_ns: (self.path_tau_ms * 1e6) as u64,
            robot_timeout_ns: (self.robot_timeout_ms * 1e6) as u64,
            feedback: !self.no_feedback,
            feedback_required: !self.feedback_optional,
            tracker_wait_ns: (self.tracker_wait_ms * 1e6) as u64,
            measure_timeout_ns: (self.measure_timeout_ms * 1e6) as u64,
            max_rounds: self.rounds.max(1),
            samples_per_round: self.samples.max(1),
            clamp_mm: self.clamp_mm,
            clamp_deg: self.clamp_deg,
            max_sample_age_ns: (self.max_sample_age_ms * 1e6) as u64,
            max_joint_speed_rad_s: self.max_joint_speed_deg_s.to_radians(),
            ..Config::default()
        }
    }
}

/// The online controller: calibrated IK plus tracker feedback, at the robot's rate.
#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    #[command(flatten)]
    pub bus: BusOptions,
    /// Calibration file.
    #[arg(long, required_unless_present = "print_config")]
    pub calibration: Option<PathBuf>,
    /// Program: targets CSV (x_mm,y_mm,z_mm,qw,qx,qy,qz) in the tracker frame.
    #[arg(long, required_unless_present_any = ["program_service", "print_config"], conflicts_with = "program_service")]
    pub program: Option<PathBuf>,
    /// Take the program from the targets service instead (streamed by `truepose send-program`).
    #[arg(long)]
    pub program_service: bool,
    /// The robot: a UR controller at ur://HOST[:RTDE_PORT] (RTDE, dashboard, servo program);
    /// the bus (`virtual-robot` on --domain) when absent.
    #[arg(long, value_parser = crate::args::ur_address)]
    pub robot: Option<UrAddress>,
    /// Point the targets refer to.
    #[arg(long, value_enum, default_value = "tool")]
    pub point: RunPoint,
    /// IK branch (left|right,up|down,noflip|flip); the robot's current one when absent.
    #[arg(long, value_parser = crate::args::branch)]
    pub branch: Option<Branch>,
    /// No progress line per target on standard error.
    #[arg(long)]
    pub quiet: bool,
    /// Write the run report (per target, latency percentiles) as JSON.
    #[arg(long)]
    pub report_json: Option<PathBuf>,
    /// Write an HdrHistogram interval log (1 s intervals: compute, exposure→command; ns).
    #[arg(long)]
    pub hdr_log: Option<PathBuf>,
    /// Controller parameters from a TOML file (config/controller.toml lists every key); flags
    /// given on the command line win.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the parameters in force (as a --config file) and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Fault injection for tests of the command guard: corrupt the first command for target N
    /// (`non-finite@N`, `out-of-limits@N`, `step@N`); the guard refuses it and the run faults.
    #[arg(long, hide = true, value_parser = inject)]
    pub inject_command: Option<truepose_controller::Inject>,
    #[command(flatten)]
    pub params: RunParams,
}

fn inject(s: &str) -> Result<truepose_controller::Inject, String> {
    let err = || format!("`{s}`: KIND@TARGET with KIND non-finite, out-of-limits or step");
    let (kind, target) = s.split_once('@').ok_or_else(err)?;
    Ok(truepose_controller::Inject {
        kind: truepose_controller::InjectKind::parse(kind).ok_or_else(err)?,
        target: target.parse().map_err(|_| err())?,
    })
}

/// Wait this long for the robot's first state (s).
const CONNECT_TIMEOUT_S: f64 = 10.0;

/// The robot link `run` uses: the one line per link type.
fn open_link(robot: Option<&UrAddress>, bus: &Bus) -> Result<Box<dyn RobotLink>> {
    Ok(match robot {
        Some(addr) => Box::new(
            RtdeLink::connect(addr, std::time::Duration::from_secs_f64(CONNECT_TIMEOUT_S))
                .map_err(|e| anyhow!("{}: {e}", addr.rtde()))?,
        ),
        None => Box::new(IceoryxLink::new(bus)?),
    })
}

/// One controller per cell: the domain's command service has one publisher, and whoever holds
/// it is the cell's controller (`run` over either link, `collect`). A second one is refused here,
/// before anything moves; the first is undisturbed.
pub fn claim_domain(bus: &Bus) -> Result<truepose_bus::Publisher<truepose_bus::JointCommand>> {
    Ok(bus.publisher::<truepose_bus::JointCommand>(Service::Command)?)
}

/// `truepose run`; `matches` are the `run` subcommand's (to tell flags from defaults). Returns the
/// summary and the exit status ([`truepose_controller::Outcome::exit_code`]; 1 as well when the
/// run could not write what it was asked to).
pub fn run(args: &RunArgs, matches: Option<&clap::ArgMatches>) -> Result<(String, u8)> {
    let mut params = args.params.clone();
    if let Some(p) = &args.config {
        params.merge_file(p, matches)?;
    }
    if let Err(e) = params.validate() {
        // A value from the file: name the file, the line and the key.
        let msg = e.to_string();
        let key = msg.split_whitespace().next().unwrap_or("").trim_start_matches("--").replace('-', "_");
        let on_command_line = matches.is_some_and(|m| m.value_source(&key) == Some(ValueSource::CommandLine));
        if let Some(p) = &args.config
            && !on_command_line
            && let Ok(text) = std::fs::read_to_string(p)
            && let Some(line) = truepose_model::tomlfile::line_of_key(&text, "", 1, &key)
        {
            bail!("{}: line {line}: `{key}`: {msg}", p.display());
        }
        return Err(e);
    }
    if args.print_config {
        return Ok((toml::to_string(&params)?, 0));
    }
    let calibration = args.calibration.as_ref().ok_or_else(|| anyhow!("--calibration is required"))?;
    // Outputs checked before anything moves: never an input, never anything but a regular file.
    let inputs: Vec<&std::path::Path> = [Some(calibration), args.program.as_ref(), args.config.as_ref()]
        .into_iter()
        .flatten()
        .map(|p| p.as_path())
        .collect();
    let outs: Vec<&std::path::Path> =
        [args.report_json.as_ref(), args.hdr_log.as_ref()].into_iter().flatten().map(|p| p.as_path()).collect();
    let mut resolved = truepose_io::check_outputs(&outs, &inputs)?.into_iter();
    let report_json = args.report_json.as_ref().and_then(|_| resolved.next());
    let hdr_log = args.hdr_log.as_ref().and_then(|_| resolved.next());
    let stop = crate::process::stop_flag()?;
    let cal = CalibrationFile::load(calibration)?;
    if let Some(w) = cal.poor_fit_warning(calibration) {
        eprintln!("{w}");
    }
    let model: Kinematics<DOF> = cal.model().map_err(|e| anyhow!("{}: {e}", calibration.display()))?;
    let program: Option<Vec<Pose>> = match &args.program {
        Some(p) => Some(truepose_io::read_poses(p)?.into_iter().map(|(p, _)| p).collect()),
        None => None,
    };
    let point = match args.point {
        RunPoint::Tool => Point::Tool,
        RunPoint::Marker => Point::Marker,
    };
    let solver = Solver::new(&model, point, UrGeometry::from_robot(&cal.robot_description));
    let marker_from_point = match point {
        Point::Tool => model.flange_from_marker().inverse() * model.flange_from_tool(),
        Point::Marker => Pose::identity(),
        Point::Flange => model.flange_from_marker().inverse(),
    };
    let domain = &args.bus.domain;
    let bus = Bus::new(domain, "controller")?;
    // Over the bus the link itself holds the command service; over RTDE the domain is claimed
    // the same way (and the UR refuses a second client of its input registers).
    let _claim = if args.robot.is_some() { Some(claim_domain(&bus)?) } else { None };
    let mut link = open_link(args.robot.as_ref(), &bus)?;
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
        if crate::process::elapsed_s(t0) > CONNECT_TIMEOUT_S {
            let from = args.robot.as_ref().map_or(format!("on domain `{domain}`"), |a| format!("at {}", a.rtde()));
            bail!("no joint state from the robot {from} within {CONNECT_TIMEOUT_S} s");
        }
    }
    // A robot that paces the loop sets its rate (125 Hz on a CB3, 500 Hz on an e-Series), and the
    // joint step per cycle follows from the speed limit.
    let rate_hz = match link.stats().period_ns {
        p if link.paces() && p > 0 => 1e9 / p as f64,
        _ => params.rate_hz,
    };
    // The spin runs at the loop's priority: the kernel's real-time throttling (95% by default)
    // and everything else on that CPU need the rest of the cycle.
    let cycle_us = 1e6 / rate_hz;
    if params.spin_us as f64 > 0.8 * cycle_us {
        bail!("--spin-us {}: at most 80% of the {cycle_us:.0} µs cycle ({:.0} µs)", params.spin_us, 0.8 * cycle_us);
    }
    let config = params.config().for_rate(rate_hz);
    let mut ctl = match &program {
        Some(p) => Controller::new(config, solver, args.branch, p, marker_from_point),
        None => Controller::streaming(config, solver, args.branch, params.program_capacity, marker_from_point),
    };
    let mut hardening = String::new();
    if let Some(prio) = params.rt_priority {
        for line in truepose_controller::harden(prio, params.rt_cpu) {
            hardening.push_str(&format!("  real-time: {line}\n"));
        }
    }
    let opts = RunOptions {
        rate_hz,
        spin_us: params.spin_us,
        busy: params.busy_poll,
        hdr_log: hdr_log.as_deref(),
        progress: !args.quiet,
        rt_cpu: params.rt_priority.and(params.rt_cpu),
        guard: None,
        inject: args.inject_command,
    };
    let ports = truepose_controller::Ports {
        link: link.as_mut(),
        bus: &bus,
        tracker: &tracker,
        targets: targets.as_ref(),
        status: &status_out,
        stop: &stop,
    };
    let report = truepose_controller::run(&mut ctl, ports, &opts);
    if let Some(p) = &report_json {
        truepose_io::write_atomic(p, (serde_json::to_string_pretty(&report)? + "\n").as_bytes())
            .with_context(|| format!("{}: cannot write", p.display()))?;
    }
    let code = match report.outcome.exit_code {
        0 if !report.problems.is_empty() => 1,
        c => c,
    };
    Ok((summary(&report, ctl.program_len(), hardening), code))
}

fn summary(report: &truepose_controller::RunReport, program_len: usize, hardening: String) -> String {
    let converged = report.targets.iter().filter(|t| t.converged).count();
    let mut s = hardening;
    s.push_str(&format!(
        "truepose run: {} — {} of {} targets done ({} converged), {} cycles, {} overruns, telemetry dropped {}\n",
        report.outcome.message,
        report.targets.len(),
        program_len,
        converged,
        report.cycles,
        report.overruns,
        report.telemetry_dropped
    ));
    if let Some(last) = report.targets.last() {
        s.push_str(&format!("  targets done: 0 … {} (exit status {})\n", last.index, report.outcome.exit_code));
    }
    if let Some(b) = &report.branch {
        s.push_str(&format!("  IK branch: {b}\n"));
    }
    let refused = report.rejections.total();
    if refused > 0 {
        let list = |m: &std::collections::BTreeMap<String, u64>| {
            m.iter().filter(|(_, n)| **n > 0).map(|(k, n)| format!("{k} {n}")).collect::<Vec<_>>().join(", ")
        };
        s.push_str(&format!(
            "  inputs refused: tracker samples [{}], joint states [{}]\n",
            list(&report.rejections.tracker_sample),
            list(&report.rejections.joint_state)
        ));
    }
    for p in &report.problems {
        s.push_str(&format!("  problem: {p}\n"));
    }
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
    s
}
