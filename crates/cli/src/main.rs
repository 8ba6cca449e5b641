//! `truepose`: calibrate a robot against an optical tracker and predict with the calibration.

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;
use truepose_cli::commands::{self, CalibrateArgs, SimulateArgs};
use truepose_cli::compensate::{CompensateArgs, TargetFrame, TargetPoint};

#[derive(Parser, Debug)]
#[command(name = "truepose", version, about = "Makes an industrial robot reach the pose it was told to reach.")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Identify the error model from a measurement file and write a calibration file.
    Calibrate {
        /// Robot description (TOML), e.g. config/robots/ur10.toml.
        #[arg(long)]
        robot: PathBuf,
        /// Cell description (TOML), e.g. config/cells/paper.toml.
        #[arg(long)]
        cell: PathBuf,
        /// Measurement file (CSV: q1_deg..q6_deg,x_mm,y_mm,z_mm[,qw,qx,qy,qz]).
        #[arg(long)]
        data: PathBuf,
        /// Calibration file to write (JSON), atomically.
        #[arg(long)]
        out: PathBuf,
        /// Plain least squares: no Huber loss, no outlier exclusion.
        #[arg(long)]
        no_robust: bool,
    },
    /// Marker poses in the tracker frame for each row of a joints file.
    Predict {
        /// Calibration file.
        #[arg(long)]
        calibration: PathBuf,
        /// Joints file (CSV: q1_deg..q6_deg or q1_rad..q6_rad).
        #[arg(long)]
        joints: PathBuf,
        /// Output CSV (x_mm,y_mm,z_mm,qw,qx,qy,qz); standard output when absent.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Joints from the calibrated model for every target of an offline program.
    Compensate {
        /// Calibration file.
        #[arg(long)]
        calibration: PathBuf,
        /// Targets (CSV: x_mm,y_mm,z_mm,qw,qx,qy,qz).
        #[arg(long)]
        targets: PathBuf,
        /// Output joints CSV (q1_deg..q6_deg, nominal deviation, status), written atomically.
        #[arg(long)]
        out: PathBuf,
        /// Frame the targets are given in.
        #[arg(long, value_enum, default_value = "tracker")]
        frame: TargetFrame,
        /// Point the targets refer to.
        #[arg(long, value_enum, default_value = "marker")]
        point: TargetPoint,
        /// IK branch as shoulder,elbow,wrist: left|right,up|down,noflip|flip; automatic when absent.
        #[arg(long)]
        branch: Option<String>,
        /// Write the output even if some targets fail (their rows carry the reason, no joints).
        #[arg(long)]
        keep_going: bool,
    },
    /// The simulated UR10 as its own process: serves joint commands, publishes joint states and ground truth.
    VirtualRobot {
        #[command(flatten)]
        bus: BusOptions,
        /// Seed of the repeatability noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Joint-state rate (Hz).
        #[arg(long, default_value_t = 500.0)]
        rate_hz: f64,
        /// Start joints q1..q6 (deg), comma-separated.
        #[arg(long, default_value = "11.46,-74.48,85.94,-103.13,-89.95,0")]
        start_deg: String,
        /// Scale of the gravity compliance (1 = about 0.3 mm at reach; 0 = none).
        #[arg(long, default_value_t = 1.0)]
        compliance: f64,
        /// Final temperature rise of the links (K).
        #[arg(long, default_value_t = 4.0)]
        thermal_k: f64,
        /// Write the ground truth (tool pose per cycle) to this CSV, for tests.
        #[arg(long)]
        truth_log: Option<PathBuf>,
        /// Stop after this many seconds (0: on SIGINT/SIGTERM).
        #[arg(long, default_value_t = 0.0)]
        duration_s: f64,
        /// Pin the process to this CPU.
        #[arg(long)]
        cpu: Option<usize>,
        /// Also be a Universal Robots controller: RTDE, dashboard and script ports; commands then
        /// come over RTDE (truepose's servo program) instead of the bus.
        #[arg(long)]
        ur: bool,
        /// Address the UR servers bind to.
        #[arg(long, default_value = "127.0.0.1", requires = "ur")]
        host: String,
        /// RTDE port; the dashboard is RTDE − 5 and the script ports RTDE − 3 … − 1, as on a real
        /// controller (30004: 29999, 30001–30003).
        #[arg(long, default_value_t = 30004, requires = "ur")]
        rtde_port: u16,
        /// Controller version: 3.x is a CB3 (125 Hz), 5.x an e-Series (500 Hz).
        #[arg(long, default_value = "5.11.1.108318", requires = "ur")]
        ur_version: String,
        /// Fault injection (tests): close every RTDE connection this many seconds after start.
        #[arg(long, requires = "ur")]
        drop_clients_after_s: Option<f64>,
    },
    /// The simulated tracker as its own process: publishes marker samples of the virtual cell.
    TrackerSim {
        #[command(flatten)]
        bus: BusOptions,
        /// Seed of the noise.
        #[arg(long, default_value_t = 2)]
        seed: u64,
        /// Sample rate (Hz, up to 1000).
        #[arg(long, default_value_t = 40.0)]
        rate_hz: f64,
        /// Exposure-to-publish latency (ms).
        #[arg(long, default_value_t = 3.0)]
        latency_ms: f64,
        /// Probability of an occluded sample.
        #[arg(long, default_value_t = 0.01)]
        dropout: f64,
        /// Orientation noise, 1σ per axis (deg).
        #[arg(long, default_value_t = 0.01)]
        orientation_sigma_deg: f64,
        /// Fault injection: after this many seconds keep publishing one old sample.
        #[arg(long)]
        freeze_after_s: Option<f64>,
        /// Fault injection: at this time add --outlier-mm to --outlier-count samples.
        #[arg(long)]
        outlier_at_s: Option<f64>,
        /// Size of the outlier burst (mm).
        #[arg(long, default_value_t = 5.0)]
        outlier_mm: f64,
        /// Samples in the outlier burst.
        #[arg(long, default_value_t = 20)]
        outlier_count: u32,
        /// Stop after this many seconds (0: on SIGINT/SIGTERM).
        #[arg(long, default_value_t = 0.0)]
        duration_s: f64,
        /// Pin the process to this CPU.
        #[arg(long)]
        cpu: Option<usize>,
        /// Serve the samples as an OptiTrack NatNet stream instead of publishing them on the bus
        /// (read them with `tracker-bridge`).
        #[arg(long)]
        natnet: bool,
        /// NatNet command address (Motive: port 1510).
        #[arg(long, default_value = "127.0.0.1:1510", requires = "natnet")]
        natnet_addr: String,
        /// NatNet stream version: 3.0, 3.1, 4.0, 4.1, 4.2.
        #[arg(long, default_value = "4.1", requires = "natnet")]
        natnet_version: String,
        /// Stream to a multicast group GROUP:PORT (e.g. 239.255.42.99:1511) instead of unicast.
        #[arg(long, requires = "natnet")]
        multicast: Option<String>,
        /// Interface address for multicast.
        #[arg(long, default_value = "127.0.0.1")]
        iface: String,
    },
    /// Read the marker from an OptiTrack NatNet stream and publish it on the bus as tracker samples.
    TrackerBridge {
        #[command(flatten)]
        bus: BusOptions,
        /// The NatNet server: HOST[:PORT] of its command socket (Motive: port 1510).
        #[arg(long)]
        natnet: String,
        /// Receive from a multicast group GROUP:PORT (e.g. 239.255.42.99:1511) instead of unicast.
        #[arg(long)]
        multicast: Option<String>,
        /// Interface address for multicast.
        #[arg(long, default_value = "127.0.0.1")]
        iface: String,
        /// Cell file whose [natnet] table maps the stream (rigid body id, frame); the demo cell when absent.
        #[arg(long)]
        cell: Option<PathBuf>,
        /// Stop after this many seconds (0: on SIGINT/SIGTERM).
        #[arg(long, default_value_t = 0.0)]
        duration_s: f64,
    },
    /// Automated data collection: drive the robot through planned poses, average the tracker at
    /// each, append every row to the measurement file (flushed and fsynced).
    Collect {
        #[command(flatten)]
        bus: BusOptions,
        /// The robot: a UR controller at ur://HOST[:RTDE_PORT].
        #[arg(long)]
        robot: String,
        /// Poses to collect (in total, with --resume).
        #[arg(long)]
        poses: usize,
        /// Measurement file (CSV: q1_deg..q6_deg,x_mm,y_mm,z_mm,qw,qx,qy,qz).
        #[arg(long)]
        out: PathBuf,
        /// Continue an interrupted collection of the same plan (same --seed and --poses).
        #[arg(long)]
        resume: bool,
        /// Robot description for planning (TOML); the built-in UR10 when absent.
        #[arg(long)]
        description: Option<PathBuf>,
        /// Cell description (TOML); the demo cell when absent.
        #[arg(long)]
        cell: Option<PathBuf>,
        /// Seed of the plan.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Tracker samples averaged per pose.
        #[arg(long, default_value_t = 100)]
        samples: usize,
        /// Largest joint speed while moving (deg/s).
        #[arg(long, default_value_t = 60.0)]
        speed_deg_s: f64,
    },
    /// Stream a program (targets CSV) to a controller started with `run --program-service`.
    SendProgram {
        #[command(flatten)]
        bus: BusOptions,
        /// Targets CSV (x_mm,y_mm,z_mm,qw,qx,qy,qz) in the tracker frame.
        #[arg(long)]
        program: PathBuf,
        /// Wait this long for the controller (s).
        #[arg(long, default_value_t = 10.0)]
        timeout_s: f64,
    },
    /// The online controller: calibrated IK plus tracker feedback, at the robot's rate.
    Run {
        #[command(flatten)]
        bus: BusOptions,
        /// Calibration file.
        #[arg(long)]
        calibration: PathBuf,
        /// Program: targets CSV (x_mm,y_mm,z_mm,qw,qx,qy,qz) in the tracker frame.
        #[arg(long, required_unless_present = "program_service", conflicts_with = "program_service")]
        program: Option<PathBuf>,
        /// Take the program from the targets service instead (streamed by `truepose send-program`).
        #[arg(long)]
        program_service: bool,
        /// Room for a streamed program (targets; allocated before the loop starts).
        #[arg(long, default_value_t = 100_000)]
        program_capacity: usize,
        /// static: converge at every target (insertion); path: follow the targets as a path,
        /// correcting continuously.
        #[arg(long, value_enum, default_value = "static")]
        mode: RunMode,
        /// Path mode: speed along the path (mm/s).
        #[arg(long, default_value_t = 20.0)]
        path_speed_mm_s: f64,
        /// Path mode: rotation speed along the path (deg/s).
        #[arg(long, default_value_t = 5.0)]
        path_speed_deg_s: f64,
        /// Path mode: time constant of the correction filter (ms).
        #[arg(long, default_value_t = 200.0)]
        path_tau_ms: f64,
        /// No joint state for this long stops the program (ms).
        #[arg(long, default_value_t = 100.0)]
        robot_timeout_ms: f64,
        /// Largest joint speed commanded (deg/s); the joint step per cycle is this over the rate.
        #[arg(long, default_value_t = 115.0)]
        max_joint_speed_deg_s: f64,
        /// No progress line per target on standard error.
        #[arg(long)]
        quiet: bool,
        /// The robot: a UR controller at ur://HOST[:RTDE_PORT] (RTDE, dashboard, servo program);
        /// the bus (`virtual-robot` on --domain) when absent.
        #[arg(long)]
        robot: Option<String>,
        /// Point the targets refer to.
        #[arg(long, value_enum, default_value = "tool")]
        point: TargetPoint,
        /// IK branch (left|right,up|down,noflip|flip); the robot's current one when absent.
        #[arg(long)]
        branch: Option<String>,
        /// Loop rate (Hz): 125, 500 or 1000.
        #[arg(long, default_value_t = 500.0)]
        rate_hz: f64,
        /// Calibrated model only, no tracker feedback.
        #[arg(long)]
        no_feedback: bool,
        /// Correction rounds per target, at most.
        #[arg(long, default_value_t = 5)]
        rounds: u32,
        /// Tracker samples averaged per round.
        #[arg(long, default_value_t = 100)]
        samples: u32,
        /// Largest correction, translation (mm).
        #[arg(long, default_value_t = 2.0)]
        clamp_mm: f64,
        /// Largest correction, rotation (deg).
        #[arg(long, default_value_t = 0.5)]
        clamp_deg: f64,
        /// Samples older than this are not used (ms); the tracker counts as stale after 3×.
        #[arg(long, default_value_t = 100.0)]
        max_sample_age_ms: f64,
        /// Write the run report (per target, latency percentiles) as JSON.
        #[arg(long)]
        report_json: Option<PathBuf>,
        /// Spin this long before each cycle's deadline instead of sleeping, taking the inputs as
        /// they arrive (µs, at most 80% of the cycle; burns CPU, cuts jitter and the cycle's latency).
        #[arg(long, default_value_t = 0)]
        spin_us: u64,
        /// Never sleep: poll the inputs the whole cycle, at normal priority (nice −20) until the
        /// --spin-us window and at the real-time priority in it (burns the CPU; keeps its caches
        /// and TLB warm and the wake-up latency out of the cycle).
        #[arg(long)]
        busy_poll: bool,
        /// Real-time hardening: mlockall, SCHED_FIFO at this priority (reported when refused).
        #[arg(long)]
        rt_priority: Option<i32>,
        /// Pin the loop to this CPU (with --rt-priority).
        #[arg(long)]
        rt_cpu: Option<usize>,
        /// Write an HdrHistogram interval log (1 s intervals: compute, exposure→command; ns).
        #[arg(long)]
        hdr_log: Option<PathBuf>,
    },
    /// Simulation studies on the virtual cell.
    Simulate {
        #[command(subcommand)]
        scenario: Scenario,
    },
    /// The whole pipeline on the virtual UR10 cell, through real files.
    Demo {
        /// Directory for the demo's files.
        #[arg(long, default_value = "truepose-demo")]
        dir: PathBuf,
        /// Seed of the virtual cell.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Calibration poses.
        #[arg(long, default_value_t = 30)]
        poses: usize,
        /// Skip the online step (the three processes over shared memory).
        #[arg(long)]
        skip_online: bool,
    },
}

#[derive(clap::ValueEnum, Debug, Clone, Copy)]
enum RunMode {
    Static,
    Path,
}

/// `HOST[:PORT]` resolved to one address.
fn parse_addr(s: &str, default_port: u16, flag: &str) -> anyhow::Result<std::net::SocketAddr> {
    use std::net::ToSocketAddrs;
    let with_port = if s.rsplit_once(':').is_some_and(|(_, p)| p.parse::<u16>().is_ok()) {
        s.to_owned()
    } else {
        format!("{s}:{default_port}")
    };
    with_port
        .to_socket_addrs()
        .map_err(|e| anyhow::anyhow!("{flag} `{s}`: {e}"))?
        .next()
        .ok_or_else(|| anyhow::anyhow!("{flag} `{s}`: no address"))
}

/// `--multicast GROUP:PORT` with `--iface ADDR`.
fn parse_multicast(
    m: Option<&str>,
    iface: &str,
) -> anyhow::Result<Option<(std::net::Ipv4Addr, u16, std::net::Ipv4Addr)>> {
    let Some(m) = m else { return Ok(None) };
    let a: std::net::SocketAddrV4 = m.parse().map_err(|_| anyhow::anyhow!("--multicast `{m}`: expected GROUP:PORT"))?;
    if !a.ip().is_multicast() {
        anyhow::bail!("--multicast `{m}`: {} is not a multicast group", a.ip());
    }
    let i: std::net::Ipv4Addr =
        iface.parse().map_err(|_| anyhow::anyhow!("--iface `{iface}`: expected an IPv4 address"))?;
    Ok(Some((*a.ip(), a.port(), i)))
}

/// Pins the process to `cpu` (the simulators, to keep a CPU for the controller).
fn pin(cpu: Option<usize>) -> anyhow::Result<()> {
    if let Some(c) = cpu {
        truepose_controller::runner::pin_to_cpu(c).map_err(|e| anyhow::anyhow!("--cpu {c}: {e}"))?;
    }
    Ok(())
}

#[derive(clap::Args, Debug, Clone)]
struct BusOptions {
    /// Bus domain: processes of one cell share it; different domains never see each other.
    #[arg(long, default_value = "truepose")]
    domain: String,
}

#[derive(clap::Args, Debug, Clone)]
struct SimOptions {
    /// Seed (the first one with --seeds).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Run this many seeds and report the mean and 95th percentile of the held-out error.
    #[arg(long, default_value_t = 1)]
    seeds: usize,
    /// Calibration poses.
    #[arg(long, default_value_t = 30)]
    poses: usize,
    /// Tracker noise: none, uniform:POS_MM,ROT_DEG (half-widths) or gaussian:POS_MM,ROT_DEG (σ).
    #[arg(long, default_value = "uniform:0.1,0.1")]
    noise: String,
    /// Machine-readable JSON instead of tables.
    #[arg(long)]
    json: bool,
    /// Also write the simulated measurement file (single seed only).
    #[arg(long)]
    save_data: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
enum Scenario {
    /// The paper's study: 36-parameter UR10, injected errors, 30 poses, uniform noise.
    Paper(SimOptions),
    /// Tilted parallel axes, fitted with the complete and with the paper's model.
    Tilt {
        #[command(flatten)]
        options: SimOptions,
        /// Hayati tilt of joint 3 (deg).
        #[arg(long, default_value_t = 0.2, allow_negative_numbers = true)]
        beta3_deg: f64,
        /// Hayati tilt of joint 4 (deg).
        #[arg(long, default_value_t = -0.12, allow_negative_numbers = true)]
        beta4_deg: f64,
    },
    /// Multi-hole insertion with nominal and with calibrated joints.
    MultiHole {
        /// First seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Seeds to run.
        #[arg(long, default_value_t = 5)]
        seeds: usize,
        /// Calibration poses.
        #[arg(long, default_value_t = 30)]
        poses: usize,
        /// Rows of holes.
        #[arg(long, default_value_t = 4)]
        rows: usize,
        /// Columns of holes.
        #[arg(long, default_value_t = 5)]
        cols: usize,
        /// Radial clearance (mm).
        #[arg(long, default_value_t = 0.2)]
        clearance_mm: f64,
        /// Machine-readable JSON.
        #[arg(long)]
        json: bool,
    },
}

fn sim_args(o: &SimOptions) -> anyhow::Result<SimulateArgs> {
    if o.seeds == 0 {
        anyhow::bail!("--seeds must be at least 1");
    }
    Ok(SimulateArgs {
        seed: o.seed,
        seeds: o.seeds,
        poses: o.poses,
        noise: truepose_sim::NoiseModel::parse(&o.noise).map_err(|e| anyhow::anyhow!("--noise: {e}"))?,
        json: o.json,
        save_data: o.save_data.clone(),
    })
}

/// `--branch shoulder,elbow,wrist`.
fn parse_branch(branch: Option<String>) -> anyhow::Result<Option<truepose_ik::Branch>> {
    branch
        .map(|b| {
            truepose_ik::Branch::parse(&b).ok_or_else(|| {
                anyhow::anyhow!("--branch `{b}`: expected shoulder,elbow,wrist as left|right,up|down,noflip|flip")
            })
        })
        .transpose()
}

fn run(cli: Cli) -> anyhow::Result<String> {
    match cli.command {
        Command::Calibrate { robot, cell, data, out, no_robust } => {
            commands::calibrate(&CalibrateArgs { robot, cell, data, out, robust: !no_robust })
        }
        Command::Predict { calibration, joints, out } => commands::predict(&calibration, &joints, out.as_deref()),
        Command::Simulate { scenario: Scenario::Paper(o) } => commands::simulate_paper(&sim_args(&o)?),
        Command::Simulate { scenario: Scenario::Tilt { options, beta3_deg, beta4_deg } } => {
            commands::simulate_tilt(&sim_args(&options)?, [beta3_deg, beta4_deg])
        }
        Command::Demo { dir, seed, poses, skip_online } => commands::demo(&dir, seed, poses, !skip_online),
        Command::Compensate { calibration, targets, out, frame, point, branch, keep_going } => {
            let branch = parse_branch(branch)?;
            truepose_cli::compensate::compensate(&CompensateArgs {
                calibration,
                targets,
                out,
                frame,
                point,
                branch,
                keep_going,
            })
        }
        Command::Collect { bus, robot, poses, out, resume, description, cell, seed, samples, speed_deg_s } => {
            if !(speed_deg_s > 0.0 && speed_deg_s <= 180.0) {
                anyhow::bail!("--speed-deg-s {speed_deg_s}: 0 < speed ≤ 180");
            }
            if samples == 0 {
                anyhow::bail!("--samples must be at least 1");
            }
            truepose_cli::collect::collect(&truepose_cli::collect::CollectArgs {
                domain: bus.domain,
                robot: truepose_controller::UrAddress::parse(&robot).map_err(|e| anyhow::anyhow!("--robot {e}"))?,
                robot_description: match description {
                    Some(p) => truepose_model::RobotDescription::from_file(&p)?,
                    None => truepose_model::builtin::ur10(),
                },
                cell: match cell {
                    Some(p) => truepose_model::CellDescription::from_file(&p)?,
                    None => truepose_model::builtin::paper_cell(),
                },
                poses,
                out,
                resume,
                seed,
                samples,
                speed_rad_s: speed_deg_s.to_radians(),
                progress: true,
            })
        }
        Command::SendProgram { bus, program, timeout_s } => {
            truepose_cli::online::send_program(&bus.domain, &program, timeout_s)
        }
        Command::VirtualRobot {
            bus,
            seed,
            rate_hz,
            start_deg,
            compliance,
            thermal_k,
            truth_log,
            duration_s,
            cpu,
            ur,
            host,
            rtde_port,
            ur_version,
            drop_clients_after_s,
        } => {
            pin(cpu)?;
            let ur = if ur {
                let v: Vec<u32> =
                    ur_version.split('.').map(|x| x.parse::<u32>()).collect::<Result<_, _>>().map_err(|_| {
                        anyhow::anyhow!("--ur-version `{ur_version}`: expected MAJOR.MINOR.BUGFIX[.BUILD]")
                    })?;
                if !(3..=3).contains(&v.len()) && v.len() != 4 || !(v[0] == 3 || v[0] == 5) {
                    anyhow::bail!(
                        "--ur-version `{ur_version}`: a CB3 (3.x) or an e-Series (5.x), MAJOR.MINOR.BUGFIX[.BUILD]"
                    );
                }
                if rtde_port < 6 {
                    anyhow::bail!("--rtde-port {rtde_port}: the dashboard and script ports sit below it");
                }
                Some(truepose_cli::online::UrServe {
                    host,
                    rtde_port,
                    version: [v[0], v[1], v[2], v.get(3).copied().unwrap_or(0)],
                    drop_clients_after_s,
                })
            } else {
                None
            };
            let v: Vec<f64> = start_deg
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|_| anyhow::anyhow!("--start-deg: six numbers, comma-separated"))?;
            if v.len() != 6 {
                anyhow::bail!("--start-deg: six numbers, comma-separated");
            }
            let d = truepose_sim::robot::NonGeometric::default();
            let effects = truepose_sim::robot::NonGeometric {
                compliance_j2_rad: d.compliance_j2_rad * compliance,
                compliance_j3_rad: d.compliance_j3_rad * compliance,
                thermal_rise_k: thermal_k,
                ..d
            };
            truepose_cli::online::virtual_robot(&truepose_cli::online::RobotArgs {
                domain: bus.domain,
                seed,
                rate_hz,
                start: nalgebra::SVector::<f64, 6>::from_fn(|i, _| v[i].to_radians()),
                effects,
                truth_log,
                duration_s,
                ur,
            })
        }
        Command::TrackerSim {
            bus,
            seed,
            rate_hz,
            latency_ms,
            dropout,
            orientation_sigma_deg,
            freeze_after_s,
            outlier_at_s,
            outlier_mm,
            outlier_count,
            duration_s,
            cpu,
            natnet,
            natnet_addr,
            natnet_version,
            multicast,
            iface,
        } => {
            pin(cpu)?;
            let natnet = if natnet {
                let v: Vec<u8> =
                    natnet_version.split('.').map(|x| x.parse::<u8>()).collect::<Result<_, _>>().map_err(|_| {
                        anyhow::anyhow!("--natnet-version `{natnet_version}`: expected MAJOR.MINOR, 3.x or 4.x")
                    })?;
                if v.len() < 2 || !(v[0] == 3 || v[0] == 4) {
                    anyhow::bail!("--natnet-version `{natnet_version}`: expected MAJOR.MINOR, 3.x or 4.x");
                }
                Some(truepose_cli::online::NatNetServe {
                    addr: parse_addr(&natnet_addr, 1510, "--natnet-addr")?,
                    version: [v[0], v[1], v.get(2).copied().unwrap_or(0), 0],
                    multicast: parse_multicast(multicast.as_deref(), &iface)?,
                })
            } else {
                None
            };
            if !(rate_hz > 0.0 && rate_hz <= 1000.0) {
                anyhow::bail!("--rate-hz: 0 < rate ≤ 1000");
            }
            truepose_cli::online::tracker_sim(&truepose_cli::online::TrackerArgs {
                domain: bus.domain,
                seed,
                rate_hz,
                latency_ms,
                dropout,
                orientation_sigma_deg,
                freeze_after_s,
                outlier_at_s,
                outlier_mm,
                outlier_count,
                duration_s,
                natnet,
            })
        }
        Command::TrackerBridge { bus, natnet, multicast, iface, cell, duration_s } => {
            truepose_cli::online::tracker_bridge(&truepose_cli::online::BridgeArgs {
                domain: bus.domain,
                server: parse_addr(&natnet, 1510, "--natnet")?,
                multicast: parse_multicast(multicast.as_deref(), &iface)?,
                cell,
                duration_s,
            })
        }
        Command::Run {
            bus,
            calibration,
            program,
            program_service: _,
            program_capacity,
            mode,
            path_speed_mm_s,
            path_speed_deg_s,
            path_tau_ms,
            robot_timeout_ms,
            max_joint_speed_deg_s,
            quiet,
            robot,
            point,
            branch,
            rate_hz,
            no_feedback,
            rounds,
            samples,
            clamp_mm,
            clamp_deg,
            max_sample_age_ms,
            report_json,
            spin_us,
            busy_poll,
            rt_priority,
            rt_cpu,
            hdr_log,
        } => {
            let branch = parse_branch(branch)?;
            if !(1.0..=1000.0).contains(&rate_hz) {
                anyhow::bail!("--rate-hz {rate_hz}: 1 … 1000 Hz (the robot's rate: 125, 500 or 1000)");
            }
            for (name, v) in [
                ("--path-speed-mm-s", path_speed_mm_s),
                ("--path-speed-deg-s", path_speed_deg_s),
                ("--path-tau-ms", path_tau_ms),
                ("--robot-timeout-ms", robot_timeout_ms),
                ("--max-sample-age-ms", max_sample_age_ms),
                ("--max-joint-speed-deg-s", max_joint_speed_deg_s),
            ] {
                if !(v > 0.0 && v.is_finite()) {
                    anyhow::bail!("{name} {v}: must be positive");
                }
            }
            let config = truepose_controller::Config {
                mode: match mode {
                    RunMode::Static => truepose_controller::Mode::Static,
                    RunMode::Path => truepose_controller::Mode::Path,
                },
                path_speed_mm_s,
                path_speed_deg_s,
                path_tau_ns: (path_tau_ms * 1e6) as u64,
                robot_timeout_ns: (robot_timeout_ms * 1e6) as u64,
                feedback: !no_feedback,
                max_rounds: rounds.max(1),
                samples_per_round: samples.max(1),
                clamp_mm,
                clamp_deg,
                max_sample_age_ns: (max_sample_age_ms * 1e6) as u64,
                tracker_timeout_ns: (3.0 * max_sample_age_ms * 1e6) as u64,
                ..Default::default()
            };
            let point = match point {
                TargetPoint::Tool => truepose_model::Point::Tool,
                TargetPoint::Marker => truepose_model::Point::Marker,
            };
            let (text, ok) = truepose_cli::online::run(&truepose_cli::online::RunArgs {
                domain: bus.domain,
                calibration,
                program,
                program_capacity,
                progress: !quiet,
                max_joint_speed_rad_s: max_joint_speed_deg_s.to_radians(),
                robot: robot
                    .map(|r| truepose_controller::UrAddress::parse(&r).map_err(|e| anyhow::anyhow!("--robot {e}")))
                    .transpose()?,
                point,
                branch,
                rate_hz,
                config,
                report_json,
                connect_timeout_s: 10.0,
                spin_us,
                busy_poll,
                realtime: rt_priority.map(|p| (p, rt_cpu)),
                hdr_log,
            })?;
            if ok { Ok(text) } else { Err(anyhow::anyhow!("{text}")) }
        }
        Command::Simulate { scenario: Scenario::MultiHole { seed, seeds, poses, rows, cols, clearance_mm, json } } => {
            let plate = truepose_cli::multihole::Plate { rows, cols, clearance_mm, ..Default::default() };
            let runs = (0..seeds as u64)
                .map(|s| truepose_cli::multihole::run(seed + s, &plate, poses))
                .collect::<anyhow::Result<Vec<_>>>()?;
            if json {
                Ok(serde_json::to_string_pretty(&runs)? + "\n")
            } else {
                Ok(truepose_cli::multihole::table(&runs))
            }
        }
    }
}

/// Small allocations of the controller's real-time loop (iceoryx2 allocates per loaned sample)
/// come from a fixed pool instead of `malloc`; see `truepose_controller::rt_alloc`.
#[global_allocator]
static ALLOCATOR: truepose_controller::RtPool = truepose_controller::RtPool;

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(text) => {
            print!("{text}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("truepose: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
