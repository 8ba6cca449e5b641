//! `truepose simulate path`: path mode at several speeds on the virtual cell (see
//! [`crate::pathsim`]): how far the true tool strays from a straight line as the speed grows,
//! beside what bounds it.

use crate::args::TruthOptions;
use anyhow::Result;
use std::fmt::Write as _;
use std::path::PathBuf;

/// Options of `simulate path`.
#[derive(clap::Args, Debug, Clone)]
pub struct PathArgs {
    /// Speeds along the path (mm/s), comma-separated.
    #[arg(long, default_value = "20,50,100,250", value_parser = speeds)]
    pub speeds: SpeedList,
    /// Length of the line (mm), along the base's x axis through the centre of the ISO 9283 cube.
    #[arg(long, default_value_t = 250.0, value_parser = length_mm)]
    pub length_mm: f64,
    /// Calibration file of the cell; without it the virtual cell is calibrated first (30 planned
    /// poses of simulated tracker data, the demo's way).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Seed of the virtual robot and tracker (and of the calibration without --calibration).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The virtual tracker's sample rate (Hz, up to 1000); the virtual cell's (40) when absent.
    #[arg(long, value_parser = crate::args::rate_hz)]
    pub rate_hz: Option<f64>,
    /// Print one JSON document instead of the table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub truth: TruthOptions,
}

/// A list of speeds (mm/s).
#[derive(Debug, Clone)]
pub struct SpeedList(pub Vec<f64>);

fn speeds(s: &str) -> Result<SpeedList, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("`{s}`: speeds in mm/s, comma-separated"))?;
    if v.is_empty() || v.len() > 20 || !v.iter().all(|x| *x > 0.0 && *x <= 1000.0) {
        return Err(format!("`{s}`: 1 to 20 speeds, each 0 < v ≤ 1000 mm/s"));
    }
    Ok(SpeedList(v))
}

fn length_mm(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (10.0..=1000.0).contains(&v) => Ok(v),
        _ => Err(format!("`{s}`: a length in mm, 10 ≤ length ≤ 1000")),
    }
}

/// `truepose simulate path`.
pub fn run(a: &PathArgs) -> Result<String> {
    let mut spec = a.truth.load()?;
    if let Some(r) = a.rate_hz {
        spec.tracker.rate_hz = r;
    }
    let (models, source) = super::iso9283::models_for(&spec, a.calibration.as_deref(), a.seed)?;
    let mut rows = Vec::new();
    for &v in &a.speeds.0 {
        rows.push(crate::pathsim::run_speed(&spec, &models, a.length_mm, v, a.seed)?);
    }
    let c = truepose_controller::Config::default();
    let marker_from_tool = models.calibrated.flange_from_marker().inverse() * models.calibrated.flange_from_tool();
    let (start, _) = crate::pathsim::line(&models, a.length_mm);
    let d = (start * marker_from_tool.inverse()).translation.vector.norm();
    // Path mode filters the samples with a time constant: about tau × rate samples at once.
    let samples = ((c.path_tau_ns as f64 * 1e-9) * spec.tracker.rate_hz).max(1.0) as usize;
    let floor = spec.tracker.floor(d, samples, marker_from_tool.translation.vector.norm());
    if a.json {
        let doc = serde_json::json!({
            "cell": spec.origin, "preset": spec.preset, "calibration": source,
            "length_mm": a.length_mm, "rate_hz": spec.tracker.rate_hz, "floor_mm": floor, "speeds": rows,
        });
        return Ok(serde_json::to_string_pretty(&doc)? + "\n");
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "truepose simulate path: {} (preset {}), a {} mm line through the ISO cube's centre along the base's x axis, path mode with feedback",
        spec.origin, spec.preset, a.length_mm
    );
    let _ = writeln!(s, "  calibration: {source}; the controller, the virtual robot and tracker closed in one thread");
    let _ = writeln!(
        s,
        "  {:>8} {:>14} {:>13} {:>12} {:>22}",
        "mm/s", "lateral mean", "lateral max", "lag mean", "clock est. ± 1σ / true ms"
    );
    for r in &rows {
        let _ = writeln!(
            s,
            "  {:>8.0} {:>11.4} mm {:>10.4} mm {:>9.3} mm {:>10.3} ± {} / {:.3}{}",
            r.speed_mm_s,
            r.lateral_mean_mm,
            r.lateral_max_mm,
            r.lag_mean_mm,
            r.clock_estimated_ms,
            r.clock_sigma_ms.map_or("—".to_owned(), |x| format!("{x:.3}")),
            r.clock_true_ms,
            if r.clock_applied {
                ""
            } else {
                " (not established: used at 1σ ≤ 0.25 ms from 3 blocks; the clocks taken to agree)"
            }
        );
    }
    let _ = writeln!(
        s,
        "  lateral: the true tool's distance from the line while following it; lag: how far it trails the reference\n  {} (the filter's {} ms at {} Hz){}",
        floor.describe(),
        c.path_tau_ns / 1_000_000,
        spec.tracker.rate_hz,
        spec.tracker.stated_accuracy_mm.map_or(String::new(), |x| format!("; the tracker's stated accuracy {x} mm"))
    );
    Ok(s)
}
