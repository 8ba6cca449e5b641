//! Program correction: joints from the calibrated model for every target of an offline program,
//! beside the deviation the robot's nominal model would have had there.

use anyhow::{Context, Result, anyhow, bail};
use nalgebra::{SVector, Vector6};
use std::fmt::Write as _;
use std::path::PathBuf;
use truepose_ik::{Branch, IkError, Solver, UrGeometry};
use truepose_io::calfile::CalibrationFile;
use truepose_io::{read_poses, write_atomic};
use truepose_model::pose::{Pose, pose_error};
use truepose_model::{ErrorParams, Kinematics, NominalFrames, Point};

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

/// One solved target.
#[derive(Debug, Clone, Copy)]
pub struct Corrected {
    /// Joints from the calibrated model (rad).
    pub q: SVector<f64, 6>,
    /// Error the nominal model's joints would leave at this target, on the calibrated robot:
    /// `[Δp (mm); Δr (rad)]` in the tracker frame; `None` when the nominal model has no solution.
    pub nominal_error: Option<Vector6<f64>>,
}

/// The calibrated and the nominal model of a calibration file.
#[derive(Debug, Clone)]
pub struct Models {
    /// Calibrated.
    pub calibrated: Kinematics<6>,
    /// Nominal (robot file values and nominal frames): what the robot controller uses.
    pub nominal: Kinematics<6>,
    /// Closed-form seed geometry.
    pub ur: Option<UrGeometry>,
}

impl Models {
    /// From a calibration file.
    pub fn from_file(cal: &CalibrationFile) -> Result<Self> {
        let calibrated: Kinematics<6> = cal.model()?;
        let frames: NominalFrames = *calibrated.nominal_frames();
        let nominal = Kinematics::new(&cal.robot_description, &frames, &ErrorParams::zeros(6))?;
        Ok(Self { calibrated, nominal, ur: UrGeometry::from_robot(&cal.robot_description) })
    }
}

/// Solves every target in order: the first (and any after a failure) from the closed-form seed
/// on `branch` (or, without one, on the first of the eight branches that solves it), the rest
/// warm-started from the previous solution so that the program stays on one branch and moves
/// smoothly. A target that cannot be solved is an `Err` with its reason; nothing is made up.
pub fn correct(
    models: &Models,
    point: Point,
    targets: &[Pose],
    branch: Option<Branch>,
) -> Vec<Result<Corrected, IkError>> {
    let solver = Solver::new(&models.calibrated, point, models.ur);
    let nominal = Solver::new(&models.nominal, point, models.ur);
    let mut prev: Option<SVector<f64, 6>> = None;
    let mut used = branch;
    targets
        .iter()
        .map(|t| {
            let seeded = |b: Branch| solver.solve_branch(t, b);
            let sol = match (prev, used) {
                (Some(p), b) => solver.solve_near(t, &p).or_else(|e| b.map_or(Err(e), seeded)),
                (None, Some(b)) => seeded(b),
                (None, None) => {
                    let mut first = Err(IkError::Unreachable);
                    for b in Branch::ALL {
                        first = seeded(b);
                        if first.is_ok() {
                            used = Some(b);
                            break;
                        }
                    }
                    first
                }
            };
            match sol {
                Ok(s) => {
                    prev = Some(s.q);
                    let b = used.or_else(|| solver.branch_of(&s.q));
                    let nominal_error = b
                        .and_then(|b| nominal.solve_branch(t, b).ok())
                        .map(|n| pose_error(t, &models.calibrated.tracker_from(point, &n.q)));
                    Ok(Corrected { q: s.q, nominal_error })
                }
                Err(e) => {
                    prev = None;
                    Err(e)
                }
            }
        })
        .collect()
}

/// Joints from the calibrated model for every target of an offline program.
#[derive(clap::Args, Debug, Clone)]
pub struct CompensateArgs {
    /// Calibration file.
    #[arg(long)]
    pub calibration: PathBuf,
    /// Targets (CSV: x_mm,y_mm,z_mm,qw,qx,qy,qz).
    #[arg(long)]
    pub targets: PathBuf,
    /// Output joints CSV (q1_deg..q6_deg, nominal deviation, status), written atomically.
    #[arg(long)]
    pub out: PathBuf,
    /// Frame the targets are given in.
    #[arg(long, value_enum, default_value = "tracker")]
    pub frame: TargetFrame,
    /// Point the targets refer to.
    #[arg(long, value_enum, default_value = "marker")]
    pub point: TargetPoint,
    /// IK branch as shoulder,elbow,wrist: left|right,up|down,noflip|flip; automatic when absent.
    #[arg(long, value_parser = crate::args::branch)]
    pub branch: Option<Branch>,
    /// Write the output even if some targets fail (their rows carry the reason, no joints).
    #[arg(long)]
    pub keep_going: bool,
}

/// `truepose compensate`. Returns the summary text.
pub fn run(args: &CompensateArgs) -> Result<String> {
    let out_path = truepose_io::check_output(&args.out, &[&args.calibration, &args.targets])?;
    let cal = CalibrationFile::load(&args.calibration)?;
    if let Some(w) = cal.poor_fit_warning(&args.calibration) {
        eprintln!("{w}");
    }
    let models = Models::from_file(&cal).map_err(|e| anyhow!("{}: {e}", args.calibration.display()))?;
    let rows = read_poses(&args.targets)?;
    let targets: Vec<Pose> = rows
        .iter()
        .map(|(p, _)| match args.frame {
            TargetFrame::Tracker => *p,
            TargetFrame::Base => models.calibrated.tracker_from_base() * p,
        })
        .collect();
    let results = correct(&models, args.point.point(), &targets, args.branch);
    // The last check before joints leave for a program: within the robot's limits.
    let results: Vec<Result<Corrected, IkError>> = results
        .into_iter()
        .map(|r| match r {
            Ok(c) if !models.calibrated.within_limits(&c.q) => {
                let joint = (0..6)
                    .find(|&j| {
                        let (lo, hi) = models.calibrated.limits()[j];
                        !(c.q[j] >= lo && c.q[j] <= hi)
                    })
                    .unwrap_or(0);
                Err(IkError::JointLimit { joint: joint as u8 + 1, value_deg: c.q[joint].to_degrees() })
            }
            r => r,
        })
        .collect();
    let mut out = String::with_capacity(160 * results.len() + 200);
    out.push_str("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,nominal_dx_mm,nominal_dy_mm,nominal_dz_mm,nominal_error_mm,nominal_error_deg,status\n");
    let mut failures = String::new();
    let (mut nfail, mut worst) = (0usize, 0.0f64);
    for (r, (_, line)) in results.iter().zip(&rows) {
        match r {
            Ok(c) => {
                for v in c.q.iter() {
                    let _ = write!(out, "{:.9},", v.to_degrees());
                }
                match c.nominal_error {
                    Some(e) => {
                        let d = e.fixed_rows::<3>(0).norm();
                        worst = worst.max(d);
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
                out.push('\n');
            }
            Err(e) => {
                nfail += 1;
                let _ = writeln!(failures, "{}: line {line}: {e}", args.targets.display());
                let _ = writeln!(out, ",,,,,,,,,,,{}", e.to_string().replace(',', ";"));
            }
        }
    }
    if nfail > 0 && !args.keep_going {
        bail!(
            "{nfail} of {} targets cannot be solved (nothing written; --keep-going writes the others):\n{failures}",
            rows.len()
        );
    }
    write_atomic(&out_path, out.as_bytes()).with_context(|| format!("{}: cannot write", args.out.display()))?;
    let mut s = format!(
        "truepose compensate: {} targets from {} -> {} ({} solved, {} failed); the nominal model would have missed them by up to {:.3} mm\n",
        rows.len(),
        args.targets.display(),
        args.out.display(),
        rows.len() - nfail,
        nfail,
        worst
    );
    s.push_str(&failures);
    Ok(s)
}
