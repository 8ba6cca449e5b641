//! URScript as offline tools and the UR pendant write it.
//!
//! - [`parse`]: the program's statements and expressions, every node with its byte [`Span`];
//!   errors carry the line and column ([`Error`]).
//! - [`analyse`]: the motion targets in program order (`movej`, `movel`, `movep`, `movec`,
//!   `servoj`, `get_inverse_kin`) resolved to values — pose and joint literals, waypoint variables
//!   assigned once (`Waypoint_1_p` / `Waypoint_1_q`), `pose_trans` / `pose_inv` / `pose_add` of such
//!   values — with the TCP active at each (`set_tcp`, followed through the control flow), and every
//!   target that cannot be resolved before the program runs, by line and column.
//! - [`Edits`]: byte-exact rewriting; everything not edited is kept byte for byte.
//!
//! Units: URScript writes metres and radians; this crate's values are **millimetres and radians**
//! (positions converted where they are read and written). Poses are `p[x, y, z, rx, ry, rz]`
//! with a rotation vector.

mod analyse;
mod ast;
mod edit;
mod lex;
mod motion;
mod parse;
mod value;

pub use analyse::analyse;
pub use ast::{Arg, Expr, ExprKind, Stmt, StmtKind};
pub use edit::{Edits, format_joints, format_pose};
pub use motion::{Analysis, Command, Issue, Motion, MotionTarget, TargetForm, Tcp};
pub use parse::{Program, parse};
pub use value::{UrPose, Value};

/// Bytes `start..end` of the source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Span {
    /// First byte.
    pub start: usize,
    /// One past the last byte.
    pub end: usize,
}

impl Span {
    /// `start..end`.
    pub fn new(start: usize, end: usize) -> Self {
        Self { start, end }
    }

    /// From the start of `self` to the end of `other`.
    pub fn to(self, other: Span) -> Span {
        Span::new(self.start, other.end.max(self.start))
    }
}

/// 1-based line and column (in characters) of byte `at` of `src`. Lines end with `\n`, `\r\n`
/// or a lone `\r`.
pub fn line_col(src: &str, at: usize) -> (usize, usize) {
    LineIndex::new(src).line_col(src, at)
}

/// The line ending a text uses (`\r\n`, a lone `\r`, or `\n`), for lines added to it.
pub fn line_ending(src: &str) -> &'static str {
    if src.contains("\r\n") {
        "\r\n"
    } else if src.contains('\r') && !src.contains('\n') {
        "\r"
    } else {
        "\n"
    }
}

/// Line starts of a text, for [`line_col`] in O(log n) per lookup.
#[derive(Debug, Clone)]
pub(crate) struct LineIndex {
    starts: Vec<usize>,
}

impl LineIndex {
    pub(crate) fn new(src: &str) -> Self {
        let b = src.as_bytes();
        let mut starts = vec![0];
        for (i, &c) in b.iter().enumerate() {
            if c == b'\n' || (c == b'\r' && b.get(i + 1) != Some(&b'\n')) {
                starts.push(i + 1);
            }
        }
        Self { starts }
    }

    /// As [`line_col`].
    pub(crate) fn line_col(&self, src: &str, at: usize) -> (usize, usize) {
        let at = floor_char_boundary(src, at.min(src.len()));
        let line = self.starts.partition_point(|&s| s <= at);
        let start = self.starts[line - 1];
        (line, src[start..at].chars().count() + 1)
    }

    /// Byte offset where `at`'s line starts.
    pub(crate) fn line_start(&self, at: usize) -> usize {
        self.starts[self.starts.partition_point(|&s| s <= at) - 1]
    }
}

fn floor_char_boundary(s: &str, mut i: usize) -> usize {
    while i > 0 && !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// A syntax error, with where it is.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("line {line}, column {column}: {message}")]
pub struct Error {
    /// 1-based line.
    pub line: usize,
    /// 1-based column (characters).
    pub column: usize,
    /// What is wrong.
    pub message: String,
}

impl Error {
    pub(crate) fn at(src: &str, at: usize, message: String) -> Self {
        let (line, column) = line_col(src, at);
        Self { line, column, message }
    }
}
