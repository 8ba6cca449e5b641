//! The robot and cell files shipped in `config/`, embedded so that `truepose` runs anywhere.

use crate::cell::CellDescription;
use crate::robot::RobotDescription;
use std::path::Path;

/// `config/robots/ur10.toml`: modified DH plus Hayati tilts on the parallel joints (the default).
pub const UR10_TOML: &str = include_str!("../../../config/robots/ur10.toml");
/// `config/robots/ur10-paper.toml`: the paper's 36-parameter model.
pub const UR10_PAPER_TOML: &str = include_str!("../../../config/robots/ur10-paper.toml");
/// `config/robots/ur10-standard-dh.toml`: UR's standard-DH table.
pub const UR10_STANDARD_DH_TOML: &str = include_str!("../../../config/robots/ur10-standard-dh.toml");
/// `config/cells/paper.toml`: the paper's simulated cell.
pub const PAPER_CELL_TOML: &str = include_str!("../../../config/cells/paper.toml");

/// Parses an embedded robot file; the shipped files are valid (checked by tests).
fn robot(text: &str, name: &str) -> RobotDescription {
    match RobotDescription::from_toml_str(text, Path::new(name)) {
        Ok(r) => r,
        Err(e) => panic!("embedded robot file {name} is invalid: {e}"),
    }
}

/// The default UR10 model.
pub fn ur10() -> RobotDescription {
    robot(UR10_TOML, "config/robots/ur10.toml")
}

/// The paper's UR10 model.
pub fn ur10_paper() -> RobotDescription {
    robot(UR10_PAPER_TOML, "config/robots/ur10-paper.toml")
}

/// UR10 in standard DH.
pub fn ur10_standard_dh() -> RobotDescription {
    robot(UR10_STANDARD_DH_TOML, "config/robots/ur10-standard-dh.toml")
}

/// The paper's cell.
pub fn paper_cell() -> CellDescription {
    match CellDescription::from_toml_str(PAPER_CELL_TOML, Path::new("config/cells/paper.toml")) {
        Ok(c) => c,
        Err(e) => panic!("embedded cell file config/cells/paper.toml is invalid: {e}"),
    }
}
