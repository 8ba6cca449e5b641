//! Statements and expressions. Blocks (`def`, `thread`, `sec`, `if`, `while`) end with `end`;
//! indentation carries no meaning. Nesting — brackets, blocks, and every operator or call of a
//! chain, which nests the tree as deeply — is bounded ([`MAX_DEPTH`]) so that no input can
//! exhaust the stack.

use crate::ast::{Arg, Expr, ExprKind, Stmt, StmtKind};
use crate::lex::{Tok, Token, lex};
use crate::{Error, Span};

/// Deepest nesting of blocks plus brackets accepted.
pub const MAX_DEPTH: usize = 200;

/// A parsed program: its source and its top-level statements.
#[derive(Debug, Clone, PartialEq)]
pub struct Program<'s> {
    /// The source text.
    pub src: &'s str,
    /// Top-level statements.
    pub body: Vec<Stmt>,
}

/// Parses a URScript program (a `def …: … end` block, several, or bare statements).
pub fn parse(src: &str) -> Result<Program<'_>, Error> {
    let toks = lex(src)?;
    let mut p = Parser { src, toks, i: 0, depth: 0 };
    let body = p.block(&[])?;
    match p.peek() {
        Tok::Eof => Ok(Program { src, body }),
        t => Err(p.err_here(format!("unexpected {}", describe(t)))),
    }
}

struct Parser<'s> {
    src: &'s str,
    toks: Vec<Token>,
    i: usize,
    depth: usize,
}

fn describe(t: &Tok) -> String {
    match t {
        Tok::Num(v) => format!("number {v}"),
        Tok::Ident(s) => format!("`{s}`"),
        Tok::Str(_) => "string".into(),
        Tok::Op(o) => format!("`{o}`"),
        Tok::Newline => "end of line".into(),
        Tok::Label => "label".into(),
        Tok::Eof => "end of program".into(),
    }
}

const KEYWORDS: [&str; 14] =
    ["def", "thread", "sec", "if", "elif", "else", "while", "end", "global", "local", "return", "and", "or", "not"];

impl<'s> Parser<'s> {
    fn peek(&self) -> &Tok {
        &self.toks[self.i.min(self.toks.len() - 1)].tok
    }
    fn peek_at(&self, k: usize) -> &Tok {
        &self.toks[(self.i + k).min(self.toks.len() - 1)].tok
    }
    fn span(&self) -> Span {
        self.toks[self.i.min(self.toks.len() - 1)].span
    }
    fn prev_span(&self) -> Span {
        self.toks[self.i.saturating_sub(1)].span
    }
    fn bump(&mut self) -> Token {
        let t = self.toks[self.i.min(self.toks.len() - 1)].clone();
        if self.i < self.toks.len() - 1 {
            self.i += 1;
        }
        t
    }
    fn err_here(&self, m: String) -> Error {
        Error::at(self.src, self.span().start, m)
    }
    fn is_op(&self, op: &str) -> bool {
        matches!(self.peek(), Tok::Op(o) if *o == op)
    }
    fn is_kw(&self, kw: &str) -> bool {
        matches!(self.peek(), Tok::Ident(s) if s == kw)
    }
    fn expect_op(&mut self, op: &str) -> Result<Span, Error> {
        if self.is_op(op) {
            Ok(self.bump().span)
        } else {
            Err(self.err_here(format!("expected `{op}`, found {}", describe(self.peek()))))
        }
    }
    fn expect_newline(&mut self) -> Result<(), Error> {
        match self.peek() {
            Tok::Newline => {
                self.bump();
                Ok(())
            }
            Tok::Eof => Ok(()),
            t => Err(self.err_here(format!("expected the end of the statement, found {}", describe(t)))),
        }
    }
    fn ident(&mut self) -> Result<(String, Span), Error> {
        match self.peek().clone() {
            Tok::Ident(s) if !KEYWORDS.contains(&s.as_str()) => Ok((s, self.bump().span)),
            t => Err(self.err_here(format!("expected a name, found {}", describe(&t)))),
        }
    }
    fn enter(&mut self) -> Result<(), Error> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            return Err(self.err_here(format!("nested deeper than {MAX_DEPTH} levels")));
        }
        Ok(())
    }

    /// Statements until one of `terminators` (not consumed) or the end.
    fn block(&mut self, terminators: &[&str]) -> Result<Vec<Stmt>, Error> {
        let mut out = Vec::new();
        loop {
            match self.peek() {
                Tok::Newline => {
                    self.bump();
                }
                Tok::Eof => return Ok(out),
                Tok::Ident(s) if terminators.contains(&s.as_str()) => return Ok(out),
                Tok::Ident(s) if matches!(s.as_str(), "end" | "elif" | "else") => {
                    return Err(self.err_here(format!("`{s}` without a block to close")));
                }
                _ => out.push(self.statement()?),
            }
        }
    }

    fn header_end(&mut self) -> Result<(), Error> {
        self.expect_op(":")?;
        self.expect_newline()
    }

    fn close(&mut self, opened: Span, what: &str) -> Result<(), Error> {
        if !self.is_kw("end") {
            return Err(Error::at(self.src, opened.start, format!("this `{what}` block has no `end`")));
        }
        self.bump();
        self.expect_newline()
    }

    fn statement(&mut self) -> Result<Stmt, Error> {
        let start = self.span();
        if matches!(self.peek(), Tok::Label) {
            self.bump();
            self.expect_newline()?;
            return Ok(Stmt { kind: StmtKind::Label, span: start });
        }
        let kw = match self.peek() {
            Tok::Ident(s) => s.clone(),
            _ => String::new(),
        };
        match kw.as_str() {
            "def" | "thread" | "sec" => {
                self.bump();
                let (name, _) = self.ident()?;
                self.expect_op("(")?;
                let mut params = Vec::new();
                while !self.is_op(")") {
                    params.push(self.ident()?.0);
                    if self.is_op("=") {
                        // A default value.
                        self.bump();
                        self.expr()?;
                    }
                    if !self.is_op(")") {
                        self.expect_op(",")?;
                    }
                }
                self.bump();
                let head = start.to(self.span());
                self.header_end()?;
                self.enter()?;
                let body = self.block(&["end"])?;
                self.depth -= 1;
                self.close(start, &kw)?;
                Ok(Stmt { kind: StmtKind::Def { keyword: kw, name, params, body }, span: head })
            }
            "if" => {
                self.bump();
                let mut branches = Vec::new();
                let cond = self.expr()?;
                let head = start.to(cond.span);
                self.header_end()?;
                self.enter()?;
                branches.push((Some(cond), self.block(&["end", "elif", "else"])?));
                loop {
                    if self.is_kw("elif") {
                        self.bump();
                        let c = self.expr()?;
                        self.header_end()?;
                        branches.push((Some(c), self.block(&["end", "elif", "else"])?));
                    } else if self.is_kw("else") {
                        self.bump();
                        self.header_end()?;
                        branches.push((None, self.block(&["end"])?));
                        break;
                    } else {
                        break;
                    }
                }
                self.depth -= 1;
                self.close(start, "if")?;
                Ok(Stmt { kind: StmtKind::If(branches), span: head })
            }
            "while" => {
                self.bump();
                let cond = self.expr()?;
                let head = start.to(cond.span);
                self.header_end()?;
                self.enter()?;
                let body = self.block(&["end"])?;
                self.depth -= 1;
                self.close(start, "while")?;
                Ok(Stmt { kind: StmtKind::While(cond, body), span: head })
            }
            "global" | "local" => {
                self.bump();
                if matches!(self.peek_at(1), Tok::Newline | Tok::Eof) {
                    let (name, s) = self.ident()?;
                    self.expect_newline()?;
                    return Ok(Stmt { kind: StmtKind::Declare(name), span: start.to(s) });
                }
                let stmt = self.simple(start, Some(kw))?;
                Ok(stmt)
            }
            "return" | "break" | "continue" | "halt" | "run" | "join" | "kill" | "enter_critical" | "exit_critical"
                if !matches!(self.peek_at(1), Tok::Op("(" | "=" | "+=" | "-=" | "." | "[")) || kw == "return" =>
            {
                self.bump();
                let operand = if matches!(self.peek(), Tok::Newline | Tok::Eof) { None } else { Some(self.expr()?) };
                let span = start.to(self.prev_span());
                self.expect_newline()?;
                Ok(Stmt { kind: StmtKind::Keyword(kw, operand), span })
            }
            _ => self.simple(start, None),
        }
    }

    /// An assignment or an expression statement.
    fn simple(&mut self, start: Span, qualifier: Option<String>) -> Result<Stmt, Error> {
        let e = self.expr()?;
        let kind = match self.peek() {
            Tok::Op(op @ ("=" | "+=" | "-=")) => {
                let op = *op;
                if !matches!(e.kind, ExprKind::Ident(_) | ExprKind::Index(..) | ExprKind::Member(..)) {
                    return Err(Error::at(self.src, e.span.start, "cannot assign to this expression".into()));
                }
                self.bump();
                let value = self.expr()?;
                StmtKind::Assign { qualifier, target: e, op, value }
            }
            _ if qualifier.is_some() => return Err(self.err_here("expected `=` after the variable".into())),
            _ => StmtKind::Expr(e),
        };
        let span = start.to(self.prev_span());
        self.expect_newline()?;
        Ok(Stmt { kind, span })
    }

    fn expr(&mut self) -> Result<Expr, Error> {
        self.enter()?;
        let e = self.binary(0);
        self.depth -= 1;
        e
    }

    fn binary(&mut self, level: usize) -> Result<Expr, Error> {
        const LEVELS: [&[&str]; 6] =
            [&["or"], &["and"], &["==", "!=", "<", "<=", ">", ">="], &["+", "-"], &["*", "/", "%"], &["^"]];
        if level == LEVELS.len() {
            return self.unary();
        }
        let mut lhs = self.binary(level + 1)?;
        let entered = self.depth;
        let out = loop {
            let op = match self.peek() {
                Tok::Op(o) => LEVELS[level].iter().find(|x| *x == o).copied(),
                Tok::Ident(s) => LEVELS[level].iter().find(|x| **x == s.as_str()).copied(),
                _ => None,
            };
            let Some(op) = op else { break Ok(lhs) };
            // Each operator of a chain nests the tree one level deeper.
            if let Err(e) = self.enter() {
                break Err(e);
            }
            self.bump();
            let rhs = match self.binary(level + 1) {
                Ok(r) => r,
                Err(e) => break Err(e),
            };
            let span = lhs.span.to(rhs.span);
            lhs = Expr { kind: ExprKind::Binary(op, Box::new(lhs), Box::new(rhs)), span };
        };
        self.depth = entered;
        out
    }

    fn unary(&mut self) -> Result<Expr, Error> {
        let start = self.span();
        let op = if self.is_op("-") {
            Some("-")
        } else if self.is_op("+") {
            Some("+")
        } else if self.is_kw("not") {
            Some("not")
        } else {
            None
        };
        if let Some(op) = op {
            self.bump();
            self.enter()?;
            let e = self.unary()?;
            self.depth -= 1;
            let span = start.to(e.span);
            return Ok(Expr { kind: ExprKind::Unary(op, Box::new(e)), span });
        }
        self.postfix()
    }

    fn postfix(&mut self) -> Result<Expr, Error> {
        let entered = self.depth;
        let out = self.postfix_chain();
        self.depth = entered;
        out
    }

    fn postfix_chain(&mut self) -> Result<Expr, Error> {
        let mut e = self.atom()?;
        loop {
            if self.is_op("(") || self.is_op("[") || self.is_op(".") {
                // Each call, index or member of a chain nests the tree one level deeper.
                self.enter()?;
            }
            if self.is_op("(") {
                self.bump();
                let args = self.args()?;
                let end = self.expect_op(")")?;
                let span = e.span.to(end);
                e = Expr { kind: ExprKind::Call { callee: Box::new(e), args }, span };
            } else if self.is_op("[") {
                self.bump();
                let i = self.expr()?;
                let end = self.expect_op("]")?;
                let span = e.span.to(end);
                e = Expr { kind: ExprKind::Index(Box::new(e), Box::new(i)), span };
            } else if self.is_op(".") {
                self.bump();
                let (name, s) = self.ident()?;
                let span = e.span.to(s);
                e = Expr { kind: ExprKind::Member(Box::new(e), name), span };
            } else {
                return Ok(e);
            }
        }
    }

    fn args(&mut self) -> Result<Vec<Arg>, Error> {
        let mut out = Vec::new();
        while !self.is_op(")") {
            let start = self.span();
            let name = match (self.peek().clone(), self.peek_at(1)) {
                (Tok::Ident(n), Tok::Op("=")) => {
                    self.bump();
                    self.bump();
                    Some(n)
                }
                _ => None,
            };
            let value = self.expr()?;
            out.push(Arg { name, span: start.to(value.span), value });
            if !self.is_op(")") {
                self.expect_op(",")?;
            }
        }
        Ok(out)
    }

    fn list(&mut self) -> Result<(Vec<Expr>, Span), Error> {
        self.expect_op("[")?;
        let mut items = Vec::new();
        while !self.is_op("]") {
            items.push(self.expr()?);
            if !self.is_op("]") {
                self.expect_op(",")?;
            }
        }
        Ok((items, self.bump().span))
    }

    fn atom(&mut self) -> Result<Expr, Error> {
        let start = self.span();
        match self.peek().clone() {
            Tok::Num(v) => {
                self.bump();
                Ok(Expr { kind: ExprKind::Num(v), span: start })
            }
            Tok::Str(s) => {
                self.bump();
                Ok(Expr { kind: ExprKind::Str(s), span: start })
            }
            Tok::Ident(s) if s == "True" || s == "False" => {
                self.bump();
                Ok(Expr { kind: ExprKind::Bool(s == "True"), span: start })
            }
            Tok::Ident(s) if s == "p" && matches!(self.peek_at(1), Tok::Op("[")) => {
                self.bump();
                let (items, end) = self.list()?;
                Ok(Expr { kind: ExprKind::Pose(items), span: start.to(end) })
            }
            Tok::Op("[") => {
                let (items, end) = self.list()?;
                Ok(Expr { kind: ExprKind::List(items), span: start.to(end) })
            }
            Tok::Op("(") => {
                self.bump();
                let e = self.expr()?;
                let end = self.expect_op(")")?;
                Ok(Expr { kind: ExprKind::Paren(Box::new(e)), span: start.to(end) })
            }
            Tok::Ident(_) => {
                let (name, span) = self.ident()?;
                Ok(Expr { kind: ExprKind::Ident(name), span })
            }
            t => Err(self.err_here(format!("expected a value, found {}", describe(&t)))),
        }
    }
}
