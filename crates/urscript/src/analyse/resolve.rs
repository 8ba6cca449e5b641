//! Resolving values before the program runs: which names are assigned where ([`Walker::collect`])
//! and what an expression's value is, or why it has none ([`Walker::eval`]).

use super::{MAX_INDIRECTION, Walker, sets_tcp};
use crate::ast::{Expr, ExprKind, Stmt, StmtKind};
use crate::value::{UrPose, Value};

impl<'a> Walker<'a> {
    pub(super) fn collect(&mut self, body: &'a [Stmt]) {
        for s in body {
            match &s.kind {
                StmtKind::Def { name, params, body, .. } => {
                    self.functions.insert(name, sets_tcp(body));
                    for p in params {
                        // A parameter is a value that changes with every call.
                        self.assigned.entry(p).or_default();
                        self.assigned_lines.entry(p).or_default().push(0);
                    }
                    self.path.push((s.span.start, 0));
                    self.collect(body);
                    self.path.pop();
                }
                StmtKind::If(branches) => {
                    for (i, (_, b)) in branches.iter().enumerate() {
                        self.path.push((s.span.start, i));
                        self.collect(b);
                        self.path.pop();
                    }
                }
                StmtKind::While(_, b) => {
                    self.path.push((s.span.start, 0));
                    self.collect(b);
                    self.path.pop();
                }
                StmtKind::Assign { target: Expr { kind: ExprKind::Ident(n), .. }, op, value, .. } => {
                    let v = self.assigned.entry(n).or_default();
                    if *op == "=" {
                        v.push(value);
                    } else {
                        // `+=` / `-=`: assigned again.
                        v.push(value);
                        v.push(value);
                    }
                    let line = self.lc(s.span.start).0;
                    self.assigned_lines.entry(n).or_default().push(line);
                    self.assigned_at.entry(n).or_insert_with(|| (s.span.start, self.path.clone()));
                }
                StmtKind::Assign { target, .. } => {
                    if let Some(n) = base_name(target) {
                        let line = self.lc(s.span.start).0;
                        self.modified.entry(n).or_default().push(line);
                    }
                }
                _ => {}
            }
        }
    }

    /// The value of `e`, or why it has none before the program runs.
    pub(super) fn eval(&self, e: &Expr, depth: usize) -> Result<Value, String> {
        let num = |v: Value| match v {
            Value::Num(x) => Ok(x),
            _ => Err("not a number".to_string()),
        };
        match &e.kind {
            ExprKind::Num(v) => Ok(Value::Num(*v)),
            ExprKind::Str(_) | ExprKind::Bool(_) => Ok(Value::Other),
            ExprKind::Paren(x) => self.eval(x, depth),
            ExprKind::Unary("-", x) => Ok(Value::Num(-num(self.eval(x, depth)?)?)),
            ExprKind::Unary("+", x) => Ok(Value::Num(num(self.eval(x, depth)?)?)),
            ExprKind::Binary(op @ ("+" | "-" | "*" | "/"), a, b) => {
                let (a, b) = (num(self.eval(a, depth)?)?, num(self.eval(b, depth)?)?);
                let v = match *op {
                    "+" => a + b,
                    "-" => a - b,
                    "*" => a * b,
                    _ => a / b,
                };
                if v.is_finite() { Ok(Value::Num(v)) } else { Err("arithmetic that is not finite".into()) }
            }
            ExprKind::Pose(items) | ExprKind::List(items) => {
                let mut v = Vec::with_capacity(items.len());
                for it in items {
                    v.push(
                        num(self.eval(it, depth)?).map_err(|_| "a list of values that are not numbers".to_string())?,
                    );
                }
                match (&e.kind, v.len()) {
                    (ExprKind::Pose(_), 6) => {
                        Ok(Value::Pose(UrPose::from_metres([v[0], v[1], v[2], v[3], v[4], v[5]])))
                    }
                    (ExprKind::Pose(_), n) => Err(format!("a pose has 6 values, this one {n}")),
                    (_, 6) => Ok(Value::Joints([v[0], v[1], v[2], v[3], v[4], v[5]])),
                    _ => Ok(Value::List(v)),
                }
            }
            ExprKind::Ident(n) => {
                if let Some(lines) = self.modified.get(n.as_str()) {
                    let l: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
                    return Err(format!(
                        "`{n}` is changed element by element (line {}), so its value is the program's",
                        l.join(", ")
                    ));
                }
                if let Some((at, path)) = self.assigned_at.get(n.as_str()) {
                    if *at > e.span.start {
                        return Err(format!("`{n}` is used before it is assigned (line {})", self.lc(*at).0));
                    }
                    if depth == 0 && !self.path.starts_with(path) {
                        let line = path.last().map_or(0, |(o, _)| self.lc(*o).0);
                        return Err(format!(
                            "`{n}` is assigned only inside the block at line {line}, which may not have run"
                        ));
                    }
                }
                let assigned = self.assigned.get(n.as_str());
                match assigned.map(Vec::as_slice) {
                    None | Some([]) if n == "pi" => Ok(Value::Num(std::f64::consts::PI)),
                    None => Err(format!("`{n}` is never assigned in the program")),
                    Some([v]) if depth < MAX_INDIRECTION => {
                        self.eval(v, depth + 1).map_err(|why| format!("`{n}` is {why}"))
                    }
                    Some([_]) => Err(format!("`{n}`: more than {MAX_INDIRECTION} variables deep")),
                    Some(_) => {
                        let lines = self.assigned_lines.get(n.as_str()).cloned().unwrap_or_default();
                        if lines.contains(&0) {
                            Err(format!("`{n}` is a function parameter, a value of each call"))
                        } else {
                            let l: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
                            Err(format!("`{n}` is assigned more than once (lines {})", l.join(", ")))
                        }
                    }
                }
            }
            ExprKind::Call { .. } => {
                let Some((name, args)) = e.call_name() else {
                    return Err("computed when the program runs".into());
                };
                let pos = |k: usize| args.iter().filter(|a| a.name.is_none()).nth(k).map(|a| &a.value);
                let pose = |k: usize| -> Result<UrPose, String> {
                    match pos(k).map(|x| self.eval(x, depth)).transpose()? {
                        Some(Value::Pose(p)) => Ok(p),
                        _ => Err(format!("`{name}` of a value that is not a known pose")),
                    }
                };
                match (name, args.len()) {
                    ("d2r", 1) => Ok(Value::Num(num(self.eval(&args[0].value, depth)?)?.to_radians())),
                    ("r2d", 1) => Ok(Value::Num(num(self.eval(&args[0].value, depth)?)?.to_degrees())),
                    ("pose_trans", 2) => Ok(Value::Pose(pose(0)?.trans(&pose(1)?))),
                    ("pose_add", 2) => Ok(Value::Pose(pose(0)?.add(&pose(1)?))),
                    ("pose_inv", 1) => Ok(Value::Pose(pose(0)?.inv())),
                    _ => Err(format!("`{name}(…)`, computed when the program runs")),
                }
            }
            _ => Err("computed when the program runs".into()),
        }
    }
}

/// The variable an element or member assignment changes (`x` of `x[2]`, `x.z`, `x[0][1]`).
fn base_name(e: &Expr) -> Option<&str> {
    match &e.kind {
        ExprKind::Ident(n) => Some(n),
        ExprKind::Index(b, _) | ExprKind::Member(b, _) => base_name(b),
        _ => None,
    }
}
