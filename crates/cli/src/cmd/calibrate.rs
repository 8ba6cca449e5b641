//! `truepose calibrate`: identify the error model from a measurement file and write the
//! calibration file atomically.

use crate::inputs::{DOF, Input, load_cell, load_robot};
use crate::report;
use anyhow::{Result, anyhow};
use std::path::PathBuf;
use truepose_identify::{Identification, IdentifyError, Options, Problem, identify};
use truepose_io::calfile::{CalibrationFile, FORMAT, FORMAT_VERSION, ParameterRecord, ParameterStatus, SourceFile};
use truepose_io::read_measurements;
use truepose_model::{CellDescription, PoseSpec, RobotDescription};

/// Identify the error model from a measurement file and write a calibration file.
#[derive(clap::Args, Debug, Clone)]
pub struct CalibrateArgs {
    /// Robot description (TOML), e.g. config/robots/ur10.toml.
    #[arg(long)]
    pub robot: PathBuf,
    /// Cell description (TOML), e.g. config/cells/paper.toml.
    #[arg(long)]
    pub cell: PathBuf,
    /// Measurement file (CSV: q1_deg..q6_deg,x_mm,y_mm,z_mm[,qw,qx,qy,qz]).
    #[arg(long)]
    pub data: PathBuf,
    /// Calibration file to write (JSON), atomically.
    #[arg(long)]
    pub out: PathBuf,
    /// Plain least squares: no Huber loss, no outlier exclusion.
    #[arg(long)]
    pub no_robust: bool,
}

/// The calibration file for an identification.
pub fn calibration_file(
    robot: &Input<RobotDescription>,
    cell: &Input<CellDescription>,
    dataset: SourceFile,
    poses: usize,
    id: &Identification<DOF>,
) -> Result<CalibrationFile> {
    let a = &id.analysis;
    let parameters = a
        .candidates
        .iter()
        .map(|&p| {
            let u = p.unit();
            let est = id.estimates.iter().find(|e| e.id == p);
            let status = if est.is_some() {
                ParameterStatus::Estimated
            } else if a.unobservable.contains(&p) {
                ParameterStatus::Unobservable
            } else {
                ParameterStatus::Grouped
            };
            ParameterRecord {
                name: p.to_string(),
                unit: u.surface_name().into(),
                value: u.to_surface(id.errors.get(p)),
                sigma: est.map(|e| u.to_surface(e.sigma)),
                status,
                carries: a.combination_of(p).map(|c| c.label()),
            }
        })
        .collect();
    Ok(CalibrationFile {
        format: FORMAT.into(),
        format_version: FORMAT_VERSION,
        created_by: format!("truepose {}", env!("CARGO_PKG_VERSION")),
        robot: robot.source.clone(),
        cell: cell.source.clone(),
        dataset,
        dataset_poses: poses,
        robot_description: robot.value.clone(),
        cell_description: cell.value.clone(),
        tracker_from_base_nominal: PoseSpec::from_pose(&id.frames.tracker_from_base),
        base_source: serde_json::to_value(id.base_source)?.as_str().unwrap_or("cell").to_owned(),
        parameters,
        identifiability: serde_json::to_value(&id.analysis)?,
        fit: serde_json::to_value(&id.fit)?,
    })
}

/// `truepose calibrate`: identify from a measurement file and write the calibration atomically.
/// Returns the report text.
pub fn run(args: &CalibrateArgs) -> Result<String> {
    let robot = load_robot(&args.robot)?;
    let cell = load_cell(&args.cell)?;
    let data = read_measurements::<DOF>(&args.data)?;
    let robust = !args.no_robust;
    let options = Options { robust, exclude_outliers: robust, ..Options::default() };
    let id = identify(&Problem { robot: &robot.value, cell: &cell.value, data: &data.measurements }, &options)
        .map_err(|e| match e {
            IdentifyError::NonFinite { index } => {
                anyhow!(
                    "{}: line {}: non-finite value",
                    args.data.display(),
                    data.lines.get(index).copied().unwrap_or(0)
                )
            }
            e => anyhow!("{}: {e}", args.data.display()),
        })?;
    let file = calibration_file(
        &robot,
        &cell,
        SourceFile { path: args.data.display().to_string(), sha256: data.sha256.clone() },
        data.measurements.len(),
        &id,
    )?;
    file.save(&args.out)?;
    let mut s = String::new();
    s.push_str(&format!(
        "truepose calibrate: {} ({}), {} {} measurements from {}\n",
        robot.value.name,
        args.robot.display(),
        data.measurements.len(),
        if data.full_pose { "full-pose" } else { "position-only" },
        args.data.display()
    ));
    s.push_str(&format!("  nominal base: {:?}\n", id.base_source));
    s.push_str(&report::identifiability(&id.analysis));
    s.push_str("Identified errors (value ± 1σ; a group's value is its combination):\n");
    s.push_str(&report::parameters(&id, None));
    s.push_str(&report::fit(&id.fit, Some(&data.lines)));
    s.push_str(&format!("wrote {}\n", args.out.display()));
    Ok(s)
}
