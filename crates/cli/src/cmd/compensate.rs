//! Program correction: joints from the calibrated model for every target of an offline program
//! (a targets CSV, or a URScript program), beside the deviation the robot's nominal model would
//! have had there.

use crate::correct::{
    BranchChoice, Corrected, Failure, Models, Request, correct_targets, default_point, describe_point,
};
use anyhow::{Context, Result, anyhow, bail};
use std::fmt::Write as _;
use std::path::PathBuf;
use truepose_io::calfile::CalibrationFile;
use truepose_io::{read_targets, write_atomic};
use truepose_model::Point;

/// Frame the targets are given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TargetFrame {
    /// The tracker frame M.
    Tracker,
    /// The calibrated base frame B.
    Base,
}

/// Point the targets refer to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TargetPoint {
    /// The marker frame R.
    Marker,
    /// The tool centre point T (the cell's tool).
    Tool,
}

impl TargetPoint {
    /// The model's point.
    pub fn point(self) -> Point {
        match self {
            TargetPoint::Marker => Point::Marker,
            TargetPoint::Tool => Point::Tool,
        }
    }
}

/// How a corrected URScript program gives its targets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AsForm {
    /// Every target as the calibrated joints (`movel(q)` too): endpoints independent of the
    /// robot's own model.
    Joints,
    /// Pose targets stay poses, corrected in the robot's own (nominal) model so that its inverse
    /// kinematics lands on the calibrated joints; joint targets stay joints.
    Poses,
}

/// Joints from the calibrated model for every target of an offline program.
#[derive(clap::Args, Debug, Clone)]
pub struct CompensateArgs {
    /// Calibration file.
    #[arg(long)]
    pub calibration: PathBuf,
    /// Targets (CSV: x_mm,y_mm,z_mm,qw,qx,qy,qz, optionally the program's joints q1_deg..q6_deg
    /// per target: each is then solved on the branch of its joints).
    #[arg(long, required_unless_present = "program", conflicts_with = "program")]
    pub targets: Option<PathBuf>,
    /// A URScript program (poses in the robot's base frame, m and rad); written back with every
    /// motion target corrected.
    #[arg(long)]
    pub program: Option<PathBuf>,
    /// Output: joints CSV (q1_deg..q6_deg, nominal deviation, status, branch) for --targets,
    /// the corrected program for --program; written atomically.
    #[arg(long)]
    pub out: PathBuf,
    /// Frame the targets are given in [default: tracker] (a URScript program's is the robot's
    /// base frame).
    #[arg(long, value_enum)]
    pub frame: Option<TargetFrame>,
    /// Point the targets refer to [default: tool when the cell defines one, else marker] (a
    /// URScript program's is its TCP, `set_tcp`).
    #[arg(long, value_enum)]
    pub point: Option<TargetPoint>,
    /// IK branch: `each` (every target on its own), or shoulder,elbow,wrist as
    /// left|right,up|down,noflip|flip; without it the first target's, kept for the program
    /// (targets with the program's joints use their branch).
    #[arg(long, value_parser = BranchChoice::parse)]
    pub branch: Option<BranchChoice>,
    /// Write the output even if some targets fail (their rows carry the reason, no joints; in a
    /// program, those lines are kept as they were and listed).
    #[arg(long)]
    pub keep_going: bool,
    /// URScript: give the corrected targets as joints or as poses [default: joints].
    #[arg(long = "as", value_enum)]
    pub as_form: Option<AsForm>,
    /// URScript: a linear move whose predicted path would leave the programmed straight line by
    /// more than this (mm) is split into shorter moves [default: 0.05; 0.0001 … 10000].
    #[arg(long, value_parser = crate::args::path_tol_mm)]
    pub path_tol_mm: Option<f64>,
}

/// `truepose compensate`. Returns the summary text.
pub fn run(args: &CompensateArgs) -> Result<String> {
    match (&args.targets, &args.program) {
        (Some(t), None) => run_targets(args, t),
        (None, Some(p)) => {
            if args.frame.is_some() || args.point.is_some() {
                bail!(
                    "--program: a URScript program's poses are in the robot's base frame and refer to its TCP (set_tcp); --frame and --point apply to --targets"
                );
            }
            crate::script_fix::run(args, p)
        }
        _ => bail!("one of --targets or --program"),
    }
}

fn run_targets(args: &CompensateArgs, targets_path: &std::path::Path) -> Result<String> {
    if args.as_form.is_some() || args.path_tol_mm.is_some() {
        bail!("--as and --path-tol-mm apply to --program (a URScript program)");
    }
    let out_path = truepose_io::check_output(&args.out, &[&args.calibration, targets_path])?;
    let cal = CalibrationFile::load(&args.calibration)?;
    if let Some(w) = cal.poor_fit_warning(&args.calibration) {
        eprintln!("{w}");
    }
    let models = Models::from_file(&cal).map_err(|e| anyhow!("{}: {e}", args.calibration.display()))?;
    let rows = read_targets(targets_path)?;
    let frame = args.frame.unwrap_or(TargetFrame::Tracker);
    let point = args.point.map_or_else(|| default_point(&cal), TargetPoint::point);
    let requests: Vec<Request> = rows
        .iter()
        .map(|r| Request {
            pose: match frame {
                TargetFrame::Tracker => r.pose,
                TargetFrame::Base => models.calibrated.tracker_from_base() * r.pose,
            },
            hint: r.hint,
        })
        .collect();
    // The program's joints: within the limits, and this target's configuration.
    let mut bad = Vec::new();
    for (r, req) in rows.iter().zip(&requests) {
        let Some(h) = r.hint else { continue };
        let why = crate::correct::check_joints(&h, models.nominal.limits())
            .and_then(|()| crate::correct::check_hint(&req.pose, &models.nominal.tracker_from(point, &h)));
        if let Err(e) = why {
            bad.push(format!("{}: line {}: {e}", targets_path.display(), r.line));
        }
    }
    if !bad.is_empty() {
        bail!("{} target(s) with joints that cannot be theirs (nothing written):\n{}", bad.len(), bad.join("\n"));
    }
    let choice = args.branch.unwrap_or_default();
    let results = correct_targets(&models, point, &requests, choice);
    let mut out = String::with_capacity(180 * results.len() + 200);
    out.push_str("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,nominal_dx_mm,nominal_dy_mm,nominal_dz_mm,nominal_error_mm,nominal_error_deg,status,branch\n");
    let mut failures = String::new();
    let (mut nfail, mut worst) = (0usize, 0.0f64);
    let mut branches = std::collections::BTreeMap::<String, usize>::new();
    for (r, row) in results.iter().zip(&rows) {
        match r {
            Ok(c) => {
                write_row(&mut out, c, &mut worst);
                *branches.entry(c.branch.map_or("boundary".into(), |b| b.to_string())).or_default() += 1;
            }
            Err(e) => {
                nfail += 1;
                let _ = writeln!(failures, "{}: line {}: {e}", targets_path.display(), row.line);
                let _ = writeln!(
                    out,
                    ",,,,,,,,,,,{},\"{}\"",
                    e.to_string().replace(',', ";"),
                    e.branch.map(|b| b.to_string()).unwrap_or_default()
                );
            }
        }
    }
    if nfail == rows.len() {
        bail!("none of the {} targets can be solved (nothing written):\n{}", rows.len(), failures.trim_end());
    }
    if nfail > 0 && !args.keep_going {
        bail!(
            "{nfail} of {} targets cannot be solved (nothing written; --keep-going writes the others):\n{}",
            rows.len(),
            failures.trim_end()
        );
    }
    write_atomic(&out_path, out.as_bytes()).with_context(|| format!("{}: cannot write", args.out.display()))?;
    let hints = rows.iter().filter(|r| r.hint.is_some()).count();
    let mut s = format!(
        "truepose compensate: {} targets from {} -> {} ({} solved, {} failed); the nominal model would have missed them by up to {:.3} mm\n",
        rows.len(),
        targets_path.display(),
        args.out.display(),
        rows.len() - nfail,
        nfail,
        worst
    );
    let _ = writeln!(
        s,
        "  frame: {}; point: {}; branch: {} ({} with the program's joints)",
        match frame {
            TargetFrame::Tracker => "tracker",
            TargetFrame::Base => "base (calibrated)",
        },
        describe_point(point, &cal),
        describe_choice(choice, &branches),
        hints
    );
    s.push_str(&failures);
    Ok(s)
}

/// The branch choice and the branches used, in words.
pub fn describe_choice(choice: BranchChoice, used: &std::collections::BTreeMap<String, usize>) -> String {
    let list: Vec<String> = used.iter().map(|(b, n)| format!("{b} ×{n}")).collect();
    let how = match choice {
        BranchChoice::Program => {
            "the program's (each target on its joints' branch where given, else on the branch of the target before)"
                .to_string()
        }
        BranchChoice::Fixed(b) => format!("{b} (requested)"),
        BranchChoice::Each => "each target its own".to_string(),
    };
    format!("{how}: {}", list.join(", "))
}

fn write_row(out: &mut String, c: &Corrected, worst: &mut f64) {
    for v in c.q.iter() {
        let _ = write!(out, "{:.9},", v.to_degrees());
    }
    match c.nominal_error {
        Some(e) => {
            let d = e.fixed_rows::<3>(0).norm();
            *worst = worst.max(d);
            let _ = write!(
                out,
                "{:.6},{:.6},{:.6},{:.6},{:.6},ok",
                e[0],
                e[1],
                e[2],
                d,
                e.fixed_rows::<3>(3).norm().to_degrees()
            );
        }
        None => out.push_str(",,,,,ok (nominal model has no solution)"),
    }
    let _ = writeln!(out, ",\"{}\"", c.branch.map(|b| b.to_string()).unwrap_or_default());
}

/// The joints of solved targets, `Err(())` where a target failed (for the scenarios).
pub fn joints_of(results: Vec<Result<Corrected, Failure>>) -> Vec<Result<nalgebra::SVector<f64, 6>, ()>> {
    results.into_iter().map(|r| r.map(|c| c.q).map_err(|_| ())).collect()
}
