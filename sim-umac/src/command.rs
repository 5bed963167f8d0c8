//! The online command interpreter: one GETRESPONSE payload in, the reply
//! text out, framed by the controller's global I3 (handshake) and I6 (error
//! report): one setting for every port, as on a Turbo PMAC.
//!
//! Several commands may share a line; each query answers one line, in order.
//! A command that fails ends its line with `BELL ERRnnn CR` (no ACK); the
//! lines of a multi-line payload are handled one after another.

use crate::error::{PmacError, ERR_CHAR, ERR_DATA, ERR_IN_USE, ERR_NO_BUFFER, ERR_NO_PROGRAM};
use crate::expr::{Cursor, Expr};
use crate::format;
use crate::lex::{tokenize, Tok};
use crate::memory::CHANNELS;
use crate::mvar::MDef;
use crate::plc::{Statement, PLC_COUNT};
use crate::pmac::Controller;
use crate::pmac::{q_register, AxisDef, COORD_SYSTEMS, MAX_PROG, MOTORS};
use crate::vars::{is_hex_ivar, VarKind, VarRef, VarStore, VAR_COUNT};

/// The per-connection state of the command interpreter.
#[derive(Debug, Clone)]
pub struct Session {
    /// Session id (owner of open buffers).
    pub id: u64,
    /// The addressed motor (`#n`), 1-based.
    pub motor: usize,
    /// The PLC buffer this session holds open.
    pub open_plc: Option<usize>,
    /// The motion program buffer this session holds open.
    pub open_prog: Option<u32>,
    /// The addressed coordinate system (`&n`), 1-based.
    pub cs: usize,
    /// The last payload held a `SIM` command other than `SIM STEP` (link
    /// faults spare its reply).
    pub sim_in_line: bool,
    /// The last payload held a `SIM STEP` (a lockstep exchange: in lockstep
    /// timing the only replies link faults take).
    pub step_in_line: bool,
    /// Bytes of the running payload's reply before its current line (what
    /// [`Target::before_command`] is told was produced).
    pub reply_base: usize,
    epoch: u64,
}

impl Session {
    /// A new session of `controller`.
    pub fn new(controller: &mut Controller) -> Self {
        let id = controller.new_session_id();
        Self {
            id,
            motor: 1,
            open_plc: None,
            open_prog: None,
            cs: 1,
            sim_in_line: false,
            reply_base: 0,
            step_in_line: false,
            epoch: controller.epoch(),
        }
    }
}

/// What the interpreter runs commands against: the controller, and the
/// simulator's own `SIM …` commands.
pub trait Target {
    /// The controller.
    fn controller(&mut self) -> &mut Controller;
    /// Handle one `SIM …` command; the cursor stands after `SIM` and must be
    /// left after the command's last token. Reply lines go through `reply`.
    fn sim_command(&mut self, c: &mut Cursor<'_>, reply: &mut Reply<'_>) -> Result<(), PmacError>;
    /// Called before a command line is taken up (the Turbo task model
    /// waits here for the background time it costs).
    fn before_line(&mut self) {}
    /// Called before each command of a line, with the bytes of the
    /// payload's reply produced so far.
    fn before_command(&mut self, _produced: usize) {}
}

impl Target for Controller {
    fn controller(&mut self) -> &mut Controller {
        self
    }

    /// A bare controller knows `SIM STEP n` (run n servo cycles) and `SIM CYCLES`.
    fn sim_command(&mut self, c: &mut Cursor<'_>, reply: &mut Reply<'_>) -> Result<(), PmacError> {
        if self.in_plc_commands() {
            return Err(c.error("SIM commands cannot come from a PLC"));
        }
        if c.eat_word("STEP") {
            let at = c.offset();
            let n = c.integer("a cycle count")?;
            if n > crate::machine::MAX_STEP {
                return Err(PmacError::new(
                    ERR_DATA,
                    at,
                    "too many cycles for one SIM STEP",
                ));
            }
            for _ in 0..n {
                self.servo_cycle();
            }
            Ok(())
        } else if c.eat_word("CYCLES") {
            reply.line(&self.cycles().to_string());
            Ok(())
        } else {
            Err(c.error("unknown SIM command"))
        }
    }
}

/// Reply text under construction, framed by I3: with I3 = 1 or 3 every
/// line is `LF DATA CR`, with I3 = 0 or 2 `DATA CR` (Software Reference, I3).
pub struct Reply<'a> {
    out: &'a mut String,
    i3: u8,
}

impl Reply<'_> {
    /// One reply line.
    pub fn line(&mut self, text: &str) {
        self.begin();
        self.out.push_str(text);
        self.out.push('\r');
    }

    /// One reply line holding a number, as [`format::number`] prints it.
    pub fn number(&mut self, v: f64) {
        self.begin();
        format::push_number(self.out, v);
        self.out.push('\r');
    }

    /// One reply line holding an address, as [`format::hex`] prints it.
    fn hex(&mut self, v: f64) {
        self.begin();
        format::push_hex(self.out, v);
        self.out.push('\r');
    }

    fn begin(&mut self) {
        if self.i3 & 1 == 1 {
            self.out.push('\n');
        }
    }
}

/// The controller's I3 (handshake), 0–3.
pub fn handshake(controller: &Controller) -> u8 {
    controller.core.ivars[3] as u8
}

/// The controller's I6 (error reporting), 0–3.
fn error_mode(controller: &Controller) -> u8 {
    controller.core.ivars[6] as u8
}

/// How a line ended without error.
enum LineEnd {
    /// Normally: acknowledge per I3.
    Ack,
    /// With its own terminator already written (SAVE's lone NUL).
    NoAck,
}

/// Run one GETRESPONSE (or SENDLINE) payload and return the reply text.
pub fn execute(target: &mut impl Target, session: &mut Session, text: &str) -> String {
    let mut out = String::new();
    // Messages PLCs sent since the last reply come first.
    if !target.controller().in_plc_commands() {
        out = target.controller().take_unsolicited();
    }
    let mut any = false;
    session.sim_in_line = false;
    session.step_in_line = false;
    for line in text.split(['\r', '\n', '\0']) {
        if line.trim().is_empty() {
            continue;
        }
        any = true;
        session.reply_base = out.len();
        execute_line(target, session, line, &mut out);
    }
    if !any {
        acknowledge(handshake(target.controller()), &mut out);
    }
    out
}

/// The reply sim-umac in lockstep timing sends for an exchange whose reply
/// is late or dropped (`SIM PENDING`, framed for the session): not a PMAC
/// reply; the gateway's lockstep link counts it as a missed cycle.
pub fn pending_reply(controller: &Controller) -> String {
    let mut out = String::new();
    let i3 = handshake(controller);
    Reply { out: &mut out, i3 }.line(pmac_protocol::text::SIM_PENDING);
    acknowledge(i3, &mut out);
    out
}

fn acknowledge(i3: u8, out: &mut String) {
    match i3 {
        0 => {}
        1 => out.push('\n'),
        _ => out.push('\u{6}'),
    }
}

/// Run one line, appending its reply (and its ACK or error) to `out`.
pub fn execute_line(target: &mut impl Target, session: &mut Session, line: &str, out: &mut String) {
    match execute_line_checked(target, session, line) {
        Ok(text) => out.push_str(&text),
        Err((text, e)) => {
            tracing::debug!(line, error = %e, "command refused");
            out.push_str(&text);
            out.push('\u{7}');
            // I6 = 1: BELL ERRnnn CR; I6 = 3: BELL CR ERRnnn CR; 0, 2: BELL.
            match error_mode(target.controller()) {
                1 => out.push_str(&format!("ERR{:03}\r", e.code)),
                3 => out.push_str(&format!("\rERR{:03}\r", e.code)),
                _ => {}
            }
        }
    }
}

/// Run one line: its reply text with its ACK, or the text before the error
/// and the error (for WRITEBUFFER, which reports errors in its status).
pub fn execute_line_checked(
    target: &mut impl Target,
    session: &mut Session,
    line: &str,
) -> Result<String, (String, PmacError)> {
    target.before_line();
    let controller = target.controller();
    if session.epoch != controller.epoch() {
        session.open_plc = None;
        session.open_prog = None;
        session.epoch = controller.epoch();
    }
    let mut out = String::new();
    let line = match session.open_prog {
        Some(n) => match store_program_line(target.controller(), session, n, line) {
            Some(rest) => rest,
            None => {
                acknowledge(handshake(target.controller()), &mut out);
                return Ok(out);
            }
        },
        None => line,
    };
    match run_line(target, session, line, &mut out) {
        Ok(LineEnd::Ack) => {
            acknowledge(handshake(target.controller()), &mut out);
            Ok(out)
        }
        Ok(LineEnd::NoAck) => Ok(out),
        Err(e) => Err((out, e)),
    }
}

fn run_line(
    target: &mut impl Target,
    session: &mut Session,
    line: &str,
    out: &mut String,
) -> Result<LineEnd, PmacError> {
    let toks = tokenize(line);
    let mut c = Cursor::new(&toks, line.len());
    while !c.at_end() {
        target.before_command(session.reply_base + out.len());
        if let Some(plc) = session.open_plc {
            if buffer_command(target.controller(), session, plc, &mut c)? {
                continue;
            }
        }
        let at = c.offset();
        let Some(tok) = c.next_tok() else { break };
        let mut reply = Reply {
            out: &mut *out,
            i3: handshake(target.controller()),
        };
        match tok {
            Tok::Hash => {
                let n = c.integer("a motor number after #")? as usize;
                if !(1..=MOTORS).contains(&n) {
                    return Err(PmacError::new(
                        ERR_DATA,
                        at,
                        format!("motor #{n} does not exist (1-{MOTORS})"),
                    ));
                }
                session.motor = n;
                if c.eat(&Tok::Arrow) {
                    axis_definition(target.controller(), session, &mut c, &mut reply)?;
                }
            }
            Tok::Other('&') => {
                let n = c.integer("a coordinate system number after &")? as usize;
                if !(1..=COORD_SYSTEMS).contains(&n) {
                    return Err(PmacError::new(
                        ERR_DATA,
                        at,
                        format!("coordinate system &{n} does not exist (1-{COORD_SYSTEMS})"),
                    ));
                }
                session.cs = n;
            }
            Tok::Question(1) => {
                let (w1, w2) = target.controller().motor_status(session.motor);
                reply.line(&format!("{w1:06X}{w2:06X}"));
            }
            Tok::Question(3) => {
                let (w1, w2) = target.controller().global_status();
                reply.line(&format!("{w1:06X}{w2:06X}"));
            }
            Tok::Reset => {
                target.controller().reset();
                session.open_plc = None;
                session.epoch = target.controller().epoch();
                return Ok(LineEnd::Ack);
            }
            Tok::Word(w) => {
                if VarKind::from_letter(w).is_some() && matches!(c.peek(), Some(Tok::Num { .. })) {
                    c.back();
                    variable_command(target.controller(), session.cs, &mut c, &mut reply)?;
                    continue;
                }
                match w.as_str() {
                    "VER" | "VERSION" => reply.line(&target.controller().identity.version),
                    "CID" => reply.line(&target.controller().identity.cid.to_string()),
                    "CPU" => reply.line(&target.controller().identity.cpu),
                    "TYPE" => reply.line(&target.controller().identity.card_type),
                    "DATE" => reply.line(&target.controller().identity.date),
                    "RHX" | "RHY" => {
                        // Read one word of memory, in hex (Software
                        // Reference `RH{address}`): reads, never writes.
                        c.expect(&Tok::Colon, "':'")?;
                        let addr = c.integer("an address")?;
                        let space = if w == "RHX" {
                            crate::memory::Space::X
                        } else {
                            crate::memory::Space::Y
                        };
                        let value = target.controller().core.mem.read(space, addr);
                        reply.line(&format!("{value:06X}"));
                    }
                    "SAVE" => {
                        target.controller().save();
                        out.push('\0');
                        return Ok(LineEnd::NoAck);
                    }
                    "OPEN" if c.peek() == Some(&Tok::Word("PROG".into())) => {
                        c.next_tok();
                        let n = program_number(&mut c)?;
                        session.open_prog = Some(n);
                        target.controller().programs.entry(n).or_default();
                        // The rest of the line goes into the buffer.
                        let rest = c.offset();
                        if let Some(stop) =
                            store_program_line(target.controller(), session, n, &line[rest..])
                        {
                            let ended = run_line(target, session, stop, out)?;
                            return Ok(ended);
                        }
                        return Ok(LineEnd::Ack);
                    }
                    "OPEN" => open_plc(target.controller(), session, &mut c, at)?,
                    "UNDEFINE" => {
                        let controller = target.controller();
                        if c.eat_word("ALL") {
                            for cs in &mut controller.axes {
                                *cs = [None; MOTORS];
                            }
                        } else {
                            controller.axes[session.cs - 1] = [None; MOTORS];
                        }
                    }
                    "CLOSE" => {}
                    "CLEAR" => {
                        return Err(PmacError::new(
                            ERR_NO_BUFFER,
                            at,
                            "CLEAR with no open buffer",
                        ))
                    }
                    "ENABLE" | "DISABLE" => {
                        let on = w == "ENABLE";
                        let list = plc_list(&mut c)?;
                        let controller = target.controller();
                        for n in list {
                            let plc = &mut controller.plcs[n];
                            if on && !plc.program.is_empty() && !plc.program.is_valid() {
                                return Err(PmacError::new(
                                    crate::error::ERR_BAD_PROGRAM,
                                    at,
                                    format!("PLC {n} failed to compile"),
                                ));
                            }
                            plc.enabled = on;
                        }
                    }
                    "LIST" if c.peek() == Some(&Tok::Word("PROG".into())) => {
                        c.next_tok();
                        let n = program_number(&mut c)?;
                        if let Some(lines) = target.controller().programs.get(&n) {
                            for text in lines {
                                reply.line(text);
                            }
                        }
                    }
                    "LIST" => {
                        let list = plc_list(&mut c)?;
                        for n in list {
                            for text in target.controller().plcs[n].program.listing() {
                                reply.line(&text);
                            }
                        }
                    }
                    "SIM" => {
                        if c.eat_word("STEP") {
                            c.back();
                            session.step_in_line = true;
                        } else {
                            session.sim_in_line = true;
                        }
                        target.sim_command(&mut c, &mut reply)?;
                    }
                    "IF" | "ELSE" | "ENDIF" | "ENDI" | "WHILE" | "ENDWHILE" | "ENDW" => {
                        return Err(PmacError::new(
                            ERR_NO_BUFFER,
                            at,
                            format!("{w} is a program statement and no buffer is open"),
                        ))
                    }
                    "P" | "V" | "F" | "K" | "J" | "O" => {
                        motor_command(target.controller(), session, w, &mut c, &mut reply, at)?
                    }
                    other => {
                        return Err(PmacError::new(
                            ERR_DATA,
                            at,
                            format!("unrecognised command {other}"),
                        ))
                    }
                }
            }
            Tok::Other(ch) if !ch.is_ascii() || ch.is_ascii_control() => {
                return Err(PmacError::new(
                    ERR_CHAR,
                    at,
                    format!("illegal character {ch:?}"),
                ))
            }
            other => {
                return Err(PmacError::new(
                    ERR_DATA,
                    at,
                    format!("unrecognised command starting with {other:?}"),
                ))
            }
        }
    }
    Ok(LineEnd::Ack)
}

/// In an open buffer: store program statements, handle CLOSE / CLEAR.
/// Returns false when the next command is an online command instead.
fn buffer_command(
    controller: &mut Controller,
    session: &mut Session,
    plc: usize,
    c: &mut Cursor<'_>,
) -> Result<bool, PmacError> {
    let at = c.offset();
    if c.eat_word("CLOSE") {
        session.open_plc = None;
        let program = &mut controller.plcs[plc];
        program.open_by = None;
        program.program.compile(at)?;
        return Ok(true);
    }
    if c.eat_word("CLEAR") {
        controller.plcs[plc].program.clear();
        return Ok(true);
    }
    // M-variable definitions are always online commands.
    if matches!(c.peek(), Some(Tok::Word(w)) if w == "M") && {
        let mut probe = c.clone();
        probe.next_tok();
        probe.next_tok();
        probe.peek() == Some(&Tok::Arrow)
    } {
        return Ok(false);
    }
    match Statement::parse(c)? {
        Some(statement) => {
            controller.plcs[plc].program.push(statement);
            Ok(true)
        }
        None => Ok(false),
    }
}

fn open_plc(
    controller: &mut Controller,
    session: &mut Session,
    c: &mut Cursor<'_>,
    at: usize,
) -> Result<(), PmacError> {
    if !c.eat_word("PLC") {
        return Err(PmacError::new(
            ERR_DATA,
            at,
            "only PLC buffers can be opened (OPEN PLC n)",
        ));
    }
    let n = c.integer("a PLC number")? as usize;
    if n >= PLC_COUNT {
        return Err(PmacError::new(
            ERR_NO_PROGRAM,
            at,
            format!("PLC {n} does not exist (0-{})", PLC_COUNT - 1),
        ));
    }
    if let Some(open) = session.open_plc {
        if open != n {
            controller.plcs[open].open_by = None;
            let _ = controller.plcs[open].program.compile(at);
        }
    }
    match controller.plcs[n].open_by {
        Some(other) if other != session.id => Err(PmacError::new(
            ERR_IN_USE,
            at,
            format!("PLC {n} is open on another connection"),
        )),
        _ => {
            controller.plcs[n].open_by = Some(session.id);
            session.open_plc = Some(n);
            Ok(())
        }
    }
}

/// `n`, `n,m,…` or `n..m` after ENABLE/DISABLE/LIST PLC.
fn plc_list(c: &mut Cursor<'_>) -> Result<Vec<usize>, PmacError> {
    if !c.eat_word("PLC") {
        return Err(c.error("expected PLC"));
    }
    let mut list = Vec::new();
    loop {
        let at = c.offset();
        let first = c.integer("a PLC number")? as usize;
        let last = if c.eat(&Tok::DotDot) {
            c.integer("the last PLC number")? as usize
        } else {
            first
        };
        if first > last || last >= PLC_COUNT {
            return Err(PmacError::new(
                ERR_DATA,
                at,
                format!("PLC {first}..{last} is not within 0-{}", PLC_COUNT - 1),
            ));
        }
        list.extend(first..=last);
        if !c.eat(&Tok::Comma) {
            return Ok(list);
        }
    }
}

/// A variable list: `P1`, `P1..3`, `M101,8,100`.
/// The variables one command names: `M105`, `M105..112`, `M105,8` or
/// `M105,8,100` (count and step).
#[derive(Debug, Clone, Copy)]
struct VarList {
    first: VarRef,
    count: u32,
    step: u32,
}

impl VarList {
    /// Each variable named, with Qn mapped to coordinate system `cs`'s
    /// register among the 8192.
    fn in_cs(self, cs: usize) -> impl Iterator<Item = VarRef> {
        (0..self.count).map(move |k| {
            let index = self.first.index + (k * self.step) as u16;
            match self.first.kind {
                VarKind::Q => VarRef {
                    kind: VarKind::Q,
                    index: q_register(cs, usize::from(index)) as u16,
                },
                kind => VarRef { kind, index },
            }
        })
    }
}

fn var_list(c: &mut Cursor<'_>) -> Result<VarList, PmacError> {
    let at = c.offset();
    let first = c.var_ref()?.ok_or_else(|| c.error("expected a variable"))?;
    let (count, step) = if c.eat(&Tok::DotDot) {
        let last = c.integer("the last variable number")?;
        if last < u32::from(first.index) {
            return Err(PmacError::new(ERR_DATA, at, "range ends before it starts"));
        }
        (last - u32::from(first.index) + 1, 1)
    } else if c.eat(&Tok::Comma) {
        let count = c.integer("a variable count")?;
        let step = if c.eat(&Tok::Comma) {
            c.integer("a variable step")?
        } else {
            1
        };
        (count, step)
    } else {
        (1, 1)
    };
    let last = u64::from(first.index) + u64::from(count.saturating_sub(1)) * u64::from(step);
    if count == 0 || count as usize > VAR_COUNT || last >= VAR_COUNT as u64 {
        return Err(PmacError::new(
            ERR_DATA,
            at,
            format!(
                "variable range of {count} from {first} leaves 0-{}",
                VAR_COUNT - 1
            ),
        ));
    }
    Ok(VarList { first, count, step })
}

fn variable_command(
    controller: &mut Controller,
    cs: usize,
    c: &mut Cursor<'_>,
    reply: &mut Reply<'_>,
) -> Result<(), PmacError> {
    let at = c.offset();
    let list = var_list(c)?;
    let kind = list.first.kind;
    let vars = list.in_cs(cs);
    if c.eat(&Tok::Eq) {
        let expr_at = c.offset();
        let expr = Expr::parse(c)?;
        let view = &mut controller.core;
        let value = expr.eval(&*view);
        for var in vars {
            if kind == VarKind::I && matches!(var.index, 3 | 4 | 6) && !(0.0..=3.0).contains(&value)
            {
                return Err(PmacError::new(
                    ERR_DATA,
                    expr_at,
                    format!("{var} must be 0-3, got {value}"),
                ));
            }
            view.set(var, value);
        }
        return Ok(());
    }
    if c.eat(&Tok::Arrow) {
        if kind != VarKind::M {
            return Err(PmacError::new(
                ERR_DATA,
                at,
                "only M-variables have definitions",
            ));
        }
        if c.eat(&Tok::Star) {
            for var in vars {
                controller.core.mdefs[usize::from(var.index)] = None;
            }
            return Ok(());
        }
        let is_def = matches!(c.peek(), Some(Tok::Word(_))) && c.peek2() == Some(&Tok::Colon);
        if !is_def {
            for var in vars {
                match controller.core.mdefs[usize::from(var.index)] {
                    Some(def) => reply.line(&def.to_string()),
                    None => reply.line("*"),
                }
            }
            return Ok(());
        }
        let def_at = c.offset();
        let def = definition(c)?;
        let def = MDef::parse_in(&def, controller.core.mem.dpram_layout())
            .map_err(|e| PmacError::new(ERR_DATA, def_at, e.to_string()))?;
        if let MDef::Bits {
            addr,
            offset,
            width,
            ..
        } = def
        {
            if controller.core.mem.dpram_word(addr).is_some() && offset + width > 16 {
                tracing::warn!(
                    definition = %def,
                    "DPRAM X/Y words are 16 bits wide: bits 16-23 read as 0; use DP: for 32-bit values"
                );
            }
        }
        for var in vars {
            controller.core.mdefs[usize::from(var.index)] = Some(def);
        }
        return Ok(());
    }
    for var in vars {
        let value = controller.core.get(var);
        match var.kind {
            VarKind::I if is_hex_ivar(usize::from(var.index)) => reply.hex(value),
            _ => reply.number(value),
        }
    }
    Ok(())
}

/// Rebuild the text of a definition from its tokens: `X:$078201,0,24,S`.
fn definition(c: &mut Cursor<'_>) -> Result<String, PmacError> {
    let Some(Tok::Word(kind)) = c.next_tok() else {
        return Err(c.error("expected a memory type"));
    };
    c.expect(&Tok::Colon, "':'")?;
    let addr = c.integer("an address")?;
    let mut text = format!("{kind}:${addr:X}");
    while c.peek() == Some(&Tok::Comma) {
        match c.peek2() {
            Some(Tok::Num { value, int: true }) => {
                text.push_str(&format!(",{}", *value as u64));
            }
            Some(Tok::Word(w)) if w.len() == 1 => {
                text.push(',');
                text.push_str(w);
            }
            _ => break,
        }
        c.next_tok();
        c.next_tok();
    }
    Ok(text)
}

/// `#n->` (query) or `#n->{scale}{axis}` in the addressed coordinate system.
fn axis_definition(
    controller: &mut Controller,
    session: &Session,
    c: &mut Cursor<'_>,
    reply: &mut Reply<'_>,
) -> Result<(), PmacError> {
    let at = c.offset();
    let n = session.motor;
    let mut probe = c.clone();
    let negative = probe.eat(&Tok::Minus);
    let scale = match probe.peek() {
        Some(Tok::Num { value, .. }) => {
            let v = *value;
            probe.next_tok();
            Some(if negative { -v } else { v })
        }
        _ if negative => return Err(c.error("expected a scale after -")),
        _ => None,
    };
    let axis = match probe.peek() {
        Some(Tok::Word(w)) if w.len() == 1 && "XYZUVWABCI".contains(w.as_str()) => w.chars().next(),
        _ => None,
    };
    let Some(axis) = axis else {
        if scale.is_some() {
            return Err(PmacError::new(ERR_DATA, at, "expected an axis letter"));
        }
        let def = controller.axes[session.cs - 1][n - 1];
        reply.line(&def.map_or_else(|| "0".to_string(), |d| d.to_string()));
        return Ok(());
    };
    probe.next_tok();
    *c = probe;
    if let Some(other) = controller.coord_system_of(n).filter(|&k| k != session.cs) {
        return Err(PmacError::new(
            ERR_DATA,
            at,
            format!("motor {n} is already defined in &{other}"),
        ));
    }
    controller.axes[session.cs - 1][n - 1] = Some(AxisDef {
        scale: scale.unwrap_or(1.0),
        axis,
    });
    Ok(())
}

/// The program number after `PROG`.
fn program_number(c: &mut Cursor<'_>) -> Result<u32, PmacError> {
    let at = c.offset();
    let n = c.integer("a program number")?;
    if !(1..=MAX_PROG).contains(&n) {
        return Err(PmacError::new(
            crate::error::ERR_NO_PROGRAM,
            at,
            format!("PROG {n} is not within 1-{MAX_PROG}"),
        ));
    }
    Ok(n)
}

/// Store `line` in open motion program `n` up to a `CLOSE` (or `CLEAR`
/// it); returns the text after `CLOSE` (to run online), `None` when the
/// buffer stays open. Motion programs are stored and listed, never run.
fn store_program_line<'l>(
    controller: &mut Controller,
    session: &mut Session,
    n: u32,
    line: &'l str,
) -> Option<&'l str> {
    let toks = tokenize(line);
    let mut start = 0;
    let mut close = None;
    for t in &toks {
        match &t.kind {
            Tok::Word(w) if w == "CLOSE" => {
                close = Some(t.offset);
                break;
            }
            Tok::Word(w) if w == "CLEAR" && t.offset <= start + 1 => {
                controller.programs.entry(n).or_default().clear();
                start = t.offset + w.len();
            }
            _ => {}
        }
    }
    let end = close.unwrap_or(line.len());
    let body = line[start.min(end)..end]
        .split(';')
        .next()
        .unwrap_or("")
        .trim();
    if !body.is_empty() {
        let text = body.split_whitespace().collect::<Vec<_>>().join(" ");
        controller
            .programs
            .entry(n)
            .or_default()
            .push(text.to_ascii_uppercase());
    }
    let close = close?;
    session.open_prog = None;
    Some(&line[close + "CLOSE".len()..])
}

fn motor_command(
    controller: &mut Controller,
    session: &mut Session,
    word: &str,
    c: &mut Cursor<'_>,
    reply: &mut Reply<'_>,
    at: usize,
) -> Result<(), PmacError> {
    let n = session.motor;
    let period_ms = controller.servo_period() * 1000.0;
    let setup = controller.motor_setup(n);
    if n > CHANNELS && matches!(word, "K" | "J" | "O") {
        // No servo channel behind motors 9-32: nothing to drive.
        if word == "J" && !c.eat(&Tok::Slash) {
            return Err(PmacError::new(ERR_DATA, at, "only J/ is implemented"));
        }
        if word == "O" {
            Expr::parse(c)?;
        }
        controller.kill_motor(n);
        return Ok(());
    }
    let motor = &mut controller.motors[n - 1];
    let mem = &mut controller.core.mem;
    match word {
        "P" => reply.number(motor.position as f64),
        "V" => reply.number((motor.velocity / period_ms * 1000.0).round() / 1000.0),
        "F" => reply.number(motor.following_error()),
        "K" => motor.kill(mem, n),
        "J" => {
            if !c.eat(&Tok::Slash) {
                return Err(PmacError::new(
                    ERR_DATA,
                    at,
                    "only J/ (close the loop) is implemented of the jog commands",
                ));
            }
            if setup.active {
                motor.close_loop(mem, n);
            }
        }
        "O" => {
            let pct = Expr::parse(c)?.eval(&controller.core);
            let motor = &mut controller.motors[n - 1];
            if setup.active {
                motor.open_loop(&mut controller.core.mem, n, pct, setup.output_limit);
            }
        }
        _ => {
            return Err(PmacError::new(
                ERR_DATA,
                at,
                format!("unrecognised motor command {word}"),
            ))
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> (Controller, Session) {
        let mut c = Controller::new();
        let mut s = Session::new(&mut c);
        let r = execute(&mut c, &mut s, "i6=1 i3=2");
        assert_eq!(r, "\u{6}");
        (c, s)
    }

    fn run(c: &mut Controller, s: &mut Session, text: &str) -> String {
        execute(c, s, text)
    }

    #[test]
    fn handshake_and_identity() {
        let mut c = Controller::new();
        let mut s = Session::new(&mut c);
        assert_eq!(run(&mut c, &mut s, "i6=1 i3=2 ver"), "1.947  \r\u{6}");
        assert_eq!(run(&mut c, &mut s, "VERSION CID"), "1.947  \r603382\r\u{6}");
        assert_eq!(run(&mut c, &mut s, "cpu type"), "DSP56321\rTURBO2\r\u{6}");
        assert_eq!(run(&mut c, &mut s, "I3 I6 I10"), "2\r1\r3713992\r\u{6}");
        assert_eq!(
            run(&mut c, &mut s, "I169,8,100"),
            "20480\r".repeat(8) + "\u{6}"
        );
        assert_eq!(run(&mut c, &mut s, "I102 I824"), "$78202\r$800000\r\u{6}");
        assert_eq!(run(&mut c, &mut s, ""), "\u{6}");
        assert_eq!(run(&mut c, &mut s, "\r\n"), "\u{6}");
    }

    #[test]
    fn handshake_modes() {
        let mut c = Controller::new();
        let mut s = Session::new(&mut c);
        // Power-on I3=1: LF DATA CR lines, LF acknowledges a line.
        assert_eq!(run(&mut c, &mut s, "P1 P2"), "\n0\r\n0\r\n");
        assert_eq!(run(&mut c, &mut s, "P9=1"), "\n");
        run(&mut c, &mut s, "I3=0");
        assert_eq!(run(&mut c, &mut s, "P1"), "0\r");
        run(&mut c, &mut s, "I3=3");
        assert_eq!(run(&mut c, &mut s, "P1 P2"), "\n0\r\n0\r\u{6}");
        run(&mut c, &mut s, "I3=2 I6=0");
        assert_eq!(run(&mut c, &mut s, "FOO"), "\u{7}");
        assert_eq!(run(&mut c, &mut s, "I3=7"), "\u{7}");
        run(&mut c, &mut s, "I6=3");
        assert_eq!(run(&mut c, &mut s, "P1 FOO"), "0\r\u{7}\rERR003\r");
        run(&mut c, &mut s, "I6=1");
        assert_eq!(run(&mut c, &mut s, "I4=4"), "\u{7}ERR003\r");
        assert_eq!(run(&mut c, &mut s, "I4=0 I4"), "0\r\u{6}");
    }

    #[test]
    fn reference_examples() {
        let (mut c, mut s) = setup();
        assert_eq!(run(&mut c, &mut s, "P1=25 P2=50 P3=75"), "\u{6}");
        assert_eq!(run(&mut c, &mut s, "P1..3"), "25\r50\r75\r\u{6}");
        assert_eq!(run(&mut c, &mut s, "P1,3"), "25\r50\r75\r\u{6}");
        assert_eq!(run(&mut c, &mut s, "P1,2,2"), "25\r75\r\u{6}");
        assert_eq!(run(&mut c, &mut s, "garbage"), "\u{7}ERR003\r");
        assert_eq!(run(&mut c, &mut s, "P1 P2 XYZ P3"), "25\r50\r\u{7}ERR003\r");
    }

    #[test]
    fn assignments_evaluate_expressions() {
        let (mut c, mut s) = setup();
        run(&mut c, &mut s, "P1=2 P2=P1*(3+4)-1 Q5=-P2/2 P10..12=P1+0.5");
        assert_eq!(
            run(&mut c, &mut s, "P2 Q5 P10..12"),
            "13\r-6.5\r2.5\r2.5\r2.5\r\u{6}"
        );
        assert_eq!(run(&mut c, &mut s, "P 1 = 3 P1"), "3\r\u{6}");
        assert_eq!(run(&mut c, &mut s, "P1=1/3 P1"), "0.333333333333\r\u{6}");
        assert_eq!(run(&mut c, &mut s, "P1="), "\u{7}ERR003\r");
        assert_eq!(run(&mut c, &mut s, "P8192=1"), "\u{7}ERR003\r");
        assert_eq!(run(&mut c, &mut s, "P8190..8195"), "\u{7}ERR003\r");
        assert_eq!(run(&mut c, &mut s, "P0,4000000000,0"), "\u{7}ERR003\r");
        let huge = "9".repeat(400);
        run(&mut c, &mut s, &format!("I169=0*{huge} #1O50"));
        assert_eq!(
            run(&mut c, &mut s, "I169"),
            "0\r\u{6}",
            "NaN is stored as 0"
        );
    }

    #[test]
    fn m_variables_through_definitions() {
        let (mut c, mut s) = setup();
        let r = run(
            &mut c,
            &mut s,
            "M101->X:$078201,0,24,S M102->Y:$078202,8,16,S M121->X:$078200,17 M1000->DP:$060450 M1001->F:$060451",
        );
        assert_eq!(r, "\u{6}");
        assert_eq!(
            run(&mut c, &mut s, "M101-> M102-> M121-> M1000-> M1001-> M5->"),
            "X:$078201,0,24,S\rY:$078202,8,16,S\rX:$078200,17,1\rDP:$060450\rF:$060451\r*\r\u{6}"
        );
        run(&mut c, &mut s, "M102=-1234 M1000=-99 M1001=0.25");
        assert_eq!(c.core.mem.dac(1), -1234);
        assert_eq!(
            run(&mut c, &mut s, "M102 M1000 M1001"),
            "-1234\r-99\r0.25\r\u{6}"
        );
        c.core.mem.set_encoder(1, -42);
        c.core
            .mem
            .set_flags(1, crate::memory::flag::PLUS_LIMIT, true);
        assert_eq!(run(&mut c, &mut s, "M101 M121"), "-42\r1\r\u{6}");
        run(&mut c, &mut s, "M121=0 M101=7");
        assert_eq!(
            run(&mut c, &mut s, "M101 M121"),
            "-42\r1\r\u{6}",
            "inputs are read-only"
        );
        run(&mut c, &mut s, "M102->*");
        assert_eq!(run(&mut c, &mut s, "M102"), "0\r\u{6}");
        assert_eq!(run(&mut c, &mut s, "M1->Z:$1000"), "\u{7}ERR003\r");
        assert_eq!(run(&mut c, &mut s, "M1->X:$078200,20,8"), "\u{7}ERR003\r");
        assert_eq!(run(&mut c, &mut s, "P1->X:$1000"), "\u{7}ERR003\r");
        // Eight channels' DACs in one ranged query.
        for n in 1..=8 {
            let text = format!(
                "M{n}02->Y:${:06X},8,16,S",
                crate::memory::channel_base(n) + 2
            );
            run(&mut c, &mut s, &text);
        }
        run(&mut c, &mut s, "M102..802=0 M502=77");
        assert_eq!(
            run(&mut c, &mut s, "M102,8,100"),
            "0\r0\r0\r0\r77\r0\r0\r0\r\u{6}"
        );
        assert_eq!(c.core.mem.dac(5), 77);
    }

    #[test]
    fn motor_commands() {
        let (mut c, mut s) = setup();
        assert_eq!(run(&mut c, &mut s, "#2?"), "842000000000\r\u{6}");
        run(&mut c, &mut s, "#2O50");
        assert_eq!(c.core.mem.dac(2), 10_240);
        assert!(c.core.mem.amp_enable(2));
        assert_eq!(run(&mut c, &mut s, "#2?"), "8C2000000000\r\u{6}");
        c.core.mem.set_encoder(2, 300);
        c.servo_cycle();
        assert_eq!(run(&mut c, &mut s, "#2P #2F"), "300\r0\r\u{6}");
        let v: f64 = run(&mut c, &mut s, "#2V")
            .trim_end_matches(['\r', '\u{6}'])
            .parse()
            .unwrap();
        assert!((v - 300.0 / 0.4427).abs() < 1.0, "{v}");
        run(&mut c, &mut s, "#2J/");
        assert_eq!(run(&mut c, &mut s, "#2?"), "882000000001\r\u{6}");
        run(&mut c, &mut s, "#2K");
        assert_eq!(c.core.mem.dac(2), 0);
        assert!(!c.core.mem.amp_enable(2));
        assert_eq!(
            run(&mut c, &mut s, "#9P #9K"),
            "0\r\u{6}",
            "motors 9-32 exist"
        );
        assert_eq!(run(&mut c, &mut s, "#33"), "\u{7}ERR003\r");
        assert_eq!(run(&mut c, &mut s, "#1J+"), "\u{7}ERR003\r");
        // Addressed motor carries over; several motors on one line.
        run(&mut c, &mut s, "#3 O10 #4O-10");
        assert_eq!(c.core.mem.dac(3), 2048);
        assert_eq!(c.core.mem.dac(4), -2048);
        assert_eq!(run(&mut c, &mut s, "???"), "000000000000\r\u{6}");
    }

    /// I3, I4 and I6 are global I-variables: a change on one port
    /// frames the replies of every other.
    #[test]
    fn i3_i4_i6_are_global() {
        let mut c = Controller::new();
        let mut a = Session::new(&mut c);
        let mut b = Session::new(&mut c);
        assert_eq!(run(&mut c, &mut b, "I3"), "\n1\r\n");
        run(&mut c, &mut a, "I3=2 I6=0 I4=2");
        assert_eq!(run(&mut c, &mut b, "I3 I4"), "2\r2\r\u{6}");
        assert_eq!(run(&mut c, &mut b, "XX"), "\u{7}");
    }

    #[test]
    fn save_and_reset() {
        let (mut c, mut s) = setup();
        run(&mut c, &mut s, "P7=7");
        assert_eq!(run(&mut c, &mut s, "SAVE"), "\0");
        run(&mut c, &mut s, "P7=8 #1O20");
        assert_eq!(
            run(&mut c, &mut s, "$$$"),
            "\u{6}",
            "I3 is an I-variable: SAVE kept I3=2"
        );
        assert_eq!(run(&mut c, &mut s, "P7"), "7\r\u{6}");
        assert_eq!(c.core.mem.dac(1), 0);
    }

    #[test]
    fn illegal_characters_are_err004() {
        let (mut c, mut s) = setup();
        assert_eq!(run(&mut c, &mut s, "P1 é"), "0\r\u{7}ERR004\r");
        assert_eq!(run(&mut c, &mut s, "\u{1}"), "\u{7}ERR004\r");
        assert_eq!(run(&mut c, &mut s, "@"), "\u{7}ERR003\r");
    }

    #[test]
    fn plc_download_and_run() {
        let (mut c, mut s) = setup();
        let download = "OPEN PLC 0 CLEAR\r\
            IF (P1 > 0)\r\
              P2 = P2 + 1\r\
            ELSE\r\
              P3 = P3 + 1\r\
            ENDIF\r\
            CLOSE\r";
        assert_eq!(run(&mut c, &mut s, download), "\u{6}".repeat(7));
        assert_eq!(
            run(&mut c, &mut s, "LIST PLC 0"),
            "IF (P1>0)\rP2=(P2+1)\rELSE\rP3=(P3+1)\rENDIF\r\u{6}"
        );
        run(&mut c, &mut s, "SIM STEP 3");
        assert_eq!(
            run(&mut c, &mut s, "P2 P3"),
            "0\r0\r\u{6}",
            "not enabled yet"
        );
        assert_eq!(
            run(
                &mut c,
                &mut s,
                "ENABLE PLC 0 SIM STEP 3 P1=1 SIM STEP 2 P2 P3 SIM CYCLES"
            ),
            "2\r3\r8\r\u{6}"
        );
        assert_eq!(run(&mut c, &mut s, "SIM STEP"), "\u{7}ERR003\r");
        assert_eq!(run(&mut c, &mut s, "SIM BOGUS"), "\u{7}ERR003\r");
        run(&mut c, &mut s, "DISABLE PLC 0");
        run(&mut c, &mut s, "SIM STEP 2");
        assert_eq!(run(&mut c, &mut s, "P2"), "2\r\u{6}");
    }

    #[test]
    fn plc_cmd_statements_run_online_commands() {
        let (mut c, mut s) = setup();
        run(&mut c, &mut s, "#3O20");
        assert!(c.core.mem.amp_enable(3));
        let download = "OPEN PLC 0 CLEAR IF (P1 = 1) CMD\"#3K\" CMD\"SIM STEP 1\" P1 = 2 ENDIF CLOSE ENABLE PLC 0";
        assert_eq!(run(&mut c, &mut s, download), "\u{6}");
        run(&mut c, &mut s, "SIM STEP 2");
        assert!(c.core.mem.amp_enable(3));
        run(&mut c, &mut s, "P1=1 SIM STEP 1");
        assert!(!c.core.mem.amp_enable(3), "killed by the PLC's CMD");
        assert_eq!(c.core.mem.dac(3), 0);
        assert_eq!(
            run(&mut c, &mut s, "P1 SIM CYCLES"),
            "2\r3\r\u{6}",
            "SIM from a PLC is refused"
        );
    }

    /// PLC `SEND` messages and the data lines of PLC `CMD` commands reach
    /// the host ahead of its next reply: `STX text CR` with I64 = 1.
    #[test]
    fn plc_send_and_cmd_output_come_as_stx_lines() {
        let (mut c, mut s) = setup();
        let download = "P7=5 OPEN PLC 0 CLEAR IF (P1 = 1) SEND\"HOMED\" CMD\"P7\" CMD\"#1K\" P1 = 0 ENDIF CLOSE ENABLE PLC 0";
        assert_eq!(run(&mut c, &mut s, download), "\u{6}");
        assert_eq!(run(&mut c, &mut s, "I64=1 P1=1 SIM STEP 1"), "\u{6}");
        assert_eq!(run(&mut c, &mut s, "P1"), "\u{2}HOMED\r\u{2}5\r0\r\u{6}");
        assert_eq!(run(&mut c, &mut s, "P1"), "0\r\u{6}", "sent once");
        run(&mut c, &mut s, "I64=0 P1=1 SIM STEP 1");
        assert_eq!(run(&mut c, &mut s, "P2"), "HOMED\r5\r0\r\u{6}");
        assert_eq!(
            run(&mut c, &mut s, "LIST PLC 0"),
            "IF (P1=1)\rSEND\"HOMED\"\rCMD\"P7\"\rCMD\"#1K\"\rP1=0\rENDIF\r\u{6}"
        );
    }

    #[test]
    fn background_plcs_need_i5_bit_1() {
        let (mut c, mut s) = setup();
        run(
            &mut c,
            &mut s,
            "OPEN PLC 1 CLEAR P5=P5+1 CLOSE ENABLE PLC 1",
        );
        run(&mut c, &mut s, "SIM STEP 4");
        assert_eq!(
            run(&mut c, &mut s, "P5"),
            "0\r\u{6}",
            "I5=1 runs PLC 0 only"
        );
        run(&mut c, &mut s, "I5=3 SIM STEP 4");
        assert_eq!(run(&mut c, &mut s, "P5"), "4\r\u{6}");
    }

    #[test]
    fn plc_errors() {
        let (mut c, mut s) = setup();
        assert_eq!(run(&mut c, &mut s, "ENDIF"), "\u{7}ERR005\r");
        assert_eq!(run(&mut c, &mut s, "CLEAR"), "\u{7}ERR005\r");
        assert_eq!(run(&mut c, &mut s, "OPEN PLC 40"), "\u{7}ERR015\r");
        assert_eq!(run(&mut c, &mut s, "OPEN PROG 0"), "\u{7}ERR015\r");
        assert_eq!(run(&mut c, &mut s, "OPEN MOTOR 1"), "\u{7}ERR003\r");
        assert_eq!(
            run(&mut c, &mut s, "OPEN PLC 2 CLEAR IF (P1=1) P2=1 CLOSE"),
            "\u{7}ERR009\r"
        );
        assert_eq!(run(&mut c, &mut s, "ENABLE PLC 2"), "\u{7}ERR016\r");
        assert_eq!(
            run(&mut c, &mut s, "OPEN PLC 2 CLEAR IF (P1 1)"),
            "\u{7}ERR003\r"
        );
        assert_eq!(run(&mut c, &mut s, "CLOSE"), "\u{6}");
        // A buffer open on one connection is in use for another.
        let mut other = Session::new(&mut c);
        run(&mut c, &mut other, "I3=2");
        run(&mut c, &mut s, "OPEN PLC 3");
        assert_eq!(run(&mut c, &mut other, "OPEN PLC 3"), "\u{7}ERR007\r");
        c.end_session(s.id);
        assert_eq!(run(&mut c, &mut other, "OPEN PLC 3 CLOSE"), "\u{6}");
    }

    #[test]
    fn online_commands_work_inside_an_open_buffer() {
        let (mut c, mut s) = setup();
        let r = run(
            &mut c,
            &mut s,
            "OPEN PLC 4 CLEAR M7->Y:$060450,0,16,S P9=1 VER CLOSE",
        );
        assert_eq!(r, "1.947  \r\u{6}");
        assert_eq!(run(&mut c, &mut s, "M7-> P9"), "Y:$060450,0,16,S\r0\r\u{6}");
        assert_eq!(run(&mut c, &mut s, "LIST PLC 4"), "P9=1\r\u{6}");
    }

    /// The host-heartbeat watchdog a host-side servo downloads: if the host's
    /// heartbeat counter in DPRAM stops changing for 50 servo cycles, zero all
    /// eight DACs and disable the amplifiers.
    #[test]
    fn heartbeat_watchdog_plc_zeroes_dacs_when_the_host_goes_silent() {
        let (mut c, mut s) = setup();
        let mut defs = String::from("M1000->DP:$060450 ");
        for n in 1..=8 {
            let base = crate::memory::channel_base(n);
            defs.push_str(&format!(
                "M{n}02->Y:${:06X},8,16,S M{n}14->X:${:06X},14 I{n}00=0 ",
                base + 2,
                base + 5
            ));
        }
        assert_eq!(run(&mut c, &mut s, &defs), "\u{6}");
        let plc = "OPEN PLC 0 CLEAR\r\
            IF (M1000 = P1001)\r\
              P1002 = P1002 + 1\r\
            ELSE\r\
              P1002 = 0\r\
              P1001 = M1000\r\
            ENDIF\r\
            IF (P1002 > 50)\r\
              M102=0 M202=0 M302=0 M402=0 M502=0 M602=0 M702=0 M802=0\r\
              M114=0 M214=0 M314=0 M414=0 M514=0 M614=0 M714=0 M814=0\r\
              P1002 = 51\r\
            ENDIF\r\
            CLOSE\r\
            ENABLE PLC 0\r";
        assert!(!run(&mut c, &mut s, plc).contains('\u{7}'));
        run(&mut c, &mut s, "M114=1 M814=1 M102=1000 M802=-2000");
        // The host keeps beating (every 40 cycles): the outputs stay.
        for beat in 1..=20u32 {
            c.core
                .mem
                .write_dpram_bytes(4 * 0x450, &beat.to_le_bytes())
                .unwrap();
            run(&mut c, &mut s, "SIM STEP 40");
        }
        assert_eq!(c.core.mem.dac(1), 1000);
        assert_eq!(c.core.mem.dac(8), -2000);
        assert!(c.core.mem.amp_enable(8));
        // The last beat was seen 39 cycles ago; silence for 50 cycles after
        // that is not yet a timeout, the 51st is.
        run(&mut c, &mut s, "SIM STEP 11");
        assert_eq!(run(&mut c, &mut s, "P1002 M102"), "50\r1000\r\u{6}");
        run(&mut c, &mut s, "SIM STEP 1");
        for n in 1..=8 {
            assert_eq!(c.core.mem.dac(n), 0, "DAC {n}");
            assert!(!c.core.mem.amp_enable(n), "amp {n}");
        }
        // A host writing again does not bring the outputs back by itself.
        c.core
            .mem
            .write_dpram_bytes(4 * 0x450, &99u32.to_le_bytes())
            .unwrap();
        run(&mut c, &mut s, "SIM STEP 5");
        assert_eq!(c.core.mem.dac(1), 0);
    }
}
