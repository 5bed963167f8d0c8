//! Numeric reply values: decimal, `$` hexadecimal, negative and floating
//! point, parsed without allocating; and matching a batched reply's lines
//! to its queries by position.

use thiserror::Error;

use crate::text::TextReply;

/// A number as the controller prints it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Number {
    /// An integer (decimal or `$` hex).
    Int(i64),
    /// A value with a fraction or exponent.
    Float(f64),
}

impl Number {
    /// The value as a float.
    pub fn as_f64(self) -> f64 {
        match self {
            Self::Int(v) => v as f64,
            Self::Float(v) => v,
        }
    }

    /// The value as an integer, if it is one.
    pub fn as_i64(self) -> Option<i64> {
        match self {
            Self::Int(v) => Some(v),
            Self::Float(_) => None,
        }
    }
}

/// A reply value is not a number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum NumberError {
    /// Nothing but spaces.
    #[error("empty value")]
    Empty,
    /// A byte that cannot be part of a number.
    #[error("byte {offset} (0x{byte:02X}) is not part of a number")]
    Invalid {
        /// Offset in the value.
        offset: usize,
        /// The byte.
        byte: u8,
    },
    /// Does not fit in an `i64`.
    #[error("integer out of range")]
    OutOfRange,
}

/// Parse one value: `1234`, `-5`, `+7`, `$1F`, `-$1F`, `1.947`, `-0.5`,
/// `1e-3`; surrounding spaces are ignored.
pub fn parse_number(text: &[u8]) -> Result<Number, NumberError> {
    let lead = text.iter().take_while(|b| b.is_ascii_whitespace()).count();
    let trimmed = text[lead..].trim_ascii_end();
    if trimmed.is_empty() {
        return Err(NumberError::Empty);
    }
    let invalid = |at: usize| NumberError::Invalid {
        offset: lead + at,
        byte: trimmed[at],
    };
    let (negative, signed) = match trimmed[0] {
        b'-' => (true, 1),
        b'+' => (false, 1),
        _ => (false, 0),
    };
    let digits = &trimmed[signed..];
    if digits.is_empty() {
        return Err(NumberError::Empty);
    }
    if digits[0] == b'$' {
        if digits.len() == 1 {
            return Err(NumberError::Empty);
        }
        let mut value: i64 = 0;
        for (i, &b) in digits[1..].iter().enumerate() {
            let digit = (b as char)
                .to_digit(16)
                .ok_or_else(|| invalid(signed + 1 + i))?;
            value = value
                .checked_mul(16)
                .and_then(|v| v.checked_add(digit.into()))
                .ok_or(NumberError::OutOfRange)?;
        }
        return Ok(Number::Int(if negative { -value } else { value }));
    }
    if digits.iter().all(u8::is_ascii_digit) {
        // Accumulate towards the sign so that i64::MIN parses too.
        let mut value: i64 = 0;
        for &b in digits {
            let digit = i64::from(b - b'0');
            value = value
                .checked_mul(10)
                .and_then(|v| {
                    if negative {
                        v.checked_sub(digit)
                    } else {
                        v.checked_add(digit)
                    }
                })
                .ok_or(NumberError::OutOfRange)?;
        }
        return Ok(Number::Int(value));
    }
    if let Some(bad) = trimmed
        .iter()
        .enumerate()
        .skip(signed)
        .find(|(_, b)| !(b.is_ascii_digit() || matches!(b, b'.' | b'e' | b'E' | b'-' | b'+')))
    {
        return Err(invalid(bad.0));
    }
    // Only ASCII digits, signs, '.', 'e' remain: valid UTF-8.
    let as_str = std::str::from_utf8(trimmed).map_err(|_| invalid(0))?;
    as_str.parse::<f64>().map(Number::Float).map_err(|_| {
        let at = trimmed
            .iter()
            .skip(signed)
            .position(|b| !b.is_ascii_digit())
            .map_or(0, |p| p + signed);
        invalid(at)
    })
}

/// A batched reply does not match its queries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ValuesError {
    /// The controller reported an error instead.
    #[error("controller error: {0}")]
    Controller(crate::error_code::PmacError),
    /// The controller was busy.
    #[error("controller busy (NUL reply)")]
    Busy,
    /// Not one reply line per query.
    #[error("expected {expected} reply lines, got {found}")]
    Count {
        /// Queries sent.
        expected: usize,
        /// Lines received.
        found: usize,
    },
    /// A line is not a number.
    #[error("reply line {line}: {error}")]
    Number {
        /// Index of the line.
        line: usize,
        /// Why.
        error: NumberError,
    },
}

/// Parse exactly `out.len()` numeric reply lines into `out`, in order
/// (the replies of a batched line match its queries by position).
pub fn parse_values(reply: &TextReply<'_>, out: &mut [Number]) -> Result<(), ValuesError> {
    match reply.status() {
        crate::text::TextStatus::Ok => {}
        crate::text::TextStatus::Error(e) => return Err(ValuesError::Controller(e)),
        crate::text::TextStatus::Busy => return Err(ValuesError::Busy),
    }
    let mut found = 0;
    for (index, line) in reply.lines().enumerate() {
        found += 1;
        if let Some(slot) = out.get_mut(index) {
            *slot =
                parse_number(line).map_err(|error| ValuesError::Number { line: index, error })?;
        }
    }
    if found != out.len() {
        return Err(ValuesError::Count {
            expected: out.len(),
            found,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_forms_the_controller_prints() {
        assert_eq!(parse_number(b"1234"), Ok(Number::Int(1234)));
        assert_eq!(parse_number(b"-5"), Ok(Number::Int(-5)));
        assert_eq!(parse_number(b"$1F"), Ok(Number::Int(31)));
        assert_eq!(parse_number(b"-$ff"), Ok(Number::Int(-255)));
        assert_eq!(parse_number(b"1.947  "), Ok(Number::Float(1.947)));
        assert_eq!(parse_number(b" -0.5"), Ok(Number::Float(-0.5)));
        assert_eq!(parse_number(b"1e-3"), Ok(Number::Float(0.001)));
        assert_eq!(parse_number(b"  "), Err(NumberError::Empty));
        assert_eq!(
            parse_number(b"12x"),
            Err(NumberError::Invalid {
                offset: 2,
                byte: b'x'
            })
        );
        assert_eq!(
            parse_number(b"$1G"),
            Err(NumberError::Invalid {
                offset: 2,
                byte: b'G'
            })
        );
        assert_eq!(
            parse_number(b"99999999999999999999"),
            Err(NumberError::OutOfRange)
        );
        assert!(matches!(
            parse_number(b"1.2.3"),
            Err(NumberError::Invalid { .. })
        ));
    }

    #[test]
    fn matches_reply_lines_by_position() {
        let reply = TextReply::parse(b"25\r$32\r-7.5\r\x06").unwrap();
        let mut out = [Number::Int(0); 3];
        parse_values(&reply, &mut out).unwrap();
        assert_eq!(out, [Number::Int(25), Number::Int(50), Number::Float(-7.5)]);
        let mut two = [Number::Int(0); 2];
        assert_eq!(
            parse_values(&reply, &mut two),
            Err(ValuesError::Count {
                expected: 2,
                found: 3
            })
        );
        let error = TextReply::parse(b"\x07ERR003\r").unwrap();
        assert!(matches!(
            parse_values(&error, &mut two),
            Err(ValuesError::Controller(_))
        ));
    }
}
