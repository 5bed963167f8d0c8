//! The `#n?` motor status reply: two 24-bit words printed as 12 hex digits
//! (optionally with a space between the words), decoded into typed bits.

use thiserror::Error;

/// A `#n?` reply is not two 6-hex-digit words.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error("motor status: expected 12 hex digits (two 6-digit words), byte {offset} is 0x{byte:02X}")]
pub struct StatusError {
    /// Offset of the offending byte (the length if too short).
    pub offset: usize,
    /// The byte (0 if the reply is too short).
    pub byte: u8,
}

/// The two motor status words of `#n?`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MotorStatus {
    /// The first word (X register).
    pub word1: u32,
    /// The second word (Y register).
    pub word2: u32,
}

macro_rules! status_bits {
    ($($(#[$doc:meta])* $name:ident: $word:ident bit $bit:literal;)*) => {
        impl MotorStatus {
            $($(#[$doc])* pub fn $name(&self) -> bool {
                self.$word & (1 << $bit) != 0
            })*
        }
    };
}

status_bits! {
    /// Word 1 bit 23: the motor is activated.
    activated: word1 bit 23;
    /// Word 1 bit 22: the negative limit is set.
    negative_limit: word1 bit 22;
    /// Word 1 bit 21: the positive limit is set.
    positive_limit: word1 bit 21;
    /// Word 1 bit 19: the amplifier is enabled.
    amplifier_enabled: word1 bit 19;
    /// Word 1 bit 18: the motor is open loop.
    open_loop: word1 bit 18;
    /// Word 1 bit 13: desired velocity is zero.
    desired_velocity_zero: word1 bit 13;
    /// Word 1 bit 10: a homing search is in progress.
    homing: word1 bit 10;
    /// Word 2 bit 0: in position.
    in_position: word2 bit 0;
    /// Word 2 bit 2: fatal following error.
    fatal_following_error: word2 bit 2;
    /// Word 2 bit 3: amplifier fault.
    amplifier_fault: word2 bit 3;
    /// Word 2 bit 10: home search complete.
    home_complete: word2 bit 10;
    /// Word 2 bit 11: stopped on a limit.
    stopped_on_limit: word2 bit 11;
    /// Word 2 bit 15: assigned to a coordinate system.
    assigned_to_cs: word2 bit 15;
}

impl MotorStatus {
    /// Parse a `#n?` reply line: `812000050401` or `812000 050401`.
    pub fn parse(line: &[u8]) -> Result<Self, StatusError> {
        let line = line.trim_ascii();
        let mut words = [0u32; 2];
        let mut digits = 0;
        for (offset, &byte) in line.iter().enumerate() {
            if byte == b' ' && digits == 6 {
                continue;
            }
            let digit = (byte as char)
                .to_digit(16)
                .filter(|_| digits < 12)
                .ok_or(StatusError { offset, byte })?;
            words[digits / 6] = words[digits / 6] << 4 | digit;
            digits += 1;
        }
        if digits != 12 {
            return Err(StatusError {
                offset: line.len(),
                byte: 0,
            });
        }
        Ok(Self {
            word1: words[0],
            word2: words[1],
        })
    }

    /// The reply as the controller prints it (for servers): 12 hex digits.
    pub fn to_hex(&self) -> [u8; 12] {
        let mut out = [0u8; 12];
        for (i, slot) in out.iter_mut().enumerate() {
            let word = if i < 6 { self.word1 } else { self.word2 };
            let nibble = (word >> (4 * (5 - i % 6))) & 0xF;
            *slot = b"0123456789ABCDEF"[nibble as usize];
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_the_bits_of_the_reference() {
        // Activated, amp enabled, desired velocity zero; in position, assigned.
        let status = MotorStatus::parse(b"882000008001").unwrap();
        assert_eq!((status.word1, status.word2), (0x882000, 0x008001));
        assert!(status.activated() && status.amplifier_enabled() && status.desired_velocity_zero());
        assert!(!status.negative_limit() && !status.positive_limit() && !status.open_loop());
        assert!(status.in_position() && status.assigned_to_cs());
        assert!(!status.amplifier_fault() && !status.fatal_following_error());
        let limits = MotorStatus::parse(b"E00000 000808").unwrap();
        assert!(limits.negative_limit() && limits.positive_limit());
        assert!(limits.amplifier_fault() && limits.stopped_on_limit() && !limits.home_complete());
        assert_eq!(&limits.to_hex(), b"E00000000808");
        assert_eq!(MotorStatus::parse(&status.to_hex()), Ok(status));
    }

    #[test]
    fn rejects_what_is_not_two_words() {
        assert_eq!(
            MotorStatus::parse(b"88200000800"),
            Err(StatusError {
                offset: 11,
                byte: 0
            })
        );
        assert_eq!(
            MotorStatus::parse(b"8820000080011"),
            Err(StatusError {
                offset: 12,
                byte: b'1'
            })
        );
        assert_eq!(
            MotorStatus::parse(b"88200G008001"),
            Err(StatusError {
                offset: 5,
                byte: b'G'
            })
        );
    }
}
