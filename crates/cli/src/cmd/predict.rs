//! `truepose predict`: marker poses in the tracker frame for every row of a joints file.

use crate::inputs::DOF;
use anyhow::{Context, Result, anyhow};
use std::path::PathBuf;
use truepose_io::calfile::CalibrationFile;
use truepose_io::{read_joints, write_atomic, write_poses};
use truepose_model::Kinematics;

/// Marker poses in the tracker frame for each row of a joints file.
#[derive(clap::Args, Debug, Clone)]
pub struct PredictArgs {
    /// Calibration file.
    #[arg(long)]
    pub calibration: PathBuf,
    /// Joints file (CSV: q1_deg..q6_deg or q1_rad..q6_rad).
    #[arg(long)]
    pub joints: PathBuf,
    /// Output CSV (x_mm,y_mm,z_mm,qw,qx,qy,qz); standard output when absent.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `truepose predict`: marker poses in the tracker frame for a joints file.
pub fn run(args: &PredictArgs) -> Result<String> {
    let (calibration, joints, out) = (&args.calibration, &args.joints, args.out.as_deref());
    let cal = CalibrationFile::load(calibration)?;
    let model: Kinematics<DOF> = cal.model().map_err(|e| anyhow!("{}: {e}", calibration.display()))?;
    let qs = read_joints::<DOF>(joints)?;
    let poses: Vec<_> = qs.iter().map(|q| model.tracker_from_marker(q)).collect();
    let text = write_poses(&poses);
    match out {
        Some(p) => {
            write_atomic(p, text.as_bytes()).with_context(|| format!("{}: cannot write", p.display()))?;
            Ok(String::new())
        }
        None => Ok(text),
    }
}
