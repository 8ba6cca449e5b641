//! What the analysis finds: motions, their targets and TCP, and what cannot be resolved.

use crate::Span;
use crate::value::UrPose;

/// The commands whose targets are corrected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// `movej(q | pose)`: linear in joint space.
    Movej,
    /// `movel(pose | q)`: linear in tool space.
    Movel,
    /// `movep(pose | q)`: linear in tool space at constant speed.
    Movep,
    /// `movec(pose_via, pose_to)`: a circular arc.
    Movec,
    /// `servoj(q)`: joint servoing.
    Servoj,
    /// `get_inverse_kin(pose, qnear)`: joints from the controller's model, wherever it is called.
    GetInverseKin,
}

impl Command {
    /// The URScript name.
    pub fn name(self) -> &'static str {
        match self {
            Command::Movej => "movej",
            Command::Movel => "movel",
            Command::Movep => "movep",
            Command::Movec => "movec",
            Command::Servoj => "servoj",
            Command::GetInverseKin => "get_inverse_kin",
        }
    }

    pub(crate) fn from_name(n: &str) -> Option<Self> {
        Some(match n {
            "movej" => Command::Movej,
            "movel" => Command::Movel,
            "movep" => Command::Movep,
            "movec" => Command::Movec,
            "servoj" => Command::Servoj,
            _ => return None,
        })
    }

    /// A straight line in tool space (`movel`, `movep`).
    pub fn linear(self) -> bool {
        matches!(self, Command::Movel | Command::Movep)
    }

    /// Position of the blend radius `r` among the positional arguments.
    pub(crate) fn blend_index(self) -> Option<usize> {
        match self {
            Command::Movej | Command::Movel | Command::Movec => Some(4),
            Command::Movep => Some(3),
            Command::Servoj | Command::GetInverseKin => None,
        }
    }
}

/// How a target is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetForm {
    /// A pose (literal, variable or folded expression).
    Pose,
    /// A joint array.
    Joints,
    /// `get_inverse_kin(pose, qnear=…)`.
    InverseKin,
    /// A variable assigned once from a `get_inverse_kin` call, which is itself a motion (its
    /// index in [`Analysis::motions`]): corrected there, not here.
    Variable(usize),
}

/// The TCP active at a motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Tcp {
    /// No `set_tcp` before it: the installation's TCP (taken as the flange).
    Installation,
    /// Set at `line`.
    Set {
        /// The TCP (flange → TCP).
        pose: UrPose,
        /// Line of the `set_tcp`.
        line: usize,
    },
}

impl Tcp {
    /// The pose (the identity for the installation's).
    pub fn pose(&self) -> UrPose {
        match self {
            Tcp::Installation => UrPose::IDENTITY,
            Tcp::Set { pose, .. } => *pose,
        }
    }
}

/// One resolved target of a motion.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionTarget {
    /// How it is written.
    pub form: TargetForm,
    /// The whole target expression.
    pub span: Span,
    /// The pose (forms `Pose` and `InverseKin`).
    pub pose: Option<UrPose>,
    /// The joints (form `Joints`), or the configuration hint of a pose (`qnear`, `Name_q`).
    pub joints: Option<[f64; 6]>,
    /// `InverseKin`: the pose argument.
    pub pose_span: Option<Span>,
    /// `InverseKin`: the `qnear` value, when given.
    pub qnear_span: Option<Span>,
}

/// One motion statement (or `get_inverse_kin` call) with everything it needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    /// The command.
    pub command: Command,
    /// 1-based line and column of the call.
    pub line: usize,
    /// See `line`.
    pub column: usize,
    /// The call expression.
    pub call: Span,
    /// The statement (its first line).
    pub statement: Span,
    /// Byte offset where the statement's line starts, and its indentation.
    pub line_start: usize,
    /// The indentation of that line.
    pub indent: String,
    /// One target; two for `movec` (via, to).
    pub targets: Vec<MotionTarget>,
    /// The TCP in force (for `get_inverse_kin` with a `tcp=` argument, that one).
    pub tcp: Tcp,
    /// The blend radius (mm) and its argument value, when given.
    pub blend: Option<(f64, Span)>,
    /// The motion executed just before this one, when that is certain (same block, nothing in
    /// between that could move the robot); the start of a linear move.
    pub previous: Option<usize>,
    /// The statement is a line of its own (the call is the whole statement).
    pub standalone: bool,
    /// Inside an `if` / `elif` / `else` branch: runs or not depending on the program's state.
    pub conditional: bool,
    /// Inside a `while` loop.
    pub in_loop: bool,
}

/// A target that cannot be resolved before the program runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Issue {
    /// 1-based line.
    pub line: usize,
    /// 1-based column.
    pub column: usize,
    /// Why.
    pub message: String,
}

impl std::fmt::Display for Issue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "line {}, column {}: {}", self.line, self.column, self.message)
    }
}

/// The motions of a program and what could not be resolved.
#[derive(Debug, Clone, PartialEq)]
pub struct Analysis {
    /// Motions in program order.
    pub motions: Vec<Motion>,
    /// Targets that cannot be corrected faithfully.
    pub issues: Vec<Issue>,
    /// Motions before the first `set_tcp` (their targets refer to the installation's TCP).
    pub before_set_tcp: usize,
}
