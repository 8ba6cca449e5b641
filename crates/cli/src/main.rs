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
    },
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
        Command::Demo { dir, seed, poses } => commands::demo(&dir, seed, poses),
        Command::Compensate { calibration, targets, out, frame, point, branch, keep_going } => {
            let branch = match branch {
                Some(b) => Some(truepose_ik::Branch::parse(&b).ok_or_else(|| {
                    anyhow::anyhow!("--branch `{b}`: expected shoulder,elbow,wrist as left|right,up|down,noflip|flip")
                })?),
                None => None,
            };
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
