//! The Turbo PMAC error a command produces (`BELL ERRnnn CR` on the wire),
//! with the byte offset in the command line and the reason, for the log.

use thiserror::Error;

/// ERR001: command not allowed during program execution.
pub const ERR_RUNNING: u8 = 1;
/// ERR003: data error or unrecognized command.
pub const ERR_DATA: u8 = 3;
/// ERR004: illegal character.
pub const ERR_CHAR: u8 = 4;
/// ERR005: command not allowed unless a buffer is open.
pub const ERR_NO_BUFFER: u8 = 5;
/// ERR007: buffer already in use.
pub const ERR_IN_USE: u8 = 7;
/// ERR009: program structural error.
pub const ERR_STRUCTURE: u8 = 9;
/// ERR015: not pointing to a valid program buffer.
pub const ERR_NO_PROGRAM: u8 = 15;
/// ERR016: running an improperly structured program.
pub const ERR_BAD_PROGRAM: u8 = 16;

/// A command refused with `ERRnnn`.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("ERR{code:03} at byte {offset}: {reason}")]
pub struct PmacError {
    /// The Turbo PMAC error number (1–22).
    pub code: u8,
    /// Byte offset in the command line where the problem starts.
    pub offset: usize,
    /// What was wrong, for the log (never sent to the client).
    pub reason: String,
}

impl PmacError {
    /// A new error.
    pub fn new(code: u8, offset: usize, reason: impl Into<String>) -> Self {
        Self {
            code,
            offset,
            reason: reason.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_names_code_offset_and_reason() {
        let e = PmacError::new(ERR_DATA, 4, "unknown command XYZ");
        assert_eq!(e.to_string(), "ERR003 at byte 4: unknown command XYZ");
    }
}
