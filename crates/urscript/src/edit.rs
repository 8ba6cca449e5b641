//! Byte-exact rewriting: replacements of spans and insertions at line starts; every byte not
//! inside an edited span is copied unchanged.

use crate::Span;
use crate::value::UrPose;
use std::fmt::Write as _;

/// Edits to one source text.
#[derive(Debug, Clone, Default)]
pub struct Edits {
    edits: Vec<(Span, String)>,
}

/// Two edits overlap: a bug in the caller, reported rather than producing a garbled program.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("overlapping edits at bytes {0}..{1} and {2}..{3}")]
pub struct Overlap(pub usize, pub usize, pub usize, pub usize);

impl Edits {
    /// No edits.
    pub fn new() -> Self {
        Self::default()
    }

    /// Replaces `span` with `text`.
    pub fn replace(&mut self, span: Span, text: impl Into<String>) {
        self.edits.push((span, text.into()));
    }

    /// Inserts `text` at byte `at` (e.g. a line start).
    pub fn insert(&mut self, at: usize, text: impl Into<String>) {
        self.edits.push((Span::new(at, at), text.into()));
    }

    /// Number of edits.
    pub fn len(&self) -> usize {
        self.edits.len()
    }

    /// No edits.
    pub fn is_empty(&self) -> bool {
        self.edits.is_empty()
    }

    /// The edited text. Insertions at the same byte keep their order.
    pub fn apply(mut self, src: &str) -> Result<String, Overlap> {
        self.edits.sort_by_key(|(s, _)| (s.start, s.end));
        let mut out = String::with_capacity(src.len() + self.edits.iter().map(|(_, t)| t.len()).sum::<usize>());
        let mut at = 0usize;
        let mut last = Span::new(0, 0);
        for (span, text) in &self.edits {
            if span.start < at
                || span.end > src.len()
                || !src.is_char_boundary(span.start)
                || !src.is_char_boundary(span.end)
            {
                return Err(Overlap(last.start, last.end, span.start, span.end));
            }
            out.push_str(&src[at..span.start]);
            out.push_str(text);
            at = span.end;
            last = *span;
        }
        out.push_str(&src[at..]);
        Ok(out)
    }
}

/// `p[x, y, z, rx, ry, rz]` in metres and radians (12 decimals: 1 nm, 1e-12 rad).
pub fn format_pose(p: &UrPose) -> String {
    let mut s = String::from("p[");
    let v = [
        p.position_mm[0] * 1e-3,
        p.position_mm[1] * 1e-3,
        p.position_mm[2] * 1e-3,
        p.rotation_vector[0],
        p.rotation_vector[1],
        p.rotation_vector[2],
    ];
    for (i, x) in v.iter().enumerate() {
        let _ = write!(s, "{}{}", if i > 0 { ", " } else { "" }, number(*x));
    }
    s.push(']');
    s
}

/// `[q1, …, q6]` in radians (12 decimals).
pub fn format_joints(q: &[f64; 6]) -> String {
    let mut s = String::from("[");
    for (i, x) in q.iter().enumerate() {
        let _ = write!(s, "{}{}", if i > 0 { ", " } else { "" }, number(*x));
    }
    s.push(']');
    s
}

fn number(x: f64) -> String {
    let s = format!("{x:.12}");
    if s.starts_with("-0.000000000000") && s.trim_start_matches("-0.").bytes().all(|b| b == b'0') {
        s[1..].to_owned()
    } else {
        s
    }
}
