//! The `truepose` command-line tool: the commands as library functions (so that `truepose demo`
//! and the tests run exactly what a user runs), the paper's scenario and the text reports.
//! This is the only crate that uses `anyhow`.

pub mod collect;
pub mod commands;
pub mod compensate;
pub mod multihole;
pub mod online;
pub mod report;
pub mod scenario;
