//! `truepose calibrate`: identify the error model from a measurement file and write the
//! calibration file atomically.

use crate::inputs::{DOF, Input, load_cell, load_robot};
use crate::report;
use anyhow::{Result, anyhow, bail};
use std::path::PathBuf;
use truepose_identify::{Identification, IdentifyError, Options, Problem, identify};
use truepose_io::calfile::{CalibrationFile, FORMAT, FORMAT_VERSION, ParameterRecord, ParameterStatus, SourceFile};
use truepose_io::read_measurements;
use truepose_model::{CellDescription, PoseSpec, RobotDescription};

/// For a factory description: the catalogue's name and, per arm parameter, how far the factory
/// rows are from the catalogue's (mm, rad), so that identified + offset is the total.
#[allow(clippy::type_complexity)]
fn factory_offsets(
    robot: &truepose_model::RobotDescription,
) -> Result<Option<(String, Box<dyn Fn(truepose_model::ParamId) -> Option<f64>>)>> {
    use truepose_model::{ParamKind, ParamSite};
    let Some(f) = &robot.factory else { return Ok(None) };
    let cat = truepose_model::factory::StandardDh::catalogue(&f.catalogue)?;
    let cat_rows = cat.to_description("catalogue", &cat, (-360.0, 360.0))?.joints;
    let rows = robot.joints.clone();
    let off = move |p: truepose_model::ParamId| -> Option<f64> {
        let ParamSite::Joint(j) = p.site else { return Some(0.0) };
        let (r, c) = (rows.get(j as usize)?, cat_rows.get(j as usize)?);
        Some(match p.kind {
            ParamKind::Alpha => (r.alpha_deg - c.alpha_deg).to_radians(),
            ParamKind::A => r.a_mm - c.a_mm,
            ParamKind::D => r.d_mm - c.d_mm,
            ParamKind::Theta => (r.theta_deg - c.theta_deg).to_radians(),
            ParamKind::Beta => (r.beta_deg - c.beta_deg).to_radians(),
            _ => 0.0,
        })
    };
    Ok(Some((f.catalogue.clone(), Box::new(off))))
}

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
    /// Write the calibration even when the fit is untrustworthy (non-finite, rank-deficient,
    /// or a variance factor beyond the bound); the file records why, and every command that loads
    /// it warns.
    #[arg(long)]
    pub accept_poor_fit: bool,
    /// The tracker's stated accuracy (mm, 3-D RMS: its systematic error and its noise): the
    /// output then says how much of the residual it explains — a calibration from a tracker
    /// cannot be better than the tracker.
    #[arg(long, value_parser = positive_mm)]
    pub tracker_accuracy_mm: Option<f64>,
}

impl CalibrateArgs {
    /// `calibrate --robot R --cell C --data D --out O` with every other flag at its default.
    pub fn new(robot: PathBuf, cell: PathBuf, data: PathBuf, out: PathBuf) -> Self {
        Self { robot, cell, data, out, no_robust: false, accept_poor_fit: false, tracker_accuracy_mm: None }
    }
}

fn positive_mm(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("`{s}`: a number (mm)"))?;
    if v > 0.0 && v <= 100.0 { Ok(v) } else { Err(format!("{v}: 0 < accuracy ≤ 100 mm")) }
}

/// The tracker's share of the residual: its stated accuracy `a` (mm, 3-D RMS) against the
/// residuals' 3-D position RMS `rms`.
pub fn tracker_share(rms: f64, a: f64) -> String {
    let vf = (rms / a).powi(2);
    let rest = (rms * rms - a * a).max(0.0).sqrt();
    format!(
        "  the tracker's stated accuracy {a:.4} mm (3-D) against the residuals' {rms:.4} mm RMS: variance factor {vf:.3}{}\n",
        if vf <= 1.0 {
            " — the tracker explains the whole residual (part of its error went into the parameters: a calibration from it is no better than it)".to_owned()
        } else {
            format!(" — the tracker explains {:.0} %; the model or the robot leaves {rest:.4} mm beyond it", 100.0 / vf)
        }
    )
}

/// A variance factor beyond this (the residuals' RMS more than 5× the stated noise) means the
/// model or the noise figures do not fit the data.
pub const MAX_VARIANCE_FACTOR: f64 = 25.0;

/// Why a fit cannot be trusted, with what to do about it; empty when it can.
pub fn verdict(id: &Identification<DOF>) -> Vec<String> {
    let mut why = Vec::new();
    let (f, a) = (&id.fit, &id.analysis);
    if !(f.initial_cost.is_finite() && f.final_cost.is_finite()) {
        why.push(format!(
            "the cost is not finite ({} -> {}): check the units and the noise figures (sigmas) of the cell file",
            f.initial_cost, f.final_cost
        ));
    }
    if id.estimates.iter().any(|e| !(e.value.is_finite() && e.sigma.is_finite()))
        || id.errors.as_slice().iter().any(|v| !v.is_finite())
    {
        why.push("some identified parameters are not finite: check the data's units and the sigmas".into());
    }
    if a.rank < a.model_rank {
        why.push(format!(
            "the data identify {} of the model's {} independent parameters: measure more poses, spread over the joint ranges",
            a.rank, a.model_rank
        ));
    }
    if !(f.variance_factor <= MAX_VARIANCE_FACTOR) {
        why.push(format!(
            "the variance factor is {:.3} (bound {MAX_VARIANCE_FACTOR}): the residuals are far beyond the stated noise — the model does not fit (tilted axes? use config/robots/ur10.toml), or the sigmas are too small, or the data are in the wrong units",
            f.variance_factor
        ));
    }
    why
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
        covariance: (id.covariance.len() == id.estimates.len() * id.estimates.len()
            && id.covariance.iter().all(|v| v.is_finite()))
        .then(|| {
            let ids: Vec<_> = id.estimates.iter().map(|e| e.id).collect();
            CalibrationFile::covariance_record(&ids, &id.covariance)
        }),
        poor_fit: None,
    })
}

/// `truepose calibrate`: identify from a measurement file and write the calibration atomically.
/// Returns the report text.
pub fn run(args: &CalibrateArgs) -> Result<String> {
    let out = truepose_io::check_output(&args.out, &[&args.robot, &args.cell, &args.data])?;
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
    let poor = verdict(&id);
    if !poor.is_empty() && !args.accept_poor_fit {
        bail!(
            "{}: refused to write an untrustworthy calibration (nothing written; --accept-poor-fit writes it anyway, marked):\n  - {}",
            args.out.display(),
            poor.join("\n  - ")
        );
    }
    let mut file = calibration_file(
        &robot,
        &cell,
        SourceFile { path: args.data.display().to_string(), sha256: data.sha256.clone() },
        data.measurements.len(),
        &id,
    )?;
    file.poor_fit = (!poor.is_empty()).then(|| poor.clone());
    file.save(&out)?;
    if let Some(w) = file.poor_fit_warning(&args.out) {
        eprintln!("{w}");
    }
    let mut s = String::new();
    s.push_str(&format!(
        "truepose calibrate: {} ({}), {} {} measurements from {}\n",
        robot.value.name,
        args.robot.display(),
        data.measurements.len(),
        if data.full_pose { "full-pose" } else { "position-only" },
        args.data.display()
    ));
    s.push_str(&format!(
        "  nominal base frame (tracker_from_base the errors are relative to): {}\n",
        match id.base_source {
            truepose_identify::BaseSource::Cell => "the cell file's",
            truepose_identify::BaseSource::FirstMeasurement => "estimated from the first full-pose measurement",
            truepose_identify::BaseSource::PointFit => "estimated by a point fit of every position",
        }
    ));
    s.push_str(&report::identifiability(&id.analysis));
    match factory_offsets(&robot.value)? {
        Some((cat, offset)) => {
            s.push_str(&format!(
                "Identified errors (value ± 1σ; a group's value is its combination), relative to the factory model: what the\n  factory calibration missed; `vs {cat}`: the total relative to the catalogue robot (the factory's own deltas plus those):\n"
            ));
            s.push_str(&report::parameters_with(&id, None, Some((&format!("vs {cat}"), &offset))));
        }
        None => {
            s.push_str("Identified errors (value ± 1σ; a group's value is its combination):\n");
            s.push_str(&report::parameters(&id, None));
        }
    }
    s.push_str(&report::fit(&id.fit, Some(&data.lines)));
    if let Some(a) = args.tracker_accuracy_mm {
        s.push_str(&tracker_share(id.fit.rms_position_mm, a));
    }
    s.push_str(&format!("wrote {}\n", args.out.display()));
    Ok(s)
}
