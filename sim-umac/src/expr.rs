//! Arithmetic expressions and conditions over I/M/P/Q variables, as online
//! assignments and PLC statements use them: parsing from tokens and evaluation.
//!
//! `+ - * / %`, parentheses, unary minus, `ABS() INT() SQRT()`; conditions
//! compare two expressions with `= != < > <= >=` (or `!> !<`) and combine
//! with `AND` / `OR` (AND binds tighter) and parentheses.

use crate::error::{PmacError, ERR_DATA};
use crate::lex::{Tok, Token};
use crate::vars::{VarKind, VarRef, VarStore, VAR_COUNT};

/// A cursor over the tokens of one line.
#[derive(Debug, Clone)]
pub struct Cursor<'a> {
    toks: &'a [Token],
    pos: usize,
    /// Length of the line (offset reported at its end).
    end: usize,
}

impl<'a> Cursor<'a> {
    /// A cursor at the first token; `line_len` is the offset of the line's end.
    pub fn new(toks: &'a [Token], line_len: usize) -> Self {
        Self {
            toks,
            pos: 0,
            end: line_len,
        }
    }

    /// The next token, if any.
    pub fn peek(&self) -> Option<&'a Tok> {
        self.toks.get(self.pos).map(|t| &t.kind)
    }

    /// The token after the next one.
    pub fn peek2(&self) -> Option<&'a Tok> {
        self.toks.get(self.pos + 1).map(|t| &t.kind)
    }

    /// Take the next token.
    pub fn next_tok(&mut self) -> Option<&'a Tok> {
        let t = self.toks.get(self.pos).map(|t| &t.kind);
        if t.is_some() {
            self.pos += 1;
        }
        t
    }

    /// Byte offset of the next token (the line end when none is left).
    pub fn offset(&self) -> usize {
        self.toks.get(self.pos).map_or(self.end, |t| t.offset)
    }

    /// Whether all tokens are used.
    pub fn at_end(&self) -> bool {
        self.pos >= self.toks.len()
    }

    /// Step back over the token just taken.
    pub fn back(&mut self) {
        self.pos = self.pos.saturating_sub(1);
    }

    /// Take the next token if it equals `tok`.
    pub fn eat(&mut self, tok: &Tok) -> bool {
        if self.peek() == Some(tok) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    /// Take the next token if it is the word `word`.
    pub fn eat_word(&mut self, word: &str) -> bool {
        if matches!(self.peek(), Some(Tok::Word(w)) if w == word) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    /// Require `tok` next.
    pub fn expect(&mut self, tok: &Tok, what: &str) -> Result<(), PmacError> {
        if self.eat(tok) {
            Ok(())
        } else {
            Err(self.error(format!("expected {what}")))
        }
    }

    /// An ERR003 at the current position.
    pub fn error(&self, reason: impl Into<String>) -> PmacError {
        PmacError::new(ERR_DATA, self.offset(), reason)
    }

    /// A non-negative integer literal.
    pub fn integer(&mut self, what: &str) -> Result<u32, PmacError> {
        match self.peek() {
            Some(Tok::Num { value, int: true }) if *value <= f64::from(u32::MAX) => {
                self.pos += 1;
                Ok(*value as u32)
            }
            _ => Err(self.error(format!("expected {what}"))),
        }
    }

    /// A variable reference `I`/`M`/`P`/`Q` followed by its number.
    pub fn var_ref(&mut self) -> Result<Option<VarRef>, PmacError> {
        let Some(Tok::Word(w)) = self.peek() else {
            return Ok(None);
        };
        let Some(kind) = VarKind::from_letter(w) else {
            return Ok(None);
        };
        if !matches!(self.peek2(), Some(Tok::Num { .. })) {
            return Ok(None);
        }
        self.pos += 1;
        let at = self.offset();
        let n = self.integer("a variable number")?;
        if n as usize >= VAR_COUNT {
            return Err(PmacError::new(
                ERR_DATA,
                at,
                format!(
                    "{}{n} is beyond {}{}",
                    kind.letter(),
                    kind.letter(),
                    VAR_COUNT - 1
                ),
            ));
        }
        Ok(Some(VarRef {
            kind,
            index: n as u16,
        }))
    }

    /// Save the position (for backtracking).
    fn mark(&self) -> usize {
        self.pos
    }

    /// Restore a saved position.
    fn reset(&mut self, mark: usize) {
        self.pos = mark;
    }
}

/// Binary arithmetic operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BinOp {
    /// `+`
    Add,
    /// `-`
    Sub,
    /// `*`
    Mul,
    /// `/` (division by zero yields 0)
    Div,
    /// `%` (remainder; by zero yields 0)
    Rem,
}

/// Built-in functions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Func {
    /// `ABS`
    Abs,
    /// `INT` (truncate toward −∞ as PMAC does)
    Int,
    /// `SQRT` (of a negative number yields 0)
    Sqrt,
}

/// An arithmetic expression.
#[derive(Debug, Clone, PartialEq)]
pub enum Expr {
    /// A constant.
    Const(f64),
    /// A variable's value.
    Var(VarRef),
    /// Unary minus.
    Neg(Box<Expr>),
    /// A binary operation.
    Bin(BinOp, Box<Expr>, Box<Expr>),
    /// A function call.
    Call(Func, Box<Expr>),
}

/// Comparison operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CmpOp {
    /// `=`
    Eq,
    /// `!=`
    Ne,
    /// `<`
    Lt,
    /// `>`
    Gt,
    /// `<=` / `!>`
    Le,
    /// `>=` / `!<`
    Ge,
}

/// A condition.
#[derive(Debug, Clone, PartialEq)]
pub enum Cond {
    /// A comparison.
    Cmp(CmpOp, Expr, Expr),
    /// Both hold.
    And(Box<Cond>, Box<Cond>),
    /// Either holds.
    Or(Box<Cond>, Box<Cond>),
}

impl Expr {
    /// Parse an expression; it ends at the first token that cannot continue it.
    pub fn parse(c: &mut Cursor<'_>) -> Result<Expr, PmacError> {
        let mut left = Self::term(c)?;
        loop {
            let op = match c.peek() {
                Some(Tok::Plus) => BinOp::Add,
                Some(Tok::Minus) => BinOp::Sub,
                _ => return Ok(left),
            };
            c.next_tok();
            let right = Self::term(c)?;
            left = Expr::Bin(op, Box::new(left), Box::new(right));
        }
    }

    fn term(c: &mut Cursor<'_>) -> Result<Expr, PmacError> {
        let mut left = Self::unary(c)?;
        loop {
            let op = match c.peek() {
                Some(Tok::Star) => BinOp::Mul,
                Some(Tok::Slash) => BinOp::Div,
                Some(Tok::Percent) => BinOp::Rem,
                _ => return Ok(left),
            };
            c.next_tok();
            let right = Self::unary(c)?;
            left = Expr::Bin(op, Box::new(left), Box::new(right));
        }
    }

    fn unary(c: &mut Cursor<'_>) -> Result<Expr, PmacError> {
        if c.eat(&Tok::Minus) {
            return Ok(match Self::unary(c)? {
                Expr::Const(v) => Expr::Const(-v),
                e => Expr::Neg(Box::new(e)),
            });
        }
        if c.eat(&Tok::Plus) {
            return Self::unary(c);
        }
        Self::primary(c)
    }

    fn primary(c: &mut Cursor<'_>) -> Result<Expr, PmacError> {
        if let Some(var) = c.var_ref()? {
            return Ok(Expr::Var(var));
        }
        match c.peek() {
            Some(Tok::Num { value, .. }) => {
                c.next_tok();
                Ok(Expr::Const(*value))
            }
            Some(Tok::LParen) => {
                c.next_tok();
                let e = Self::parse(c)?;
                c.expect(&Tok::RParen, "')'")?;
                Ok(e)
            }
            Some(Tok::Word(w)) => {
                let func = match w.as_str() {
                    "ABS" => Func::Abs,
                    "INT" => Func::Int,
                    "SQRT" => Func::Sqrt,
                    _ => return Err(c.error(format!("expected a value, found {w}"))),
                };
                c.next_tok();
                c.expect(&Tok::LParen, "'(' after a function name")?;
                let e = Self::parse(c)?;
                c.expect(&Tok::RParen, "')'")?;
                Ok(Expr::Call(func, Box::new(e)))
            }
            _ => Err(c.error("expected a value")),
        }
    }

    /// Evaluate against `store`.
    pub fn eval(&self, store: &impl VarStore) -> f64 {
        match self {
            Expr::Const(v) => *v,
            Expr::Var(v) => store.get(*v),
            Expr::Neg(e) => -e.eval(store),
            Expr::Bin(op, a, b) => {
                let (a, b) = (a.eval(store), b.eval(store));
                match op {
                    BinOp::Add => a + b,
                    BinOp::Sub => a - b,
                    BinOp::Mul => a * b,
                    BinOp::Div if b == 0.0 => 0.0,
                    BinOp::Div => a / b,
                    BinOp::Rem if b == 0.0 => 0.0,
                    BinOp::Rem => a % b,
                }
            }
            Expr::Call(f, e) => {
                let v = e.eval(store);
                match f {
                    Func::Abs => v.abs(),
                    Func::Int => v.floor(),
                    Func::Sqrt if v < 0.0 => 0.0,
                    Func::Sqrt => v.sqrt(),
                }
            }
        }
    }
}

impl Cond {
    /// Parse a condition (`P1 > 0 AND (M121 = 1 OR M122 = 1)`).
    pub fn parse(c: &mut Cursor<'_>) -> Result<Cond, PmacError> {
        let mut left = Self::and_list(c)?;
        while c.eat_word("OR") {
            let right = Self::and_list(c)?;
            left = Cond::Or(Box::new(left), Box::new(right));
        }
        Ok(left)
    }

    fn and_list(c: &mut Cursor<'_>) -> Result<Cond, PmacError> {
        let mut left = Self::atom(c)?;
        while c.eat_word("AND") {
            let right = Self::atom(c)?;
            left = Cond::And(Box::new(left), Box::new(right));
        }
        Ok(left)
    }

    fn atom(c: &mut Cursor<'_>) -> Result<Cond, PmacError> {
        let mark = c.mark();
        let first_try = Self::comparison(c);
        if first_try.is_ok() || c.peek_at(mark) != Some(&Tok::LParen) {
            return first_try;
        }
        c.reset(mark);
        c.expect(&Tok::LParen, "'('")?;
        let inner = Self::parse(c)?;
        c.expect(&Tok::RParen, "')' closing the condition")?;
        Ok(inner)
    }

    fn comparison(c: &mut Cursor<'_>) -> Result<Cond, PmacError> {
        let a = Expr::parse(c)?;
        let op = match c.peek() {
            Some(Tok::Eq) => CmpOp::Eq,
            Some(Tok::Ne) => CmpOp::Ne,
            Some(Tok::Lt) => CmpOp::Lt,
            Some(Tok::Gt) => CmpOp::Gt,
            Some(Tok::Le) => CmpOp::Le,
            Some(Tok::Ge) => CmpOp::Ge,
            _ => return Err(c.error("expected a comparison (= != < > <= >=)")),
        };
        c.next_tok();
        let b = Expr::parse(c)?;
        Ok(Cond::Cmp(op, a, b))
    }

    /// Evaluate against `store`.
    pub fn eval(&self, store: &impl VarStore) -> bool {
        match self {
            Cond::Cmp(op, a, b) => {
                let (a, b) = (a.eval(store), b.eval(store));
                match op {
                    CmpOp::Eq => a == b,
                    CmpOp::Ne => a != b,
                    CmpOp::Lt => a < b,
                    CmpOp::Gt => a > b,
                    CmpOp::Le => a <= b,
                    CmpOp::Ge => a >= b,
                }
            }
            Cond::And(a, b) => a.eval(store) && b.eval(store),
            Cond::Or(a, b) => a.eval(store) || b.eval(store),
        }
    }
}

impl Cursor<'_> {
    fn peek_at(&self, pos: usize) -> Option<&Tok> {
        self.toks.get(pos).map(|t| &t.kind)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lex::tokenize;
    use crate::vars::MapStore as Store;

    fn p(n: u16) -> VarRef {
        VarRef {
            kind: VarKind::P,
            index: n,
        }
    }

    fn eval(text: &str, store: &Store) -> f64 {
        let toks = tokenize(text);
        let mut c = Cursor::new(&toks, text.len());
        let e = Expr::parse(&mut c).unwrap();
        assert!(c.at_end(), "{text}: tokens left");
        e.eval(store)
    }

    fn cond(text: &str, store: &Store) -> bool {
        let toks = tokenize(text);
        let mut c = Cursor::new(&toks, text.len());
        let e = Cond::parse(&mut c).unwrap();
        assert!(c.at_end(), "{text}: tokens left");
        e.eval(store)
    }

    #[test]
    fn precedence_parentheses_and_unary_minus() {
        let s = Store::default();
        assert_eq!(eval("1+2*3", &s), 7.0);
        assert_eq!(eval("(1+2)*3", &s), 9.0);
        assert_eq!(eval("-2*-3", &s), 6.0);
        assert_eq!(eval("-(2+3)", &s), -5.0);
        assert_eq!(eval("10-4-3", &s), 3.0);
        assert_eq!(eval("8/4/2", &s), 1.0);
        assert_eq!(eval("7%4", &s), 3.0);
        assert_eq!(eval("$10+1", &s), 17.0);
        assert_eq!(eval("5/0", &s), 0.0);
        assert_eq!(eval("ABS(-3)+INT(2.7)+SQRT(16)", &s), 9.0);
        assert_eq!(eval("INT(-2.5)", &s), -3.0);
    }

    #[test]
    fn variables() {
        let mut s = Store::default();
        s.set(p(1), 2.5);
        s.set(p(2), 4.0);
        assert_eq!(eval("P1*P2 + -P1", &s), 7.5);
    }

    #[test]
    fn an_expression_ends_where_the_next_command_starts() {
        let text = "5 P2=6";
        let toks = tokenize(text);
        let mut c = Cursor::new(&toks, text.len());
        assert_eq!(Expr::parse(&mut c).unwrap(), Expr::Const(5.0));
        assert_eq!(c.peek(), Some(&Tok::Word("P".into())));
    }

    #[test]
    fn conditions() {
        let mut s = Store::default();
        s.set(p(1), 3.0);
        assert!(cond("(P1 = 3)", &s));
        assert!(cond("(P1 != 2)", &s));
        assert!(cond("(P1+1 > 3)", &s));
        assert!(cond("((P1+1)*2 >= 8)", &s));
        assert!(!cond("(P1 < 3)", &s));
        assert!(cond("(P1 <= 3)", &s));
        assert!(cond("(P1 !> 3)", &s));
        assert!(cond("(P1 > 0 AND P2 = 0)", &s));
        assert!(cond("(P1 < 0 OR P2 = 0)", &s));
        assert!(!cond("(P1 < 0 OR P2 = 0 AND P1 = 0)", &s));
        assert!(cond("((P1 < 0 OR P2 = 0) AND P1 = 3)", &s));
        assert!(cond("(P1 < 0) OR (P2 = 0)", &s));
    }

    #[test]
    fn errors_name_the_offset() {
        let text = "P1 + * 3";
        let toks = tokenize(text);
        let mut c = Cursor::new(&toks, text.len());
        let err = Expr::parse(&mut c).unwrap_err();
        assert_eq!(err.code, 3);
        assert_eq!(err.offset, 5);
        let text = "(P1 3)";
        let toks = tokenize(text);
        let mut c = Cursor::new(&toks, text.len());
        assert!(Cond::parse(&mut c).is_err());
        let text = "P9000";
        let toks = tokenize(text);
        let mut c = Cursor::new(&toks, text.len());
        let err = Expr::parse(&mut c).unwrap_err();
        assert!(err.reason.contains("P9000"));
        let text = "FOO(1)";
        let toks = tokenize(text);
        let mut c = Cursor::new(&toks, text.len());
        assert!(Expr::parse(&mut c).is_err());
    }
}
