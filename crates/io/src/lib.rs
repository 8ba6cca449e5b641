//! truepose's file formats, with errors that name the file, line and column:
//! - [`csvfile`]: measurement files (`q1_deg..q6_deg,x_mm,y_mm,z_mm,qw,qx,qy,qz`), joints files
//!   and pose files (the output of `truepose predict`);
//! - [`calfile`]: the calibration file (JSON, versioned, checksummed);
//! - [`atomic`]: every output is written to a temporary file and renamed, never half-written;
//! - [`hash`]: SHA-256 content hashes that tie a calibration to its inputs;
//! - [`urdf`]: the calibrated chain (tracker, base, joints, flange, marker, tool) as a URDF.
//!
//! Units at this surface: mm and degrees (or radians where a column says `_rad`).

#![cfg_attr(test, allow(clippy::expect_used, clippy::unwrap_used))]

pub mod atomic;
pub mod calfile;
pub mod csvfile;
pub mod hash;
pub mod output;
pub mod urcal;
pub mod urdf;

pub use atomic::write_atomic;
pub use calfile::{CalFileError, CalibrationFile, ParameterRecord, ParameterStatus, SourceFile};
pub use csvfile::{
    CsvError, Dataset, JointUnit, TargetRow, read_joints, read_measurements, read_poses, read_targets,
    write_measurements, write_poses,
};
pub use output::{OutputError, check_output, check_outputs};
