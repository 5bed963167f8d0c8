//! Fault injection: what is switched on (by the configuration or `SIM FAULT …`)
//! for the link — delay, drop, corrupt, error, close — and for the sensors
//! and drives — frozen encoder, tripped limit switch, amplifier fault.
//!
//! Link faults count down: each reply that is not itself the answer to a
//! line with a `SIM` command takes one of them.

use crate::config::FaultsConfig;
use crate::error::{PmacError, ERR_DATA};
use crate::expr::Cursor;
use hcm_model::AXES;

/// What to do to one reply.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkFault {
    /// Wait this long before sending (ms).
    pub delay_ms: u64,
    /// Do not send it.
    pub drop: bool,
    /// Flip the bits of one of its bytes.
    pub corrupt: bool,
    /// Send `BELL ERRnnn CR` instead (text replies only).
    pub error: Option<u8>,
}

/// Which limit switch a fault trips.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LimitSide {
    /// + limit.
    Plus,
    /// − limit.
    Minus,
}

/// Every fault switched on.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    /// Delay of every reply (ms).
    pub delay_ms: u64,
    /// Replies still to drop.
    pub drop: u32,
    /// Replies still to corrupt.
    pub corrupt: u32,
    /// Text replies still to answer with an error …
    pub error: u32,
    /// … with this number.
    pub error_code: u8,
    /// Bumped by `SIM FAULT CLOSE`: every other connection closes.
    pub close_epoch: u64,
    /// Frozen encoders (axis index 0–7).
    pub frozen_encoder: [bool; AXES],
    /// Tripped + limit switches.
    pub plus_limit: [bool; AXES],
    /// Tripped − limit switches.
    pub minus_limit: [bool; AXES],
    /// Amplifier faults.
    pub amp_fault: [bool; AXES],
}

fn mask(axes: &[usize]) -> [bool; AXES] {
    std::array::from_fn(|k| axes.contains(&(k + 1)))
}

impl Faults {
    /// The faults a configuration switches on at power-on.
    pub fn from_config(c: &FaultsConfig) -> Self {
        Self {
            delay_ms: c.delay_ms,
            drop: c.drop_replies,
            corrupt: c.corrupt_replies,
            error: c.error_replies,
            error_code: c.error_code,
            close_epoch: 0,
            frozen_encoder: mask(&c.frozen_encoders),
            plus_limit: mask(&c.plus_limit_tripped),
            minus_limit: mask(&c.minus_limit_tripped),
            amp_fault: mask(&c.amp_faults),
        }
    }

    /// Take the faults for the next reply; `text` says whether it is a text reply.
    pub fn take_link_fault(&mut self, text: bool) -> LinkFault {
        let mut f = LinkFault {
            delay_ms: self.delay_ms,
            ..LinkFault::default()
        };
        if self.drop > 0 {
            self.drop -= 1;
            f.drop = true;
        } else if text && self.error > 0 {
            self.error -= 1;
            f.error = Some(self.error_code);
        } else if self.corrupt > 0 {
            self.corrupt -= 1;
            f.corrupt = true;
        }
        f
    }

    /// Clear every fault (the close epoch stays).
    pub fn clear(&mut self) {
        *self = Faults {
            close_epoch: self.close_epoch,
            error_code: 3,
            ..Faults::default()
        };
    }

    /// Parse and apply `SIM FAULT …` (the cursor stands after `FAULT`):
    ///
    /// `DELAY ms` · `DROP [n]` · `CORRUPT [n]` · `ERR code [n]` · `CLOSE` ·
    /// `ENCODER axis [ON|OFF]` · `LIMIT axis PLUS|MINUS|OFF` ·
    /// `AMP axis [ON|OFF]` · `CLEAR`.
    pub fn command(&mut self, c: &mut Cursor<'_>) -> Result<(), PmacError> {
        let count = |c: &mut Cursor<'_>| -> Result<u32, PmacError> {
            if matches!(c.peek(), Some(crate::lex::Tok::Num { .. })) {
                c.integer("a count")
            } else {
                Ok(1)
            }
        };
        let axis = |c: &mut Cursor<'_>| -> Result<usize, PmacError> {
            let at = c.offset();
            let n = c.integer("an axis number")? as usize;
            if (1..=AXES).contains(&n) {
                Ok(n - 1)
            } else {
                Err(PmacError::new(
                    ERR_DATA,
                    at,
                    format!("axis {n} does not exist (1-{AXES})"),
                ))
            }
        };
        let on_off = |c: &mut Cursor<'_>| -> bool {
            if c.eat_word("OFF") {
                false
            } else {
                c.eat_word("ON");
                true
            }
        };
        if c.eat_word("DELAY") {
            self.delay_ms = u64::from(c.integer("a delay in ms")?);
        } else if c.eat_word("DROP") {
            self.drop = count(c)?;
        } else if c.eat_word("CORRUPT") {
            self.corrupt = count(c)?;
        } else if c.eat_word("ERR") {
            let at = c.offset();
            let code = c.integer("an error number")?;
            if !(1..=22).contains(&code) {
                return Err(PmacError::new(
                    ERR_DATA,
                    at,
                    format!("ERR{code:03} is not a Turbo PMAC error"),
                ));
            }
            self.error_code = code as u8;
            self.error = count(c)?;
        } else if c.eat_word("CLOSE") {
            self.close_epoch += 1;
        } else if c.eat_word("ENCODER") {
            let k = axis(c)?;
            self.frozen_encoder[k] = on_off(c);
        } else if c.eat_word("LIMIT") {
            let k = axis(c)?;
            if c.eat_word("PLUS") {
                self.plus_limit[k] = true;
            } else if c.eat_word("MINUS") {
                self.minus_limit[k] = true;
            } else if c.eat_word("OFF") {
                self.plus_limit[k] = false;
                self.minus_limit[k] = false;
            } else {
                return Err(c.error("expected PLUS, MINUS or OFF"));
            }
        } else if c.eat_word("AMP") {
            let k = axis(c)?;
            self.amp_fault[k] = on_off(c);
        } else if c.eat_word("CLEAR") {
            self.clear();
        } else {
            return Err(
                c.error("expected DELAY, DROP, CORRUPT, ERR, CLOSE, ENCODER, LIMIT, AMP or CLEAR")
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lex::tokenize;

    fn apply(f: &mut Faults, text: &str) -> Result<(), PmacError> {
        let toks = tokenize(text);
        let mut c = Cursor::new(&toks, text.len());
        f.command(&mut c)?;
        assert!(c.at_end(), "{text}: tokens left");
        Ok(())
    }

    #[test]
    fn link_faults_count_down() {
        let mut f = Faults::default();
        apply(&mut f, "DROP 2").unwrap();
        apply(&mut f, "DELAY 5").unwrap();
        assert!(f.take_link_fault(true).drop);
        assert!(f.take_link_fault(true).drop);
        let next = f.take_link_fault(true);
        assert!(!next.drop);
        assert_eq!(next.delay_ms, 5);
        apply(&mut f, "ERR 12").unwrap();
        assert_eq!(
            f.take_link_fault(false).error,
            None,
            "not for binary replies"
        );
        assert_eq!(f.take_link_fault(true).error, Some(12));
        assert_eq!(f.take_link_fault(true).error, None);
        apply(&mut f, "CORRUPT").unwrap();
        assert!(f.take_link_fault(false).corrupt);
        assert!(!f.take_link_fault(false).corrupt);
    }

    #[test]
    fn sensor_faults() {
        let mut f = Faults::default();
        apply(&mut f, "ENCODER 3").unwrap();
        apply(&mut f, "LIMIT 8 MINUS").unwrap();
        apply(&mut f, "AMP 1 ON").unwrap();
        assert!(f.frozen_encoder[2] && f.minus_limit[7] && f.amp_fault[0]);
        apply(&mut f, "ENCODER 3 OFF").unwrap();
        apply(&mut f, "LIMIT 8 OFF").unwrap();
        assert!(!f.frozen_encoder[2] && !f.minus_limit[7]);
        apply(&mut f, "CLOSE").unwrap();
        apply(&mut f, "CLEAR").unwrap();
        assert!(!f.amp_fault[0]);
        assert_eq!(f.close_epoch, 1);
    }

    #[test]
    fn bad_fault_commands() {
        let mut f = Faults::default();
        assert!(apply(&mut f, "ENCODER 9").is_err());
        assert!(apply(&mut f, "ERR 40").is_err());
        assert!(apply(&mut f, "LIMIT 1 SIDEWAYS").is_err());
        assert!(apply(&mut f, "MELT").is_err());
        assert!(apply(&mut f, "DELAY").is_err());
    }

    #[test]
    fn configured_faults() {
        let c = FaultsConfig {
            amp_faults: vec![2],
            plus_limit_tripped: vec![7],
            drop_replies: 1,
            ..FaultsConfig::default()
        };
        let f = Faults::from_config(&c);
        assert!(f.amp_fault[1] && f.plus_limit[6]);
        assert_eq!(f.drop, 1);
    }
}
