//! The motion targets of a program, resolved before it runs, with the TCP active at each.
//!
//! A target resolves when it is a literal (`p[…]` in metres and radians, `[q1..q6]` in radians,
//! constant arithmetic, `d2r`, `pi`), a variable assigned exactly once anywhere in the program
//! with such a value (Polyscope's `global Waypoint_1_p=p[…]`), `get_inverse_kin(pose, qnear=q)`
//! of such values, or `pose_trans` / `pose_inv` / `pose_add` of them. A pose waypoint
//! `Name_p` with a joint waypoint `Name_q` beside it (Polyscope's pair) carries those joints as
//! its configuration hint. Anything else — a variable assigned twice or in a loop, a function
//! parameter, a computed pose, `pose_trans` on such values — is an [`Issue`] at its line and column.
//!
//! The active TCP follows `set_tcp` in program order. Before the first `set_tcp` it is the
//! installation's TCP, taken as the flange ([`Tcp::Installation`]). A `set_tcp` inside an `if`
//! or a loop that changes it makes the TCP unknown after that point (and in the loop, everywhere
//! in its body); inside a function other than a top-level program the TCP is the caller's and so
//! unknown until the function sets it.

use crate::ast::{Arg, Expr, ExprKind, Stmt, StmtKind};
use crate::motion::{Analysis, Command, Issue, Motion, MotionTarget, TargetForm, Tcp};
use crate::parse::Program;
use crate::value::{UrPose, Value};
use crate::{LineIndex, Span};

mod resolve;
use std::collections::HashMap;

/// Deepest chain of variables followed.
const MAX_INDIRECTION: usize = 16;

#[derive(Debug, Clone, PartialEq)]
enum TcpState {
    Known(Tcp),
    Unknown(String),
}

/// The blocks around a statement: each block's statement offset and branch.
type BlockPath = Vec<(usize, usize)>;

struct Walker<'a> {
    src: &'a str,
    lines: LineIndex,
    assigned: HashMap<&'a str, Vec<&'a Expr>>,
    assigned_lines: HashMap<&'a str, Vec<usize>>,
    /// Where each name is first assigned: byte offset and the block path there.
    assigned_at: HashMap<&'a str, (usize, BlockPath)>,
    /// Names changed element by element (`x[2] = …`, `x.z = …`), with the lines.
    modified: HashMap<&'a str, Vec<usize>>,
    /// The blocks around the statement being looked at: (statement offset, branch).
    path: BlockPath,
    functions: HashMap<&'a str, bool>,
    out: Analysis,
    record: bool,
    conditional: usize,
    in_loop: usize,
}

/// Finds and resolves every motion target of `program`.
pub fn analyse(program: &Program<'_>) -> Analysis {
    let mut w = Walker {
        src: program.src,
        lines: LineIndex::new(program.src),
        assigned: HashMap::new(),
        assigned_lines: HashMap::new(),
        assigned_at: HashMap::new(),
        modified: HashMap::new(),
        path: Vec::new(),
        functions: HashMap::new(),
        out: Analysis { motions: Vec::new(), issues: Vec::new(), before_set_tcp: 0 },
        record: true,
        conditional: 0,
        in_loop: 0,
    };
    w.collect(&program.body);
    let mut tcp = TcpState::Known(Tcp::Installation);
    let mut prev = None;
    w.block(&program.body, &mut tcp, &mut prev, 0);
    w.out
}

fn sets_tcp(body: &[Stmt]) -> bool {
    body.iter().any(|s| match &s.kind {
        StmtKind::Expr(e) => e.call_name().is_some_and(|(n, _)| n == "set_tcp"),
        StmtKind::If(b) => b.iter().any(|(_, body)| sets_tcp(body)),
        StmtKind::While(_, body) => sets_tcp(body),
        _ => false,
    })
}

impl<'a> Walker<'a> {
    fn lc(&self, at: usize) -> (usize, usize) {
        self.lines.line_col(self.src, at)
    }

    fn issue(&mut self, at: usize, message: String) {
        if self.record {
            let (line, column) = self.lc(at);
            self.out.issues.push(Issue { line, column, message });
        }
    }

    fn block(&mut self, body: &'a [Stmt], tcp: &mut TcpState, prev: &mut Option<usize>, depth: usize) {
        for s in body {
            match &s.kind {
                StmtKind::Def { keyword, name, body, .. } => {
                    let mut inner = if depth == 0 && keyword != "thread" {
                        TcpState::Known(Tcp::Installation)
                    } else {
                        TcpState::Unknown(format!("inside `{name}` the TCP is the one active where it is called"))
                    };
                    let mut p = None;
                    self.path.push((s.span.start, 0));
                    self.block(body, &mut inner, &mut p, depth + 1);
                    self.path.pop();
                }
                StmtKind::If(branches) => {
                    let entry = tcp.clone();
                    let mut same = true;
                    let mut moved = false;
                    for (bi, (cond, b)) in branches.iter().enumerate() {
                        if let Some(c) = cond {
                            self.scan(c, tcp);
                        }
                        let mut t = entry.clone();
                        let n0 = self.out.motions.len();
                        let mut p = None;
                        self.conditional += 1;
                        self.path.push((s.span.start, bi));
                        self.block(b, &mut t, &mut p, depth + 1);
                        self.path.pop();
                        self.conditional -= 1;
                        moved |= self.out.motions.len() > n0;
                        same &= t == entry;
                    }
                    if !same {
                        let line = self.lc(s.span.start).0;
                        *tcp = TcpState::Unknown(format!("a `set_tcp` inside the `if` at line {line} decides it"));
                    }
                    if moved {
                        *prev = None;
                    }
                }
                StmtKind::While(cond, b) => {
                    self.scan(cond, tcp);
                    let entry = tcp.clone();
                    // A dry pass finds the TCP at the end of the body: if it differs, the next
                    // iteration starts with another TCP than the first.
                    let mut t = entry.clone();
                    let record = std::mem::replace(&mut self.record, false);
                    let n0 = self.out.motions.len();
                    let mut p = None;
                    self.path.push((s.span.start, 0));
                    self.block(b, &mut t, &mut p, depth + 1);
                    self.path.pop();
                    self.out.motions.truncate(n0);
                    self.record = record;
                    let mut start = entry.clone();
                    if t != entry {
                        let line = self.lc(s.span.start).0;
                        start = TcpState::Unknown(format!(
                            "a `set_tcp` inside the loop at line {line} changes it from one iteration to the next"
                        ));
                    }
                    let mut p = None;
                    let mut t2 = start.clone();
                    self.in_loop += 1;
                    self.path.push((s.span.start, 0));
                    self.block(b, &mut t2, &mut p, depth + 1);
                    self.path.pop();
                    self.in_loop -= 1;
                    if t2 != entry {
                        let line = self.lc(s.span.start).0;
                        *tcp = TcpState::Unknown(format!("a `set_tcp` inside the loop at line {line} decides it"));
                    }
                    if self.out.motions.len() > n0 {
                        *prev = None;
                    }
                }
                StmtKind::Assign { value, .. } => self.scan(value, tcp),
                StmtKind::Expr(e) => self.statement_call(s, e, tcp, prev),
                StmtKind::Keyword(_, Some(e)) => self.scan(e, tcp),
                StmtKind::Keyword(..) | StmtKind::Declare(_) | StmtKind::Label => {}
            }
        }
    }

    fn statement_call(&mut self, s: &Stmt, e: &'a Expr, tcp: &mut TcpState, prev: &mut Option<usize>) {
        let Some((name, args)) = e.call_name() else {
            self.scan(e, tcp);
            return;
        };
        if name == "set_tcp" {
            let line = self.lc(s.span.start).0;
            *tcp = match args.first().map(|a| self.eval(&a.value, 0)) {
                Some(Ok(Value::Pose(pose))) if args.len() == 1 => TcpState::Known(Tcp::Set { pose, line }),
                Some(Err(why)) => TcpState::Unknown(format!("the `set_tcp` at line {line} takes {why}")),
                _ => TcpState::Unknown(format!("the `set_tcp` at line {line} does not take a known pose")),
            };
            return;
        }
        if let Some(&moves_tcp) = self.functions.get(name) {
            // A function of the program may move the robot, and may set the TCP.
            *prev = None;
            if moves_tcp {
                let line = self.lc(s.span.start).0;
                *tcp = TcpState::Unknown(format!("`{name}` called at line {line} sets it"));
            }
        }
        match Command::from_name(name) {
            Some(cmd) => {
                if let Some(k) = self.motion(cmd, s, e, args, tcp, *prev) {
                    *prev = Some(k);
                } else {
                    *prev = None;
                }
            }
            None => self.scan(e, tcp),
        }
    }

    /// Records every `get_inverse_kin` call inside `e` (outside a motion's own target).
    fn scan(&mut self, e: &'a Expr, tcp: &TcpState) {
        if let Some(("get_inverse_kin", args)) = e.call_name() {
            let stmt = Span::new(e.span.start, e.span.end);
            self.motion(Command::GetInverseKin, &Stmt { kind: StmtKind::Label, span: stmt }, e, args, tcp, None);
            return;
        }
        match &e.kind {
            ExprKind::Call { callee, args } => {
                self.scan(callee, tcp);
                args.iter().for_each(|a| self.scan(&a.value, tcp));
            }
            ExprKind::Pose(v) | ExprKind::List(v) => v.iter().for_each(|x| self.scan(x, tcp)),
            ExprKind::Index(a, b) | ExprKind::Binary(_, a, b) => {
                self.scan(a, tcp);
                self.scan(b, tcp);
            }
            ExprKind::Member(a, _) | ExprKind::Unary(_, a) | ExprKind::Paren(a) => self.scan(a, tcp),
            _ => {}
        }
    }

    fn target(&mut self, cmd: Command, e: &Expr) -> Result<(MotionTarget, Option<UrPose>), String> {
        if let Some(("get_inverse_kin", args)) = e.call_name() {
            let pose_arg = positional_or(args, 0, "x").ok_or("`get_inverse_kin` without a pose")?;
            let pose = match self.eval(&pose_arg.value, 0) {
                Ok(Value::Pose(p)) => p,
                Ok(_) => return Err("`get_inverse_kin` of a value that is not a pose".into()),
                Err(why) => return Err(format!("its pose {why}")),
            };
            let qnear = positional_or(args, 1, "qnear");
            let joints = match qnear.map(|a| self.eval(&a.value, 0)) {
                None => None,
                Some(Ok(Value::Joints(q))) => Some(q),
                Some(Ok(_)) => return Err("`qnear` is not six joint angles".into()),
                Some(Err(why)) => return Err(format!("its `qnear` {why}")),
            };
            let tcp = match positional_or(args, 4, "tcp").map(|a| self.eval(&a.value, 0)) {
                None => None,
                Some(Ok(Value::Pose(p))) => Some(p),
                Some(Ok(_)) | Some(Err(_)) => return Err("its `tcp` is not a known pose".into()),
            };
            let t = MotionTarget {
                form: TargetForm::InverseKin,
                span: e.span,
                pose: Some(pose),
                joints,
                pose_span: Some(pose_arg.value.span),
                qnear_span: qnear.map(|a| a.value.span),
            };
            return Ok((t, tcp));
        }
        if let ExprKind::Ident(n) = &e.kind
            && let Some([v]) = self.assigned.get(n.as_str()).map(Vec::as_slice)
            && v.call_name().is_some_and(|(name, _)| name == "get_inverse_kin")
        {
            return match self.out.motions.iter().position(|m| m.call == v.span) {
                Some(k) => Ok((
                    MotionTarget {
                        form: TargetForm::Variable(k),
                        span: e.span,
                        pose: None,
                        joints: None,
                        pose_span: None,
                        qnear_span: None,
                    },
                    None,
                )),
                None => Err(format!("`{n}` is a `get_inverse_kin` that cannot be resolved, or comes later")),
            };
        }
        let base = MotionTarget {
            form: TargetForm::Pose,
            span: e.span,
            pose: None,
            joints: None,
            pose_span: None,
            qnear_span: None,
        };
        match self.eval(e, 0) {
            Ok(Value::Pose(p)) => {
                // Polyscope's waypoint pair: `Name_p` beside `Name_q`.
                let hint = match &e.kind {
                    ExprKind::Ident(n) if n.ends_with("_p") => {
                        let q = format!("{}_q", &n[..n.len() - 2]);
                        let expr = Expr { kind: ExprKind::Ident(q), span: e.span };
                        match self.eval(&expr, 0) {
                            Ok(Value::Joints(q)) => Some(q),
                            _ => None,
                        }
                    }
                    _ => None,
                };
                Ok((MotionTarget { pose: Some(p), joints: hint, ..base }, None))
            }
            Ok(Value::Joints(q)) => Ok((MotionTarget { form: TargetForm::Joints, joints: Some(q), ..base }, None)),
            Ok(_) => Err(format!("the target of `{}` is neither a pose nor six joint angles", cmd.name())),
            Err(why) => Err(why),
        }
    }

    fn motion(
        &mut self,
        cmd: Command,
        s: &Stmt,
        e: &Expr,
        args: &[Arg],
        tcp: &TcpState,
        prev: Option<usize>,
    ) -> Option<usize> {
        let names: &[&str] = match cmd {
            Command::Movej | Command::Servoj => &["q"],
            Command::Movec => &["pose_via", "pose_to"],
            _ => &["pose"],
        };
        let mut targets = Vec::new();
        let mut tcp_override = None;
        for (k, name) in names.iter().enumerate() {
            let expr =
                if cmd == Command::GetInverseKin { Some(e) } else { positional_or(args, k, name).map(|a| &a.value) };
            let Some(expr) = expr else {
                self.issue(e.span.start, format!("`{}` without its target", cmd.name()));
                return None;
            };
            match self.target(cmd, expr) {
                Ok((t, o)) => {
                    tcp_override = tcp_override.or(o);
                    targets.push(t);
                }
                Err(why) => {
                    self.issue(
                        expr.span.start,
                        format!("the target of `{}` cannot be known before the program runs: {why}", cmd.name()),
                    );
                    return None;
                }
            }
        }
        let tcp = match (tcp_override, tcp) {
            (Some(pose), _) => Tcp::Set { pose, line: self.lc(e.span.start).0 },
            (None, TcpState::Known(t)) => *t,
            (None, TcpState::Unknown(why)) => {
                self.issue(e.span.start, format!("the TCP active at this `{}` is not known: {why}", cmd.name()));
                return None;
            }
        };
        let blend =
            cmd.blend_index().and_then(|k| positional_or(args, k, "r")).and_then(|a| match self.eval(&a.value, 0) {
                Ok(Value::Num(r)) => Some((r * 1e3, a.value.span)),
                _ => None,
            });
        if !self.record {
            return None;
        }
        if tcp == Tcp::Installation && cmd != Command::GetInverseKin {
            self.out.before_set_tcp += 1;
        }
        let line_start = self.lines.line_start(s.span.start);
        let indent: String = self.src[line_start..].chars().take_while(|c| *c == ' ' || *c == '\t').collect();
        let (line, column) = self.lc(e.span.start);
        self.out.motions.push(Motion {
            command: cmd,
            line,
            column,
            call: e.span,
            statement: s.span,
            line_start,
            indent,
            targets,
            tcp,
            blend,
            previous: prev,
            standalone: s.span == e.span,
            conditional: self.conditional > 0,
            in_loop: self.in_loop > 0,
        });
        Some(self.out.motions.len() - 1)
    }
}

/// The `k`-th positional argument, or the one named `name`.
fn positional_or<'e>(args: &'e [Arg], k: usize, name: &str) -> Option<&'e Arg> {
    args.iter().find(|a| a.name.as_deref() == Some(name)).or_else(|| args.iter().filter(|a| a.name.is_none()).nth(k))
}
