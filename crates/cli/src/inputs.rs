//! Loading the files every command reads: robot and cell descriptions (with their source and
//! hash, for the calibration file), the virtual cell, and pose conversions for the bus payloads.

use anyhow::{Context, Result, anyhow, bail};
use std::path::Path;
use truepose_io::calfile::SourceFile;
use truepose_io::hash::sha256_hex;
use truepose_model::{CellDescription, RobotDescription};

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

fn read_text(path: &Path, what: &str) -> Result<(String, String)> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read {what} file", path.display()))?;
    let hash = sha256_hex(&bytes);
    let text = String::from_utf8(bytes).map_err(|_| anyhow!("{}: {what} file is not UTF-8 text", path.display()))?;
    Ok((text, hash))
}

/// Reads a robot file.
pub fn load_robot(path: &Path) -> Result<Input<RobotDescription>> {
    let (text, sha256) = read_text(path, "robot")?;
    let robot = RobotDescription::from_toml_str(&text, path)?;
    if robot.dof() != DOF {
        bail!(
            "{}: the robot has {} joints; this build of truepose handles {DOF}-joint robots",
            path.display(),
            robot.dof()
        );
    }
    Ok(Input { value: robot, source: SourceFile { path: path.display().to_string(), sha256 } })
}

/// Reads a cell file.
pub fn load_cell(path: &Path) -> Result<Input<CellDescription>> {
    let (text, sha256) = read_text(path, "cell")?;
    let cell = CellDescription::from_toml_str(&text, path)?;
    Ok(Input { value: cell, source: SourceFile { path: path.display().to_string(), sha256 } })
}

/// A robot file, or the built-in UR10 (`config/robots/ur10.toml`) when absent; and its name.
pub fn robot_or_default(path: Option<&Path>) -> Result<(RobotDescription, String)> {
    match path {
        Some(p) => Ok((load_robot(p)?.value, p.display().to_string())),
        None => Ok((truepose_model::builtin::ur10(), "the built-in config/robots/ur10.toml".into())),
    }
}

/// A cell file, or the built-in demo cell (`config/cells/paper.toml`) when absent; and its name.
pub fn cell_or_default(path: Option<&Path>) -> Result<(CellDescription, String)> {
    match path {
        Some(p) => Ok((load_cell(p)?.value, p.display().to_string())),
        None => Ok((truepose_model::builtin::paper_cell(), "the built-in config/cells/paper.toml".into())),
    }
}

/// `--truth FILE`, or the embedded virtual cell.
pub fn load_truth(path: Option<&Path>, preset: Option<&str>) -> Result<truepose_sim::VirtualCellSpec> {
    // A FIFO or device would block the read: only regular files (or links to one).
    if let Some(p) = path
        && std::fs::metadata(p).is_ok_and(|m| !m.is_file())
    {
        anyhow::bail!("{}: not a regular file", p.display());
    }
    Ok(truepose_sim::VirtualCellSpec::load(path, preset)?)
}

pub use truepose_model::pose::{pose_from_wxyz, wxyz_of};
