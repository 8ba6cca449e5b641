//! `truepose collect`: automated data collection, no human in the loop. Plans well-spread
//! configurations (joint limits, the tracker's 2–5 m working range, the marker facing the
//! cameras, above the floor), drives the robot to each over its link, waits until it has settled,
//! averages tracker samples from the bus, and appends one row per pose to the measurement file
//! with a flush and an fsync, so that a crash loses at most the pose in progress. `--resume`
//! continues an interrupted collection on the same plan.

use crate::args::BusOptions;
use anyhow::{Context, Result, anyhow, bail};
use nalgebra::{Quaternion, SVector, Vector3};
use std::io::Write as _;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use truepose_bus::validate::{self, SampleReject};
use truepose_bus::{Bus, Service, TrackerSample, now_ns};

/// Samples older than this when read are refused (ns), as the controller's default.
const MAX_SAMPLE_AGE_NS: u64 = 100_000_000;

fn refusals(counts: &[u64; 7]) -> String {
    let r: Vec<String> = SampleReject::ALL
        .iter()
        .filter(|w| counts[w.index()] > 0)
        .map(|w| format!("{} {}", w.name(), counts[w.index()]))
        .collect();
    if r.is_empty() { "none".into() } else { r.join(", ") }
}
use truepose_controller::RobotLink;
use truepose_controller::UrAddress;

/// Automated data collection: drive the robot through planned poses, average the tracker at
/// each, append every row to the measurement file (flushed and fsynced).
#[derive(clap::Args, Debug, Clone)]
pub struct CollectArgs {
    #[command(flatten)]
    pub bus: BusOptions,
    /// The robot: a UR controller at ur://HOST[:RTDE_PORT].
    #[arg(long, value_parser = crate::args::ur_address)]
    pub robot: UrAddress,
    /// Poses to collect (in total, with --resume), planned from a candidate pool as
    /// `plan-poses` plans them; with --plan, the plan file's rows (and --poses, if given, must
    /// match).
    #[arg(long, required_unless_present = "plan")]
    pub poses: Option<usize>,
    /// A plan written by `plan-poses` (joints CSV): measure exactly these configurations.
    #[arg(long, value_name = "FILE")]
    pub plan: Option<PathBuf>,
    /// Candidates the plan is chosen from (without --plan).
    #[arg(long, default_value_t = crate::poses::DEFAULT_POOL, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1_000_000))]
    pub pool: usize,
    /// The observability index the plan maximises (without --plan): o1, o3, o4.
    #[arg(long, default_value = "o1", value_parser = crate::cmd::plan_poses::criterion)]
    pub index: truepose_identify::Criterion,
    /// Measurement file (CSV: q1_deg..q6_deg,x_mm,y_mm,z_mm,qw,qx,qy,qz).
    #[arg(long)]
    pub out: PathBuf,
    /// Continue an interrupted collection of the same plan (same --seed and --poses).
    #[arg(long)]
    pub resume: bool,
    /// Robot description for planning (TOML); the built-in UR10 when absent.
    #[arg(long)]
    pub description: Option<PathBuf>,
    /// Cell description (TOML); the demo cell when absent.
    #[arg(long)]
    pub cell: Option<PathBuf>,
    /// Seed of the plan (the same seed gives the same poses, which --resume relies on).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Tracker samples averaged per pose.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    pub samples: u64,
    /// Largest joint speed while moving (deg/s, 0 < speed ≤ 180).
    #[arg(long, default_value_t = 60.0, value_parser = speed_deg_s)]
    pub speed_deg_s: f64,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

fn speed_deg_s(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}`: a number"))?;
    if v > 0.0 && v <= 180.0 { Ok(v) } else { Err(format!("{v}: 0 < speed ≤ 180")) }
}

/// The header of the measurement file.
pub const HEADER: &str = "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,x_mm,y_mm,z_mm,qw,qx,qy,qz";

/// Rows already in a measurement file; an unterminated last line (a row cut by a crash) is
/// removed. Returns the number of complete rows.
fn resume_file(path: &std::path::Path) -> Result<usize> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let mut keep = text.len();
    if !text.ends_with('\n') {
        keep = text.rfind('\n').map_or(0, |i| i + 1);
        eprintln!(
            "collect: {}: dropping an incomplete last row (the pose in progress when it stopped)",
            path.display()
        );
    }
    let body = &text[..keep];
    let mut lines = body.lines();
    match lines.next() {
        Some(h) if h.trim() == HEADER => {}
        Some(h) => bail!("{}: line 1: header `{h}` is not a collect file's (`{HEADER}`)", path.display()),
        None => bail!("{}: empty; start without --resume", path.display()),
    }
    for (i, l) in lines.clone().enumerate() {
        let n = l.split(',').filter(|f| f.trim().parse::<f64>().is_ok()).count();
        if n != 13 {
            bail!("{}: line {}: expected 13 numbers", path.display(), i + 2);
        }
    }
    if keep < text.len() {
        let f = std::fs::OpenOptions::new().write(true).open(path)?;
        f.set_len(keep as u64)?;
        f.sync_all()?;
    }
    Ok(lines.count())
}

/// Runs the collection; returns a summary.
pub fn run(args: &CollectArgs) -> Result<String> {
    // The measurement file is appended to (with --resume): it must be a regular file and no input.
    let inputs: Vec<&std::path::Path> = [args.description.as_ref(), args.cell.as_ref(), args.plan.as_ref()]
        .into_iter()
        .flatten()
        .map(|p| p.as_path())
        .collect();
    truepose_io::check_output(&args.out, &inputs)?;
    let (robot_description, _) = crate::inputs::robot_or_default(args.description.as_deref())?;
    let (cell, _) = crate::inputs::cell_or_default(args.cell.as_deref())?;
    let domain = &args.bus.domain;
    let samples = args.samples as usize;
    let speed_rad_s = args.speed_deg_s.to_radians();
    let stop = crate::process::stop_flag()?;
    // The plan is a function of the inputs and the seed only (nearest-neighbour order from the
    // zero position), so a resumed collection continues the same plan wherever the robot is now.
    let plan = match &args.plan {
        Some(file) => {
            let qs = truepose_io::read_joints::<6>(file)?;
            if let Some(n) = args.poses
                && n != qs.len()
            {
                bail!("--poses {n}, but the plan {} holds {} poses", file.display(), qs.len());
            }
            let limits: [(f64, f64); 6] = std::array::from_fn(|j| {
                let r = &robot_description.joints[j];
                (r.min_deg.to_radians(), r.max_deg.to_radians())
            });
            for (row, q) in qs.iter().enumerate() {
                crate::correct::check_joints(q, &limits)
                    .map_err(|e| anyhow!("{}: data row {}: {e}; nothing moved", file.display(), row + 1))?;
            }
            qs
        }
        None => {
            let n = args.poses.unwrap_or(0);
            if n == 0 {
                bail!("--poses must be at least 1");
            }
            crate::poses::plan(&robot_description, &cell, n, args.pool.max(n), args.index, args.seed)?.configs
        }
    };
    let poses = plan.len();
    if poses == 0 {
        bail!("--poses must be at least 1");
    }
    let done_before = if args.out.exists() {
        if !args.resume {
            bail!("{}: exists; pass --resume to continue it, or choose another --out", args.out.display());
        }
        resume_file(&args.out)?
    } else {
        if args.resume {
            eprintln!("collect: {} does not exist yet; starting a new collection", args.out.display());
        }
        0
    };
    if done_before >= poses {
        return Ok(format!("collect: {} already holds {done_before} of {} poses\n", args.out.display(), poses));
    }
    let bus = Bus::new(domain, "collect")?;
    // One controller per cell: collect drives the robot, so it holds the domain's command service.
    let _claim = crate::cmd::run::claim_domain(&bus)?;
    let tracker = bus.subscriber::<TrackerSample>(Service::Tracker)?;
    let timeout = std::time::Duration::from_secs(10);
    // The controller's own kinematics against the description, before anything moves.
    if let Some(w) = super::robot::check_against(&args.robot, &robot_description)? {
        eprintln!("truepose collect: warning: {w}");
    }
    let mut rtde = truepose_controller::RtdeLink::connect(&args.robot, timeout)
        .map_err(|e| anyhow!("{}: {e}", args.robot.rtde()))?;
    let version = rtde.controller_version();
    let rate_hz = if version[0] <= 3 { 125.0 } else { 500.0 };
    // Every command passes the same guard as `run`'s (the robot description's joint limits, the
    // controller's speed and lead limits); every joint state the same validator.
    let limits: [(f64, f64); 6] = std::array::from_fn(|j| {
        let r = &robot_description.joints[j];
        (r.min_deg.to_radians(), r.max_deg.to_radians())
    });
    let guard = truepose_controller::CommandGuard {
        max_speed_rad_s: speed_rad_s,
        ..truepose_controller::Config::default().guard(limits, rate_hz)
    };
    let mut link = truepose_controller::Guarded::new(&mut rtde, guard);
    let mut q_now: Option<SVector<f64, 6>> = None;
    let mut qd_now = SVector::<f64, 6>::zeros();
    let poll =
        |link: &mut truepose_controller::Guarded<'_>, q: &mut Option<SVector<f64, 6>>, qd: &mut SVector<f64, 6>| {
            link.wait_state(10_000_000);
            link.poll(&mut |_, a, b| {
                if validate::joint_state(&a.into(), &b.into(), &limits).is_ok() {
                    *q = Some(a);
                    *qd = b;
                }
            })
            .map_err(|e| anyhow!("{e}"))
        };
    while q_now.is_none() {
        poll(&mut link, &mut q_now, &mut qd_now)?;
    }
    let start = q_now.unwrap_or_default();
    let mut refused = [0u64; 7];
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&args.out)
        .with_context(|| format!("{}: cannot open for appending", args.out.display()))?;
    if done_before == 0 {
        file.write_all(format!("{HEADER}\n").as_bytes())?;
        file.sync_all()?;
    }
    let bar = if !args.quiet {
        let b = indicatif::ProgressBar::new(poses as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "collect {bar:30} {pos}/{len} poses, {elapsed} elapsed, ~{eta} left",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_position(done_before as u64);
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let period_s = 1.0 / rate_hz;
    let mut cmd = start;
    let t0 = std::time::Instant::now();
    for (i, goal) in plan.iter().enumerate().skip(done_before) {
        // Move: joint-space straight line at the speed limit, one step per robot cycle.
        loop {
            if stop.load(Ordering::Relaxed) {
                let _ = link.stop(&cmd);
                bar.abandon();
                bail!("stopped; {} rows in {} (continue with --resume)", i, args.out.display());
            }
            let d = goal - cmd;
            let step = speed_rad_s * period_s;
            cmd += if d.amax() > step { d * (step / d.amax()) } else { d };
            link.send(&cmd).map_err(|e| anyhow!("{e}"))?;
            poll(&mut link, &mut q_now, &mut qd_now)?;
            if cmd == *goal {
                break;
            }
        }
        // Settle: near the goal and still for 200 ms.
        let mut still_since = None;
        let settle_deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        loop {
            link.send(&cmd).map_err(|e| anyhow!("{e}"))?;
            poll(&mut link, &mut q_now, &mut qd_now)?;
            let q = q_now.unwrap_or(cmd);
            let still = (q - cmd).amax() < 2e-5 && qd_now.amax() < 1e-3;
            match (still, still_since) {
                (true, None) => still_since = Some(std::time::Instant::now()),
                (false, _) => still_since = None,
                _ => {}
            }
            if still_since.is_some_and(|t| t.elapsed() > std::time::Duration::from_millis(200)) {
                break;
            }
            if std::time::Instant::now() > settle_deadline {
                bail!("pose {}: the robot did not settle within 10 s", i + 1);
            }
        }
        // Average tracker samples exposed from now on, and the joints over the same time.
        let from = now_ns();
        while tracker.try_recv()?.is_some() {}
        let mut mean = truepose_model::PoseMean::default();
        let mut last_exposure = from;
        let (mut sum_j, mut nj) = (SVector::<f64, 6>::zeros(), 0usize);
        let sample_deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while (mean.count() as usize) < samples {
            link.send(&cmd).map_err(|e| anyhow!("{e}"))?;
            poll(&mut link, &mut q_now, &mut qd_now)?;
            if let Some(q) = q_now {
                sum_j += q;
                nj += 1;
            }
            while let Some(s) = tracker.try_recv()? {
                // The same validator as the controller's; a sample exposed before the robot
                // settled counts as out of order.
                if let Err(why) = validate::tracker_sample(&s, now_ns(), last_exposure, MAX_SAMPLE_AGE_NS) {
                    refused[why.index()] += 1;
                    continue;
                }
                last_exposure = s.exposure_ns;
                let [w, x, y, z] = s.quaternion;
                mean.add(Vector3::from(s.position_mm), Quaternion::new(w, x, y, z));
            }
            if std::time::Instant::now() > sample_deadline {
                bail!(
                    "pose {}: {} of {} tracker samples in 5 s (is the tracker publishing on domain `{}`, and can it see the marker?); refused: {}",
                    i + 1,
                    mean.count(),
                    samples,
                    domain,
                    refusals(&refused)
                );
            }
        }
        let (Some(p), Some(r)) = (mean.position(), mean.orientation()) else {
            bail!("pose {}: no tracker sample", i + 1);
        };
        let j = sum_j / nj.max(1) as f64;
        let row = format!(
            "{},{:.6},{:.6},{:.6},{:.9},{:.9},{:.9},{:.9}\n",
            j.iter().map(|v| format!("{:.9}", v.to_degrees())).collect::<Vec<_>>().join(","),
            p.x,
            p.y,
            p.z,
            r.w,
            r.i,
            r.j,
            r.k
        );
        file.write_all(row.as_bytes())?;
        file.flush()?;
        file.sync_data().with_context(|| format!("{}: fsync", args.out.display()))?;
        bar.inc(1);
    }
    let _ = link.stop(&cmd);
    bar.finish();
    Ok(format!(
        "collect: {} poses in {} ({} new, {:.1} s); tracker samples refused: {}\n",
        poses,
        args.out.display(),
        poses - done_before,
        t0.elapsed().as_secs_f64(),
        refusals(&refused)
    ))
}
