//! The commands, as functions the binary and the tests share.

use crate::report;
use crate::scenario::Scenario;
use anyhow::{Context, Result, anyhow, bail};
use std::path::{Path, PathBuf};
use truepose_identify::{Identification, IdentifyError, Options, Problem, identify};
use truepose_io::calfile::{CalibrationFile, FORMAT, FORMAT_VERSION, ParameterRecord, ParameterStatus, SourceFile};
use truepose_io::hash::sha256_hex;
use truepose_io::{read_joints, read_measurements, write_atomic, write_poses};
use truepose_model::{CellDescription, Kinematics, PoseSpec, RobotDescription};

/// Joint count this build of the CLI handles (the model crate is generic).
pub const DOF: usize = 6;

/// A robot or cell input: its description and where it came from.
#[derive(Debug, Clone)]
pub struct Input<T> {
    /// The parsed description.
    pub value: T,
    /// Path and hash.
    pub source: SourceFile,
}

/// Reads a robot file.
pub fn load_robot(path: &Path) -> Result<Input<RobotDescription>> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read robot file", path.display()))?;
    let text =
        String::from_utf8(bytes.clone()).map_err(|_| anyhow!("{}: robot file is not UTF-8 text", path.display()))?;
    let robot = RobotDescription::from_toml_str(&text, path)?;
    if robot.dof() != DOF {
        bail!(
            "{}: the robot has {} joints; this build of truepose handles {DOF}-joint robots",
            path.display(),
            robot.dof()
        );
    }
    Ok(Input { value: robot, source: SourceFile { path: path.display().to_string(), sha256: sha256_hex(&bytes) } })
}

/// Reads a cell file.
pub fn load_cell(path: &Path) -> Result<Input<CellDescription>> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read cell file", path.display()))?;
    let text =
        String::from_utf8(bytes.clone()).map_err(|_| anyhow!("{}: cell file is not UTF-8 text", path.display()))?;
    let cell = CellDescription::from_toml_str(&text, path)?;
    Ok(Input { value: cell, source: SourceFile { path: path.display().to_string(), sha256: sha256_hex(&bytes) } })
}

/// Options of `truepose calibrate`.
#[derive(Debug, Clone)]
pub struct CalibrateArgs {
    /// Robot file.
    pub robot: PathBuf,
    /// Cell file.
    pub cell: PathBuf,
    /// Measurement file.
    pub data: PathBuf,
    /// Output calibration file.
    pub out: PathBuf,
    /// Huber loss and outlier exclusion.
    pub robust: bool,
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
pub fn calibrate(args: &CalibrateArgs) -> Result<String> {
    let robot = load_robot(&args.robot)?;
    let cell = load_cell(&args.cell)?;
    let data = read_measurements::<DOF>(&args.data)?;
    let options = Options { robust: args.robust, exclude_outliers: args.robust, ..Options::default() };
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

/// `truepose predict`: marker poses in the tracker frame for a joints file.
pub fn predict(calibration: &Path, joints: &Path, out: Option<&Path>) -> Result<String> {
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

/// Options of `truepose simulate`.
#[derive(Debug, Clone)]
pub struct SimulateArgs {
    /// First seed.
    pub seed: u64,
    /// Seeds to sweep (1 = a single detailed run).
    pub seeds: usize,
    /// Calibration poses.
    pub poses: usize,
    /// Tracker noise.
    pub noise: truepose_sim::NoiseModel,
    /// Machine-readable output.
    pub json: bool,
    /// Write the simulated measurement file here.
    pub save_data: Option<PathBuf>,
}

fn scenario_text(title: &str, sc: &Scenario, args: &SimulateArgs) -> Result<String> {
    let mut s = String::new();
    s.push_str(&format!(
        "{title}\n  truth: {} + injected errors; fitted model: {} ({} parameters)\n  {} poses, noise {:?} ±{} mm / ±{}° per axis, seed {}\n\n",
        sc.truth_robot.name,
        sc.fit_robot.name,
        truepose_model::params::active_params(&sc.fit_robot).len(),
        sc.poses,
        sc.noise.kind,
        sc.noise.position_mm,
        sc.noise.orientation_deg,
        args.seed
    ));
    if args.seeds > 1 {
        let sw = sc.sweep(args.seed, args.seeds)?;
        if args.json {
            return Ok(serde_json::to_string_pretty(&sw)? + "\n");
        }
        s.push_str(&format!(
            "Held-out error against the noise-free truth after calibration, over {} seeds ({}..{}), {} held-out poses each:\n",
            sw.seeds,
            sw.first_seed,
            sw.first_seed + sw.seeds as u64 - 1,
            crate::scenario::HELD_OUT_POSES
        ));
        s.push_str(&format!(
            "  {:<10} {:>8} {:>8} {:>8}   {:>7} {:>7} {:>7}\n",
            "", "x mm", "y mm", "z mm", "rx deg", "ry deg", "rz deg"
        ));
        let row = |name: &str, p: [f64; 3], r: [f64; 3]| {
            format!(
                "  {name:<10} {:>8.4} {:>8.4} {:>8.4}   {:>7.4} {:>7.4} {:>7.4}\n",
                p[0], p[1], p[2], r[0], r[1], r[2]
            )
        };
        s.push_str(&row("mean", sw.position_mean_mm, sw.orientation_mean_deg));
        s.push_str(&row("p95", sw.position_p95_mm, sw.orientation_p95_deg));
        s.push_str(&format!(
            "  mean 3-D position error {:.4} mm; ranks seen {:?}; seeds with outliers {}\n",
            sw.position_norm_mean_mm, sw.ranks, sw.seeds_with_outliers
        ));
        return Ok(s);
    }
    let o = sc.run(args.seed)?;
    if let Some(p) = &args.save_data {
        write_atomic(p, truepose_io::write_measurements(&o.data).as_bytes())
            .with_context(|| format!("{}: cannot write", p.display()))?;
    }
    if args.json {
        let v = serde_json::json!({
            "seed": o.seed,
            "identifiability": o.identification.analysis,
            "estimates": o.identification.estimates.iter().map(|e| {
                let u = e.id.unit();
                serde_json::json!({
                    "name": e.id.to_string(),
                    "carries": report::label(&o.identification.analysis, e.id).0,
                    "unit": u.surface_name(),
                    "injected": u.to_surface(sc.injected(&o.identification, e.id)),
                    "identified": u.to_surface(e.value),
                    "sigma": u.to_surface(e.sigma),
                })
            }).collect::<Vec<_>>(),
            "accuracy": o.accuracy,
            "held_out_position_norm_mm": {"nominal": o.held_out_norm_mm[0], "calibrated": o.held_out_norm_mm[1]},
            "fit": o.identification.fit,
        });
        return Ok(serde_json::to_string_pretty(&v)? + "\n");
    }
    s.push_str(&report::identifiability(&o.identification.analysis));
    s.push('\n');
    s.push_str("Injected versus identified errors (groups summed, as the paper's Table 10):\n");
    let inj = |p| sc.injected(&o.identification, p);
    s.push_str(&report::parameters(&o.identification, Some(&inj)));
    s.push('\n');
    s.push_str(&report::accuracy(&o.accuracy));
    s.push_str(&format!(
        "  mean 3-D position error on held-out poses vs truth: nominal {:.4} mm, calibrated {:.4} mm\n\n",
        o.held_out_norm_mm[0], o.held_out_norm_mm[1]
    ));
    s.push_str(&report::fit(&o.identification.fit, None));
    Ok(s)
}

/// `truepose simulate paper`.
pub fn simulate_paper(args: &SimulateArgs) -> Result<String> {
    let sc = Scenario { poses: args.poses, noise: args.noise, ..Scenario::paper() };
    scenario_text("truepose simulate paper: the simulation study of Liu et al. (2020) on the virtual UR10", &sc, args)
}

/// `truepose simulate tilt`: a truth with Hayati tilts fitted with both shipped models.
pub fn simulate_tilt(args: &SimulateArgs, tilts_deg: [f64; 2]) -> Result<String> {
    let mut s = String::new();
    for (robot, what) in [
        (truepose_model::builtin::ur10(), "complete model config/robots/ur10.toml"),
        (truepose_model::builtin::ur10_paper(), "paper's model config/robots/ur10-paper.toml"),
    ] {
        let sc = Scenario { poses: args.poses, noise: args.noise, ..Scenario::tilted(tilts_deg, robot) };
        let title = format!(
            "truepose simulate tilt: joints 3 and 4 tilted by {}° and {}° (Hayati β), fitted with the {what}",
            tilts_deg[0], tilts_deg[1]
        );
        s.push_str(&scenario_text(&title, &sc, &SimulateArgs { save_data: None, ..args.clone() })?);
        s.push('\n');
    }
    Ok(s)
}

/// `truepose demo`: the whole pipeline on the virtual cell, through real files in `dir`.
pub fn demo(dir: &Path, seed: u64, poses: usize, online: bool) -> Result<String> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create the demo directory", dir.display()))?;
    let robot_path = dir.join("ur10.toml");
    let cell_path = dir.join("paper.toml");
    write_atomic(&robot_path, truepose_model::builtin::UR10_TOML.as_bytes())?;
    write_atomic(&cell_path, truepose_model::builtin::PAPER_CELL_TOML.as_bytes())?;
    // The virtual cell: the complete UR10 with the paper's errors and small tilts on joints 3, 4.
    let sc = Scenario { poses, ..Scenario::tilted([0.12, -0.08], truepose_model::builtin::ur10()) };
    let (cell, data) = sc.measure(seed)?;
    let meas = dir.join("meas.csv");
    write_atomic(&meas, truepose_io::write_measurements(&data).as_bytes())?;
    let cal = dir.join("cal.json");
    let mut s = String::from("truepose demo: virtual UR10 + simulated tracker -> calibrate -> predict\n\n");
    s.push_str(&format!("1. measured {poses} poses on the virtual cell -> {}\n\n2. ", meas.display()));
    s.push_str(&calibrate(&CalibrateArgs {
        robot: robot_path,
        cell: cell_path,
        data: meas,
        out: cal.clone(),
        robust: true,
    })?);
    // Held-out configurations, predicted from the calibration file, compared with the truth.
    let mut r = truepose_sim::rng(seed ^ 0x5eed);
    let held = truepose_sim::random_configurations(cell.truth.limits(), crate::scenario::HELD_OUT_POSES, &mut r);
    let joints = dir.join("joints.csv");
    let mut jt = String::from("q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n");
    for q in &held {
        let row: Vec<String> = q.iter().map(|v| format!("{:.9}", v.to_degrees())).collect();
        jt.push_str(&row.join(","));
        jt.push('\n');
    }
    write_atomic(&joints, jt.as_bytes())?;
    let predicted = dir.join("predicted.csv");
    predict(&cal, &joints, Some(&predicted))?;
    let calfile = CalibrationFile::load(&cal)?;
    let calibrated: Kinematics<DOF> = calfile.model()?;
    let nominal = Kinematics::<DOF>::new(
        &calfile.robot_description,
        calibrated.nominal_frames(),
        &truepose_model::ErrorParams::zeros(DOF),
    )?;
    let ba = crate::scenario::BeforeAfter {
        nominal: truepose_identify::PerAxis::against_model(&nominal, &cell.truth, &held),
        calibrated: truepose_identify::PerAxis::against_model(&calibrated, &cell.truth, &held),
    };
    s.push_str(&format!(
        "\n3. predicted {} held-out poses from {} -> {}\n   error against the virtual robot's true poses (x y z mm, rx ry rz deg):\n",
        held.len(),
        cal.display(),
        predicted.display()
    ));
    for (name, p) in [("nominal", &ba.nominal), ("calibrated", &ba.calibrated)] {
        let r = p.orientation_deg.unwrap_or([0.0; 3]);
        s.push_str(&format!(
            "     {name:<11} {:>7.4} {:>7.4} {:>7.4}   {:>6.4} {:>6.4} {:>6.4}\n",
            p.position_mm[0], p.position_mm[1], p.position_mm[2], r[0], r[1], r[2]
        ));
    }

    // 4. Multi-hole insertion: the offline program as a targets file, compensated through the
    //    calibration file, executed on the virtual robot.
    let plate = crate::multihole::Plate::default();
    let holes = crate::multihole::holes(nominal.tracker_from_base(), &plate);
    let program: Vec<truepose_model::Pose> = holes.iter().flat_map(|h| crate::multihole::program(h, &plate)).collect();
    let targets = dir.join("holes.csv");
    write_atomic(&targets, write_poses(&program).as_bytes())?;
    let hole_joints = dir.join("hole-joints.csv");
    let summary = crate::compensate::compensate(&crate::compensate::CompensateArgs {
        calibration: cal.clone(),
        targets: targets.clone(),
        out: hole_joints.clone(),
        frame: crate::compensate::TargetFrame::Tracker,
        point: crate::compensate::TargetPoint::Tool,
        branch: Some(crate::multihole::BRANCH),
        keep_going: false,
    })?;
    let calibrated_q = read_joints::<DOF>(&hole_joints)?;
    let models = crate::compensate::Models {
        calibrated: nominal.clone(),
        nominal: nominal.clone(),
        ur: truepose_ik::UrGeometry::from_robot(&calfile.robot_description),
    };
    let nominal_q: Vec<_> =
        crate::compensate::correct(&models, truepose_model::Point::Tool, &program, Some(crate::multihole::BRANCH))
            .into_iter()
            .map(|r| r.map(|c| c.q).map_err(|_| ()))
            .collect();
    let mut rng = truepose_sim::rng(seed ^ 0x401e);
    let calibrated_ex = crate::multihole::execute(
        &cell.truth,
        &calibrated_q.into_iter().map(Ok).collect::<Vec<_>>(),
        &holes,
        &plate,
        &mut rng,
    );
    let nominal_ex = crate::multihole::execute(&cell.truth, &nominal_q, &holes, &plate, &mut rng);
    s.push_str(&format!(
        "\n4. multi-hole insertion: {} holes ({} targets) -> {}\n   {}",
        holes.len(),
        program.len(),
        targets.display(),
        summary
    ));
    s.push_str(&format!(
        "   executed on the virtual robot (clearance {} mm, axis tolerance {}°, repeatability ±{} mm):\n",
        plate.clearance_mm, plate.angle_tol_deg, plate.repeatability_mm
    ));
    for (name, e) in [("nominal", &nominal_ex), ("calibrated", &calibrated_ex)] {
        s.push_str(&format!(
            "     {name:<11} {:>2}/{} holes succeed; lateral error mean {:.4} mm, max {:.4} mm; axis error mean {:.4}°\n",
            e.succeeded, e.holes, e.lateral_mean_mm, e.lateral_max_mm, e.angle_mean_deg
        ));
    }
    if !online {
        return Ok(s);
    }

    // 5. Online: the three processes (virtual robot with compliance, thermal growth and servo
    //    lag; tracker simulator at 1 kHz; controller at 500 Hz) over iceoryx2, the same program.
    s.push_str("\n5. online: virtual-robot + tracker-sim + run over shared memory, the same program\n");
    let mut rows = Vec::new();
    for (name, feedback) in [("offline (calibrated model only)", false), ("online (tracker feedback)", true)] {
        let exe = std::env::current_exe()?;
        // The loop spins the last 1000 µs before each deadline, taking the inputs as they arrive
        // (no real-time priority or pinning: `bench/` measures those).
        let extra: &[&str] = if feedback { &["--spin-us", "1000"] } else { &["--spin-us", "1000", "--no-feedback"] };
        let cell_run = crate::online::run_cell(
            &exe,
            dir,
            if feedback { "online" } else { "offline" },
            &cal,
            &targets,
            extra,
            &[],
        )?;
        let (mut worst, mut sum, mut worst_deg, mut ok, mut n) = (0.0f64, 0.0, 0.0f64, 0, 0);
        for h in 0..holes.len() {
            let mut hole_ok = true;
            for k in [1usize, 2] {
                let i = 4 * h + k;
                let Some(truth) = cell_run.truth_at_target(i) else {
                    hole_ok = false;
                    continue;
                };
                let (lat, _, ang) = crate::multihole::errors_of(&truth, &program[i]);
                let e = (truth.translation.vector - program[i].translation.vector).norm();
                worst = worst.max(e);
                worst_deg = worst_deg.max(ang);
                sum += e;
                n += 1;
                hole_ok &= lat < plate.clearance_mm && ang < plate.angle_tol_deg;
            }
            ok += usize::from(hole_ok);
        }
        rows.push((name, ok, sum / n.max(1) as f64, worst, worst_deg, cell_run.report.clone()));
        s.push_str(&format!("   {}", cell_run.summary));
    }
    s.push_str(&format!(
        "\n   true tool error at hole entry and full depth, {} holes (virtual robot's ground truth):\n   {:<34} {:>7} {:>10} {:>10} {:>10}\n",
        holes.len(),
        "",
        "holes",
        "mean mm",
        "max mm",
        "max deg"
    ));
    s.push_str(&format!(
        "   {:<34} {:>3}/{:<3} {:>10.4} {:>10.4} {:>10.4}   (lateral error; geometric truth only)\n",
        "before (nominal model)",
        nominal_ex.succeeded,
        nominal_ex.holes,
        nominal_ex.lateral_mean_mm,
        nominal_ex.lateral_max_mm,
        nominal_ex.angle_max_deg
    ));
    for (name, ok, mean, worst, worst_deg, _) in &rows {
        s.push_str(&format!("   {name:<34} {ok:>3}/{:<3} {mean:>10.4} {worst:>10.4} {worst_deg:>10.4}\n", holes.len()));
    }
    if let Some((_, _, _, _, _, r)) = rows.last() {
        s.push_str(&format!(
            "   online loop (1000 µs spin, unpinned, normal priority; bench/README.md: pinned and busy-polling): compute per cycle (deadline → command) p50 {:.1} µs, p99.9 {:.1} µs; all work p50 {:.1} µs, p99.9 {:.1} µs\n",
            r.compute.p50_us, r.compute.p999_us, r.work.p50_us, r.work.p999_us
        ));
        s.push_str(&format!(
            "   tracker exposure → command p50 {:.2} ms, p99 {:.2} ms\n",
            r.exposure_to_command.p50_us / 1e3,
            r.exposure_to_command.p99_us / 1e3
        ));
    }
    Ok(s)
}
