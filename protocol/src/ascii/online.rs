//! What each online command of a command line does, as far as a host that
//! guards its controller needs to know: variable queries, assignments and
//! M-variable definitions (with the address they point at), PLC enables
//! and disables, buffer opens, resets, saves, motor and coordinate-system
//! addressing. Built on the [`lex`](super::lex) tokens, so spacing, case,
//! hex and ranges (`i 5 = 0`, `P$3E8`, `I100,8,100`) read as the controller
//! reads them. A line this parser cannot follow is an error naming the byte:
//! a guard refuses it rather than guess.

use thiserror::Error;

use super::lex::{tokenize, Tok, Token};

/// The four kinds of numbered variables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VarKind {
    /// `I` (set-up).
    I,
    /// `P` (global user).
    P,
    /// `Q` (coordinate-system user).
    Q,
    /// `M` (pointers to memory).
    M,
}

impl VarKind {
    fn from_word(w: &str) -> Option<Self> {
        match w {
            "I" => Some(Self::I),
            "P" => Some(Self::P),
            "Q" => Some(Self::Q),
            "M" => Some(Self::M),
            _ => None,
        }
    }

    /// The letter.
    pub fn letter(self) -> char {
        match self {
            Self::I => 'I',
            Self::P => 'P',
            Self::Q => 'Q',
            Self::M => 'M',
        }
    }
}

/// The variables a command names: `P5` (one), `P1..3` (a range), or
/// `I100,8,100` (eight, 100 apart).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Vars {
    /// Which kind.
    pub kind: VarKind,
    /// The first number.
    pub first: u32,
    /// How many (at least 1).
    pub count: u32,
    /// The step between them (at least 1).
    pub stride: u32,
}

impl Vars {
    /// Whether `kind` `n` is one of them.
    pub fn contains(&self, kind: VarKind, n: u32) -> bool {
        kind == self.kind
            && n >= self.first
            && (n - self.first) % self.stride == 0
            && (n - self.first) / self.stride < self.count
    }

    /// Each number named, in order.
    pub fn numbers(&self) -> impl Iterator<Item = u32> + '_ {
        (0..self.count).map(move |k| self.first + k * self.stride)
    }
}

impl std::fmt::Display for Vars {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let l = self.kind.letter();
        match (self.count, self.stride) {
            (1, _) => write!(f, "{l}{}", self.first),
            (n, 1) => write!(f, "{l}{}..{}", self.first, self.first + n - 1),
            (n, s) => write!(f, "{l}{},{n},{s}", self.first),
        }
    }
}

/// Where an M-variable definition points.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// `Mn->X:$addr…` and the like: a memory address in a named space
    /// (`X`, `Y`, `DP`, `L`, `F`, `D`, `TWB`, …; upper-case).
    Address { space: String, address: u32 },
    /// `Mn->*`: the variable holds its own value, pointing at nothing.
    SelfReferenced,
}

/// One online command and the byte it starts at.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Online {
    /// What it does.
    pub command: Command,
    /// Byte offset of its first token in the line.
    pub offset: usize,
}

/// What an online command does.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// `P5`: answers the values.
    Query(Vars),
    /// `P5=expr`.
    Assign(Vars),
    /// `M5->…`: (re)defines M-variables.
    Define(Vars, Target),
    /// `M5->`: answers the definitions.
    DefinitionQuery(Vars),
    /// `ENABLE PLC 1,3` / `DISABLE PLCC 0..2`.
    Plc {
        enable: bool,
        /// `PLCC` (compiled) rather than `PLC`.
        compiled: bool,
        /// The programs, each a first..=last range.
        programs: Vec<(u32, u32)>,
    },
    /// `OPEN PLC 1`, `OPEN PROG 10`, `OPEN ROT`: opens a buffer for
    /// program text.
    Open { buffer: String },
    /// `CLOSE`.
    Close,
    /// `CLEAR` (the open buffer's contents).
    Clear,
    /// `LIST …`: answers a buffer's listing.
    List,
    /// `$$$`: a full reset (as at power-on: the saved set-up is reloaded).
    Reset,
    /// `$$$***`: a re-initialisation (factory defaults).
    Reinitialise,
    /// `SAVE`: copies the set-up to flash.
    Save,
    /// `#n`: addresses motor n.
    Motor(u32),
    /// `&n`: addresses coordinate system n.
    CoordinateSystem(u32),
    /// `?`, `??`, `???`: status words.
    Status,
    /// A known command word with no variable or buffer effect (`VER`,
    /// `CID`, a motor's `J+` / `K` / `P` …), upper-case.
    Word(String),
    /// `SIM …` (sim-umac's own commands); the rest of the line is theirs.
    Sim,
    /// `CMD"…"`: the quoted line's own commands.
    Cmd(Vec<Online>),
}

/// A command line this parser cannot follow.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("byte {offset}: {reason}")]
pub struct OnlineError {
    /// Byte offset in the line.
    pub offset: usize,
    /// What was expected.
    pub reason: String,
}

/// Command words that only read, address or move a motor, with no effect on
/// variables or buffers. Any other word is an error (see [`parse`]).
const WORDS: &[&str] = &[
    "VER", "VERSION", "CID", "CPU", "TYPE", "DATE", "SID", // identification
    "J", "K", "A", "O", "P", "V", "F", "HM", "HMZ", // motor commands
];

/// Functions an expression may call.
const FUNCTIONS: &[&str] = &[
    "SIN", "COS", "TAN", "ASIN", "ACOS", "ATAN", "ATAN2", "LN", "EXP", "SQRT", "ABS", "INT",
];

/// Splits a command line into its online commands. Unknown command words,
/// program statements (`IF`, `WHILE`) outside a buffer, and anything that
/// does not fit the grammar are errors.
pub fn parse(line: &str) -> Result<Vec<Online>, OnlineError> {
    let tokens = tokenize(line);
    let mut p = Parser {
        tokens: &tokens,
        at: 0,
        end: line.len(),
    };
    p.line()
}

struct Parser<'t> {
    tokens: &'t [Token],
    at: usize,
    /// The line's length (the offset reported at its end).
    end: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<&Tok> {
        self.tokens.get(self.at).map(|t| &t.kind)
    }

    fn peek_at(&self, k: usize) -> Option<&Tok> {
        self.tokens.get(self.at + k).map(|t| &t.kind)
    }

    fn offset(&self) -> usize {
        self.tokens.get(self.at).map_or(self.end, |t| t.offset)
    }

    fn next(&mut self) -> Option<&Tok> {
        let t = self.tokens.get(self.at).map(|t| &t.kind);
        if t.is_some() {
            self.at += 1;
        }
        t
    }

    fn error<T>(&self, reason: impl Into<String>) -> Result<T, OnlineError> {
        Err(OnlineError {
            offset: self.offset(),
            reason: reason.into(),
        })
    }

    fn eat(&mut self, tok: &Tok) -> bool {
        if self.peek() == Some(tok) {
            self.at += 1;
            true
        } else {
            false
        }
    }

    fn integer(&mut self, what: &str) -> Result<u32, OnlineError> {
        match self.peek() {
            Some(&Tok::Num { value, int: true }) if value <= f64::from(u32::MAX) => {
                self.at += 1;
                Ok(value as u32)
            }
            _ => self.error(format!("expected {what} (an integer)")),
        }
    }

    fn line(&mut self) -> Result<Vec<Online>, OnlineError> {
        let mut out = Vec::new();
        while self.peek().is_some() {
            let offset = self.offset();
            let command = self.command()?;
            let sim = command == Command::Sim;
            out.push(Online { command, offset });
            if sim {
                break;
            }
        }
        Ok(out)
    }

    fn command(&mut self) -> Result<Command, OnlineError> {
        let Some(tok) = self.peek().cloned() else {
            return self.error("expected a command");
        };
        match tok {
            Tok::Reset => {
                self.at += 1;
                if (0..3).all(|k| self.peek_at(k) == Some(&Tok::Star)) {
                    self.at += 3;
                    Ok(Command::Reinitialise)
                } else {
                    Ok(Command::Reset)
                }
            }
            Tok::Hash => {
                self.at += 1;
                Ok(Command::Motor(self.integer("a motor number after #")?))
            }
            Tok::Other('&') => {
                self.at += 1;
                Ok(Command::CoordinateSystem(
                    self.integer("a coordinate system after &")?,
                ))
            }
            Tok::Question(_) => {
                self.at += 1;
                Ok(Command::Status)
            }
            Tok::Word(w) => {
                if let Some(kind) = VarKind::from_word(&w) {
                    if matches!(self.peek_at(1), Some(Tok::Num { .. })) {
                        self.at += 1;
                        return self.variable(kind);
                    }
                }
                self.at += 1;
                self.word(&w)
            }
            other => self.error(format!("unexpected {other:?}")),
        }
    }

    fn word(&mut self, w: &str) -> Result<Command, OnlineError> {
        let at = self.at - 1;
        let offset = self.tokens[at].offset;
        match w {
            "SAVE" | "SAV" => Ok(Command::Save),
            "CLOSE" | "CLS" => Ok(Command::Close),
            "CLEAR" | "CLR" => Ok(Command::Clear),
            "OPEN" => match self.next().cloned() {
                Some(Tok::Word(buffer)) => {
                    if matches!(self.peek(), Some(Tok::Num { .. })) {
                        self.integer("a buffer number")?;
                    }
                    Ok(Command::Open {
                        buffer: buffer.into_string(),
                    })
                }
                _ => {
                    self.at -= 1;
                    self.error("OPEN needs a buffer (PLC n, PROG n, ROT …)")
                }
            },
            "ENABLE" | "ENA" | "DISABLE" | "DIS" => {
                let enable = w.starts_with("ENA");
                let compiled = match self.next() {
                    Some(Tok::Word(b)) if b == "PLC" => false,
                    Some(Tok::Word(b)) if b == "PLCC" => true,
                    _ => {
                        self.at -= 1;
                        return self.error(format!("{w} needs PLC or PLCC"));
                    }
                };
                let programs = self.list()?;
                Ok(Command::Plc {
                    enable,
                    compiled,
                    programs,
                })
            }
            "LIST" => {
                if let Some(Tok::Word(_)) = self.peek() {
                    self.at += 1;
                    if matches!(self.peek(), Some(Tok::Num { .. })) {
                        self.list()?;
                    }
                }
                Ok(Command::List)
            }
            "SIM" => {
                self.at = self.tokens.len();
                Ok(Command::Sim)
            }
            "CMD" => match self.next().cloned() {
                Some(Tok::Str(text)) => {
                    let inner = parse(&text).map_err(|e| OnlineError {
                        offset: offset + 4 + e.offset,
                        reason: format!("in CMD\"…\": {}", e.reason),
                    })?;
                    Ok(Command::Cmd(inner))
                }
                _ => {
                    self.at -= 1;
                    self.error("CMD needs a double-quoted command")
                }
            },
            "J" => {
                // `J+`, `J-`, `J/`, `J=`, `J=n`, `J^n`, `J:n`.
                match self.peek() {
                    Some(Tok::Plus | Tok::Minus | Tok::Slash) => self.at += 1,
                    Some(Tok::Eq | Tok::Other('^') | Tok::Colon) => {
                        self.at += 1;
                        self.signed_number();
                    }
                    _ => {}
                }
                Ok(Command::Word("J".into()))
            }
            "O" => {
                self.signed_number();
                Ok(Command::Word("O".into()))
            }
            w if WORDS.contains(&w) => Ok(Command::Word(w.to_string())),
            other => Err(OnlineError {
                offset,
                reason: format!(
                    "{other} is not an online command this parser knows (known: I/P/Q/M variables, #n, &n, ?, {}, ENABLE/DISABLE PLC, OPEN, CLOSE, CLEAR, LIST, SAVE, $$$, CMD, SIM)",
                    WORDS.join(" ")
                ),
            }),
        }
    }

    /// An optional number with an optional sign (`-12.5`); a sign without
    /// a number after it is left alone.
    fn signed_number(&mut self) {
        let sign = matches!(self.peek(), Some(Tok::Plus | Tok::Minus));
        let k = usize::from(sign);
        if matches!(self.peek_at(k), Some(Tok::Num { .. })) {
            self.at += k + 1;
        }
    }

    /// `n`, `n,m`, `n..m`, in any combination.
    fn list(&mut self) -> Result<Vec<(u32, u32)>, OnlineError> {
        let mut out = Vec::new();
        loop {
            let first = self.integer("a program number")?;
            let last = if self.eat(&Tok::DotDot) {
                self.integer("the range's last program")?
            } else {
                first
            };
            if last < first {
                return self.error(format!("range {first}..{last} runs backwards"));
            }
            out.push((first, last));
            if !self.eat(&Tok::Comma) {
                return Ok(out);
            }
        }
    }

    /// After the variable's letter.
    fn variable(&mut self, kind: VarKind) -> Result<Command, OnlineError> {
        let first = self.integer("a variable number")?;
        let (count, stride) = if self.eat(&Tok::DotDot) {
            let last = self.integer("the range's last variable")?;
            if last < first {
                return self.error(format!("range {first}..{last} runs backwards"));
            }
            (last - first + 1, 1)
        } else if self.eat(&Tok::Comma) {
            let count = self.integer("a variable count")?.max(1);
            let stride = if self.eat(&Tok::Comma) {
                self.integer("a variable stride")?.max(1)
            } else {
                1
            };
            (count, stride)
        } else {
            (1, 1)
        };
        let vars = Vars {
            kind,
            first,
            count,
            stride,
        };
        if self.eat(&Tok::Eq) {
            self.expression()?;
            return Ok(Command::Assign(vars));
        }
        if self.eat(&Tok::Arrow) {
            if kind != VarKind::M {
                return self.error("only M-variables are defined with ->");
            }
            return self.definition(vars);
        }
        Ok(Command::Query(vars))
    }

    fn definition(&mut self, vars: Vars) -> Result<Command, OnlineError> {
        match self.peek().cloned() {
            None => Ok(Command::DefinitionQuery(vars)),
            Some(Tok::Star) => {
                self.at += 1;
                Ok(Command::Define(vars, Target::SelfReferenced))
            }
            Some(Tok::Word(space)) if self.peek_at(1) == Some(&Tok::Colon) => {
                self.at += 2;
                let address = self.integer("an address")?;
                // The bit field: `,offset[,width[,format]]`.
                while self.eat(&Tok::Comma) {
                    match self.next() {
                        Some(Tok::Num { int: true, .. } | Tok::Word(_)) => {}
                        _ => {
                            self.at -= 1;
                            return self.error("expected a bit offset, width or format");
                        }
                    }
                }
                Ok(Command::Define(
                    vars,
                    Target::Address {
                        space: space.to_string(),
                        address,
                    },
                ))
            }
            // Another command follows: `M5-> M6`.
            Some(Tok::Word(w))
                if VarKind::from_word(&w).is_some() || WORDS.contains(&w.as_str()) =>
            {
                Ok(Command::DefinitionQuery(vars))
            }
            _ => self.error("expected where the M-variable points (X:$addr…, Y:, DP:, *)"),
        }
    }

    fn expression(&mut self) -> Result<(), OnlineError> {
        loop {
            self.operand()?;
            match self.peek() {
                Some(
                    Tok::Plus
                    | Tok::Minus
                    | Tok::Star
                    | Tok::Slash
                    | Tok::Percent
                    | Tok::Other('&' | '|' | '^'),
                ) => self.at += 1,
                _ => return Ok(()),
            }
        }
    }

    fn operand(&mut self) -> Result<(), OnlineError> {
        while matches!(self.peek(), Some(Tok::Plus | Tok::Minus)) {
            self.at += 1;
        }
        match self.peek().cloned() {
            Some(Tok::Num { .. }) => {
                self.at += 1;
                Ok(())
            }
            Some(Tok::LParen) => {
                self.at += 1;
                self.expression()?;
                if !self.eat(&Tok::RParen) {
                    return self.error("expected )");
                }
                Ok(())
            }
            Some(Tok::Word(w)) if VarKind::from_word(&w).is_some() => {
                self.at += 1;
                self.integer("a variable number")?;
                Ok(())
            }
            Some(Tok::Word(w)) if FUNCTIONS.contains(&w.as_str()) => {
                self.at += 1;
                if self.peek() != Some(&Tok::LParen) {
                    return self.error(format!("{w} needs a parenthesised argument"));
                }
                self.operand()
            }
            _ => self.error("expected a value (a number, a variable, a function or a parenthesis)"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn commands(line: &str) -> Vec<Command> {
        parse(line)
            .unwrap()
            .into_iter()
            .map(|o| o.command)
            .collect()
    }

    fn vars(kind: VarKind, first: u32, count: u32, stride: u32) -> Vars {
        Vars {
            kind,
            first,
            count,
            stride,
        }
    }

    #[test]
    fn variables_in_every_spelling() {
        assert_eq!(
            commands("i 5 = 0 P$3E8=P1000+1 I100,8,100=1 M101.. 103 P1"),
            vec![
                Command::Assign(vars(VarKind::I, 5, 1, 1)),
                Command::Assign(vars(VarKind::P, 1000, 1, 1)),
                Command::Assign(vars(VarKind::I, 100, 8, 100)),
                Command::Query(vars(VarKind::M, 101, 3, 1)),
                Command::Query(vars(VarKind::P, 1, 1, 1)),
            ]
        );
        assert!(vars(VarKind::I, 100, 8, 100).contains(VarKind::I, 500));
        assert!(!vars(VarKind::I, 100, 8, 100).contains(VarKind::I, 501));
        assert!(!vars(VarKind::I, 100, 8, 100).contains(VarKind::I, 900));
        assert_eq!(
            commands("P1=-(P2*3)%2 P3=ABS(-1)"),
            vec![
                Command::Assign(vars(VarKind::P, 1, 1, 1)),
                Command::Assign(vars(VarKind::P, 3, 1, 1)),
            ]
        );
    }

    #[test]
    fn definitions_say_where_they_point() {
        assert_eq!(
            commands("M101->X:$078201,0,24,S M9->* M7-> M8->DP:$060408"),
            vec![
                Command::Define(
                    vars(VarKind::M, 101, 1, 1),
                    Target::Address {
                        space: "X".into(),
                        address: 0x07_8201
                    }
                ),
                Command::Define(vars(VarKind::M, 9, 1, 1), Target::SelfReferenced),
                Command::DefinitionQuery(vars(VarKind::M, 7, 1, 1)),
                Command::Define(
                    vars(VarKind::M, 8, 1, 1),
                    Target::Address {
                        space: "DP".into(),
                        address: 0x06_0408
                    }
                ),
            ]
        );
        assert!(parse("P1->X:$1").is_err());
        assert!(parse("M1->@").is_err());
    }

    #[test]
    fn plcs_buffers_resets_and_saves() {
        assert_eq!(
            commands("dis plc 1 ENABLE PLCC 0..2,5 OPEN PLC 1 CLEAR CLOSE"),
            vec![
                Command::Plc {
                    enable: false,
                    compiled: false,
                    programs: vec![(1, 1)]
                },
                Command::Plc {
                    enable: true,
                    compiled: true,
                    programs: vec![(0, 2), (5, 5)]
                },
                Command::Open {
                    buffer: "PLC".into()
                },
                Command::Clear,
                Command::Close,
            ]
        );
        assert_eq!(
            commands("$$$***"),
            vec![Command::Reinitialise],
            "not a reset followed by stars"
        );
        assert_eq!(commands("$$$ SAV"), vec![Command::Reset, Command::Save]);
        assert_eq!(
            commands("CMD\"I5=0\""),
            vec![Command::Cmd(vec![Online {
                command: Command::Assign(vars(VarKind::I, 5, 1, 1)),
                offset: 0
            }])]
        );
    }

    #[test]
    fn motors_and_status() {
        assert_eq!(
            commands("#1J+ #2O-12.5 &1 ??? #3P"),
            vec![
                Command::Motor(1),
                Command::Word("J".into()),
                Command::Motor(2),
                Command::Word("O".into()),
                Command::CoordinateSystem(1),
                Command::Status,
                Command::Motor(3),
                Command::Word("P".into()),
            ]
        );
    }

    #[test]
    fn what_it_cannot_follow_is_an_error_naming_the_byte() {
        let e = parse("P1=1 ENAPLC1").unwrap_err();
        assert_eq!(e.offset, 5, "{e}");
        assert!(e.reason.contains("ENAPLC"), "{e}");
        assert_eq!(parse("IF (P1=1)").unwrap_err().offset, 0);
        assert_eq!(parse("P1=").unwrap_err().offset, 3);
        assert_eq!(parse("P1.5=0").unwrap_err().offset, 1);
        assert_eq!(parse("DISABLE PLC").unwrap_err().offset, 11);
        assert!(parse("CMD\"OPEN\"").is_err());
    }
}
