//! `truepose latency`: per-stage latency of the online loop on this machine and cell, the
//! machine's floor and the mechanical loop delay; `truepose latency compare A/ B/` sets two
//! result directories side by side. The work is in [`crate::latency`].

use crate::args::{BusOptions, TruthOptions};
use crate::latency::{self, ConfigSummary, FloorSummary, LoopConfig, StageSummary, StepSummary, Summary, Target};
use anyhow::{Context, Result, anyhow, bail};
use std::path::PathBuf;

/// Latency of the online loop: per stage, per configuration, HDR histograms and interval logs.
#[derive(clap::Args, Debug, Clone)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct LatencyArgs {
    #[command(subcommand)]
    pub compare: Option<LatencyCommand>,
    #[command(flatten)]
    pub run: LatencyRunArgs,
}

/// `latency compare`.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum LatencyCommand {
    /// Two result directories side by side: the plots overlaid and the ratios B / A.
    Compare(super::super::latency::compare::CompareArgs),
}

/// `truepose latency`'s options.
#[derive(clap::Args, Debug, Clone)]
pub struct LatencyRunArgs {
    #[command(flatten)]
    pub bus: BusOptions,
    #[command(flatten)]
    pub truth: TruthOptions,
    /// A real UR at ur://HOST[:RTDE_PORT] (with --calibration, --program and the tracker on the
    /// bus on --domain, e.g. `tracker-bridge`); the virtual cell when absent.
    #[arg(long, value_parser = crate::args::ur_address, requires_all = ["calibration", "program"])]
    pub robot: Option<truepose_controller::UrAddress>,
    /// Calibration file (the virtual cell's own when absent).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Program the controller runs, from its start again until --duration-s is over (targets
    /// CSV; the virtual cell's multi-hole program when absent).
    #[arg(long)]
    pub program: Option<PathBuf>,
    /// IK branch for --program (as `run`).
    #[arg(long, value_parser = crate::args::branch)]
    pub branch: Option<truepose_ik::Branch>,
    /// Configurations, comma-separated, run in this order.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "plain,hardened,dedicated,busy")]
    pub configs: Vec<LoopConfig>,
    /// Seconds per configuration.
    #[arg(long, default_value_t = 60.0, value_parser = duration_s)]
    pub duration_s: f64,
    /// The CPU the hardened configurations pin the loop to [default: the last one].
    #[arg(long)]
    pub rt_cpu: Option<usize>,
    /// Seconds of the machine-floor measurement (0: none).
    #[arg(long, default_value_t = 10.0, value_parser = floor_s)]
    pub floor_s: f64,
    /// Run the step test (small joint-1 steps while the robot is idle). On by default on the
    /// virtual cell; with --robot only when given.
    #[arg(long, conflicts_with = "no_step_test")]
    pub step_test: bool,
    /// No step test on the virtual cell.
    #[arg(long)]
    pub no_step_test: bool,
    /// Marker displacement of a step (mm, 0.1 … 0.5).
    #[arg(long, default_value_t = 0.5, value_parser = step_mm)]
    pub step_mm: f64,
    /// Steps (out and back alternately, 2 … 100).
    #[arg(long, default_value_t = 10, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(2..=100))]
    pub steps: usize,
    /// Output directory (created; its files are replaced).
    #[arg(long, default_value = "latency")]
    pub out: PathBuf,
    /// Print latency.json instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// More `truepose run` flags for every configuration, after `--` (e.g. `-- --mode path
    /// --path-speed-mm-s 10`).
    #[arg(last = true, value_name = "RUN FLAGS")]
    pub run_args: Vec<String>,
}

fn duration_s(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (1.0..=3600.0).contains(&v) => Ok(v),
        _ => Err(format!("`{s}`: seconds, 1 … 3600")),
    }
}

fn floor_s(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (0.0..=600.0).contains(&v) => Ok(v),
        _ => Err(format!("`{s}`: seconds, 0 … 600")),
    }
}

fn step_mm(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (0.1..=0.5).contains(&v) => Ok(v),
        _ => Err(format!("`{s}`: mm, 0.1 … 0.5")),
    }
}

/// `truepose latency` (or `latency compare`).
pub fn run(args: &LatencyArgs) -> Result<String> {
    match &args.compare {
        Some(LatencyCommand::Compare(c)) => latency::compare::run(c),
        None => run_latency(&args.run),
    }
}

fn run_latency(a: &LatencyRunArgs) -> Result<String> {
    if a.configs.is_empty() {
        bail!("--configs: at least one of plain, hardened, dedicated, busy");
    }
    let mut configs = a.configs.clone();
    configs.dedup();
    let exe = std::env::current_exe().context("the truepose binary")?;
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let rt_cpu = a.rt_cpu.unwrap_or(cpus - 1);
    if rt_cpu >= cpus {
        bail!("--rt-cpu {rt_cpu}: this machine has CPUs 0 … {}", cpus - 1);
    }
    let out = &a.out;
    if out.exists() && !out.is_dir() {
        bail!("{}: exists and is not a directory", out.display());
    }
    let inputs: Vec<&std::path::Path> =
        [a.calibration.as_deref(), a.program.as_deref(), a.truth.truth.as_deref()].into_iter().flatten().collect();
    let truth = a.truth.load()?;
    let (target, cell) = match &a.robot {
        Some(addr) => (
            Target::Robot { address: format!("ur://{}", addr.rtde()), domain: a.bus.domain.clone() },
            format!("UR at ur://{} (tracker on domain `{}`)", addr.rtde(), a.bus.domain),
        ),
        None => {
            let sim_extra = a.truth.truth.iter().flat_map(|p| ["--truth".into(), p.display().to_string()]).collect();
            (Target::Virtual { sim_extra }, format!("virtual cell ({})", truth.origin))
        }
    };
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    // The virtual cell's calibration and program unless given: ~3.4 targets/s, never short.
    let (calibration, program, branch) = match (&a.calibration, &a.program) {
        (Some(c), Some(p)) => (c.clone(), p.clone(), a.branch),
        _ => {
            let repeats = (a.duration_s / 10.0).ceil() as usize + 1;
            let (c, p, b) = latency::virtual_cell_files(&out.join("cell"), &truth, repeats, &inputs)?;
            (a.calibration.clone().unwrap_or(c), a.program.clone().unwrap_or(p), a.branch.or(Some(b)))
        }
    };
    for p in [&calibration, &program] {
        if !p.is_file() {
            bail!("{}: not a file", p.display());
        }
    }
    // A user's program is run from its start again until the duration is over.
    let program = if a.program.is_some() {
        let targets = truepose_io::read_targets(&program)?;
        let once: Vec<truepose_model::Pose> = targets.iter().map(|t| t.pose).collect();
        // Enough for ten targets a second; a program that still ends early fails the run, saying so.
        let repeats = ((10.0 * a.duration_s) as usize).div_ceil(once.len().max(1)) + 1;
        let all: Vec<truepose_model::Pose> = (0..repeats).flat_map(|_| once.iter().copied()).collect();
        let p = out.join("program-repeated.csv");
        truepose_io::check_output(&p, &inputs)?;
        truepose_io::write_atomic(&p, truepose_io::write_poses(&all).as_bytes())?;
        p
    } else {
        program
    };
    let mut summaries = Vec::new();
    let mut files = Vec::new();
    for c in &configs {
        eprintln!("truepose latency: {} for {} s …", c.name(), a.duration_s);
        let dir = out.join(c.name());
        let (report, text) = latency::run_config(
            &exe,
            &target,
            *c,
            rt_cpu,
            &dir,
            &calibration,
            &program,
            branch,
            a.duration_s,
            &a.run_args,
        )?;
        let logs = latency::read_stage_logs(&dir)?;
        for s in truepose_controller::Stage::ALL {
            files.push(format!("{}/{}.hlog", c.name(), s.name()));
        }
        files.push(format!("{}/run.json", c.name()));
        summaries.push(ConfigSummary {
            name: c.name().to_owned(),
            flags: c.flags(rt_cpu),
            real_time: latency::grants(*c, &text, rt_cpu),
            outcome: report.outcome.kind.clone(),
            ran_s: report.cycles as f64
                * match report.link.period_ns {
                    0 => 1.0 / truepose_controller::config::DEFAULT_RATE_HZ,
                    p => p as f64 * 1e-9,
                },
            cycles: report.cycles,
            overruns: report.overruns,
            states_received: report.link.states_received,
            states_lost: report.link.states_lost,
            telemetry_dropped: report.telemetry_dropped,
            system_allocations: report.loop_allocations.system,
            stages: logs.iter().map(|(k, (h, n))| (k.clone(), StageSummary::of(h, *n))).collect(),
        });
    }
    // The floor, and the step test, on a cell of their own (the virtual one: simulators running,
    // pinned to CPU 0 as in the hardened runs).
    let stop = crate::process::stop_flag()?;
    let mut floor_hist = None;
    let mut step = None;
    let step_wanted = match a.robot {
        Some(_) => a.step_test,
        None => !a.no_step_test,
    };
    if a.floor_s > 0.0 || step_wanted {
        let mut cell_procs = Vec::new();
        let domain = match &target {
            Target::Virtual { sim_extra } => {
                let domain = format!("lat{}step", std::process::id());
                for what in [&["virtual-robot"][..], &["tracker-sim", "--rate-hz", "1000"][..]] {
                    cell_procs.push(
                        std::process::Command::new(&exe)
                            .args(what)
                            .args(["--domain", &domain, "--cpu", "0"])
                            .args(sim_extra)
                            .stdout(std::process::Stdio::null())
                            .stderr(std::process::Stdio::null())
                            .spawn()
                            .with_context(|| format!("starting {}", what[0]))?,
                    );
                }
                crate::watch::wait_for_tracker(&domain, std::time::Duration::from_secs(10))?;
                domain
            }
            Target::Robot { domain, .. } => domain.clone(),
        };
        let result = (|| -> Result<()> {
            if a.floor_s > 0.0 {
                eprintln!("truepose latency: machine floor for {} s …", a.floor_s);
                floor_hist = Some(latency::floor(a.floor_s, rt_cpu)?);
            }
            if step_wanted {
                eprintln!("truepose latency: step test ({} steps of {} mm) …", a.steps, a.step_mm);
                step = Some(step_test(a, &domain, &calibration, &stop)?);
            }
            Ok(())
        })();
        for c in &mut cell_procs {
            crate::process::terminate(c);
        }
        result?;
    }
    let (measured, response) = match &step {
        Some(r) => (Some(serde_json::to_value(r)?), r.response.clone()),
        None => (None, Vec::new()),
    };
    let virtual_cell = a.robot.is_none();
    let mut summary = Summary {
        truepose_version: env!("CARGO_PKG_VERSION").to_owned(),
        created_unix_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64()),
        cell,
        duration_s: a.duration_s,
        machine: latency::machine::Machine::here(),
        configurations: summaries,
        floor: floor_hist.as_ref().map(|(h, conditions)| FloorSummary {
            conditions: conditions.clone(),
            seconds: a.floor_s,
            work: StageSummary::of(h, 1),
        }),
        step_test: measured.map(|m| StepSummary {
            measured: m,
            configured_servo_delay_ms: virtual_cell.then_some(truth.effects.servo_delay_s * 1e3),
            configured_servo_tau_ms: virtual_cell.then_some(truth.effects.servo_tau_s * 1e3),
            configured_tracker_latency_ms: virtual_cell.then_some(truth.tracker.latency_ms),
        }),
        files: Vec::new(),
    };
    let mut written = latency::output::page_files(&summary, out, floor_hist.as_ref().map(|f| &f.0), &response)?;
    if let Some((h, _)) = &floor_hist {
        let mut log = truepose_controller::IntervalLog::new(
            std::time::SystemTime::now(),
            "truepose latency: machine floor — fixed arithmetic every 2 ms; values in ns",
            1000.0,
        );
        log.push(h, std::time::Duration::ZERO, std::time::Duration::from_secs_f64(a.floor_s), None)?;
        written.push(("floor.hlog".into(), log.into_bytes()));
    }
    files.extend(written.iter().map(|(n, _)| n.clone()));
    files.push("latency.json".into());
    summary.files = files;
    let json = serde_json::to_string_pretty(&summary)? + "\n";
    written.push(("latency.json".into(), json.clone().into_bytes()));
    super::report::write_dir(out, &written, &inputs)?;
    if a.json {
        return Ok(json);
    }
    Ok(latency::output::text(&summary, out))
}

/// The step test on `domain`'s robot (the bus) or the UR of --robot.
fn step_test(
    a: &LatencyRunArgs,
    domain: &str,
    calibration: &std::path::Path,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<latency::step::StepResult> {
    use truepose_controller::RobotLink;
    let cal = truepose_io::calfile::CalibrationFile::load(calibration)?;
    let model: truepose_model::Kinematics<6> = cal.model()?;
    let bus = truepose_bus::Bus::new(domain, "latency-step")?;
    let tracker = bus.subscriber::<truepose_bus::TrackerSample>(truepose_bus::Service::Tracker)?;
    let limits = *model.limits();
    let opts = latency::step::StepOptions { step_mm: a.step_mm, steps: a.steps, hold_s: 0.4 };
    // Over RTDE the domain is claimed as `run` claims it (one controller per cell).
    let _claim = if a.robot.is_some() { Some(crate::cmd::run::claim_domain(&bus)?) } else { None };
    let mut raw: Box<dyn RobotLink> = match &a.robot {
        Some(addr) => Box::new(
            truepose_controller::RtdeLink::connect(addr, std::time::Duration::from_secs(10))
                .map_err(|e| anyhow!("{}: {e}", addr.rtde()))?,
        ),
        None => Box::new(truepose_controller::IceoryxLink::new(&bus)?),
    };
    let rate_hz = match raw.stats().period_ns {
        p if raw.paces() && p > 0 => 1e9 / p as f64,
        _ => truepose_controller::config::DEFAULT_RATE_HZ,
    };
    let guard = truepose_controller::Config::default().guard(limits, rate_hz);
    let mut link = truepose_controller::Guarded::new(raw.as_mut(), guard);
    latency::step::run(&mut link, &tracker, &model, (1e9 / rate_hz) as u64, opts, stop)
}
