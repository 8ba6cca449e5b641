//! The syntax tree: statements and expressions with their spans.

use crate::Span;

/// An expression.
#[derive(Debug, Clone, PartialEq)]
pub struct Expr {
    /// What it is.
    pub kind: ExprKind,
    /// Its bytes.
    pub span: Span,
}

/// Expression kinds.
#[derive(Debug, Clone, PartialEq)]
pub enum ExprKind {
    /// A number.
    Num(f64),
    /// A string.
    Str(String),
    /// `True` / `False`.
    Bool(bool),
    /// A name.
    Ident(String),
    /// `p[…]`.
    Pose(Vec<Expr>),
    /// `[…]`.
    List(Vec<Expr>),
    /// `name(args)`; `callee` is the called expression (a name, or `a.b`).
    Call {
        /// The called expression.
        callee: Box<Expr>,
        /// Its arguments.
        args: Vec<Arg>,
    },
    /// `a[i]`.
    Index(Box<Expr>, Box<Expr>),
    /// `a.b`.
    Member(Box<Expr>, String),
    /// `-a`, `+a`, `not a`.
    Unary(&'static str, Box<Expr>),
    /// `a op b`.
    Binary(&'static str, Box<Expr>, Box<Expr>),
    /// `(a)`.
    Paren(Box<Expr>),
}

impl Expr {
    /// The called name, when this is a call of a plain name.
    pub fn call_name(&self) -> Option<(&str, &[Arg])> {
        match &self.kind {
            ExprKind::Call { callee, args } => match &callee.kind {
                ExprKind::Ident(n) => Some((n.as_str(), args.as_slice())),
                _ => None,
            },
            _ => None,
        }
    }
}

/// A call argument, positional or `name=value`.
#[derive(Debug, Clone, PartialEq)]
pub struct Arg {
    /// The keyword, when given.
    pub name: Option<String>,
    /// The value.
    pub value: Expr,
    /// The whole argument (keyword included).
    pub span: Span,
}

/// A statement.
#[derive(Debug, Clone, PartialEq)]
pub struct Stmt {
    /// What it is.
    pub kind: StmtKind,
    /// Its first line's bytes (for a block, the header).
    pub span: Span,
}

/// Statement kinds.
#[derive(Debug, Clone, PartialEq)]
pub enum StmtKind {
    /// `def name(params):` or `thread name():` or `sec name():` … `end`.
    Def {
        /// `def`, `thread` or `sec`.
        keyword: String,
        /// The name.
        name: String,
        /// Parameter names.
        params: Vec<String>,
        /// The body.
        body: Vec<Stmt>,
    },
    /// `if c: … elif c: … else: … end`: each branch with its condition (`None` for `else`).
    If(Vec<(Option<Expr>, Vec<Stmt>)>),
    /// `while c: … end`.
    While(Expr, Vec<Stmt>),
    /// `[global|local] target = value` (also `+=`, `-=`).
    Assign {
        /// `global` or `local`, when written.
        qualifier: Option<String>,
        /// The assigned expression (a name, an index or a member).
        target: Expr,
        /// `=`, `+=` or `-=`.
        op: &'static str,
        /// The value.
        value: Expr,
    },
    /// `global name` without a value.
    Declare(String),
    /// An expression on its own (a call).
    Expr(Expr),
    /// `return [e]`, `break`, `continue`, `halt`, `run t`, `join t`, `kill t` and the like: the
    /// keyword and its operand.
    Keyword(String, Option<Expr>),
    /// A Polyscope program label (`$ 3 "Waypoint_1"`).
    Label,
}
