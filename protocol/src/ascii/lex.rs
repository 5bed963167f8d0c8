//! Tokens of the Turbo PMAC command and PLC language. Case-insensitive,
//! whitespace between tokens ignored, `;` starts a comment to the end of the line.

use compact_str::CompactString;

use super::values::{parse_number, Number};

/// One token with its byte offset in the line.
#[derive(Debug, Clone, PartialEq)]
pub struct Token {
    /// What it is.
    pub kind: Tok,
    /// Byte offset of its first character in the line.
    pub offset: usize,
}

/// Token kinds.
#[derive(Debug, Clone, PartialEq)]
pub enum Tok {
    /// A number: decimal, with optional fraction, or `$` hex. `int` is true
    /// when written without a fraction.
    Num {
        /// Its value.
        value: f64,
        /// Written as an integer.
        int: bool,
    },
    /// A run of letters, upper-cased (inline up to 24 bytes: a cyclic line's
    /// 45 `M`s and `P`s allocate nothing).
    Word(CompactString),
    /// `#`
    Hash,
    /// `=`
    Eq,
    /// `!=`
    Ne,
    /// `<`
    Lt,
    /// `>`
    Gt,
    /// `<=` or `!>`
    Le,
    /// `>=` or `!<`
    Ge,
    /// `+`
    Plus,
    /// `-`
    Minus,
    /// `*`
    Star,
    /// `/`
    Slash,
    /// `%`
    Percent,
    /// `(`
    LParen,
    /// `)`
    RParen,
    /// `,`
    Comma,
    /// `..`
    DotDot,
    /// `->`
    Arrow,
    /// `:`
    Colon,
    /// A run of `?` (1, 2 or 3 of them).
    Question(usize),
    /// `$$$`
    Reset,
    /// A double-quoted string (`CMD"#1K"`), without its quotes.
    Str(String),
    /// Any other character (the lexer never fails; the parser refuses it).
    Other(char),
}

/// The value of a decimal literal (`digits` with an optional fraction, as
/// the lexer found it). An integer is accumulated exactly by the reply
/// parser's [`parse_number`] and rounded once to `f64`, which is what
/// parsing it as `f64` gives (both round the same exact integer correctly)
/// at a fraction of the cost: a cyclic line is mostly such integers.
/// Fractions, and integers beyond `i64`, are parsed as `f64`.
fn number_value(digits: &str, int: bool) -> f64 {
    if int {
        if let Ok(Number::Int(exact)) = parse_number(digits.as_bytes()) {
            return exact as f64;
        }
    }
    digits.parse().unwrap_or(0.0)
}

/// Split `line` into tokens.
pub fn tokenize(line: &str) -> Vec<Token> {
    let bytes = line.as_bytes();
    // A cyclic line is about one token per three bytes (`M102=0 `: four
    // tokens in seven): one allocation instead of growing seven times.
    let mut out = Vec::with_capacity(line.len() / 3 + 1);
    let mut i = 0;
    let peek = |j: usize| bytes.get(j).copied().unwrap_or(0);
    while i < bytes.len() {
        let c = bytes[i];
        let start = i;
        if c.is_ascii_whitespace() {
            i += 1;
            continue;
        }
        if c == b';' {
            break;
        }
        let kind = if c.is_ascii_alphabetic() {
            while i < bytes.len() && bytes[i].is_ascii_alphabetic() {
                i += 1;
            }
            let mut word = CompactString::from(&line[start..i]);
            word.make_ascii_uppercase();
            Tok::Word(word)
        } else if c.is_ascii_digit() || (c == b'.' && peek(i + 1).is_ascii_digit()) {
            while i < bytes.len() && bytes[i].is_ascii_digit() {
                i += 1;
            }
            let mut int = true;
            if peek(i) == b'.' && peek(i + 1) != b'.' {
                int = false;
                i += 1;
                while i < bytes.len() && bytes[i].is_ascii_digit() {
                    i += 1;
                }
            }
            let value = number_value(&line[start..i], int);
            Tok::Num { value, int }
        } else if c == b'$' {
            if peek(i + 1) == b'$' && peek(i + 2) == b'$' {
                i += 3;
                Tok::Reset
            } else {
                i += 1;
                let digits = i;
                while i < bytes.len() && bytes[i].is_ascii_hexdigit() {
                    i += 1;
                }
                match u64::from_str_radix(&line[digits..i], 16) {
                    Ok(v) if i > digits => Tok::Num {
                        value: v as f64,
                        int: true,
                    },
                    _ => Tok::Other('$'),
                }
            }
        } else if c == b'"' {
            match line[i + 1..].find('"') {
                Some(len) => {
                    i += len + 2;
                    Tok::Str(line[start + 1..i - 1].to_string())
                }
                None => {
                    i += 1;
                    Tok::Other('"')
                }
            }
        } else if c == b'?' {
            while i < bytes.len() && bytes[i] == b'?' {
                i += 1;
            }
            Tok::Question(i - start)
        } else if !c.is_ascii() {
            // Report the whole (possibly multi-byte) character.
            let ch = line[start..].chars().next().unwrap_or('\u{FFFD}');
            i += ch.len_utf8();
            Tok::Other(ch)
        } else {
            let two = [c, peek(i + 1)];
            let (kind, len) = match &two {
                b"!=" => (Tok::Ne, 2),
                b"<=" | b"!>" => (Tok::Le, 2),
                b">=" | b"!<" => (Tok::Ge, 2),
                b".." => (Tok::DotDot, 2),
                b"->" => (Tok::Arrow, 2),
                _ => (
                    match c {
                        b'#' => Tok::Hash,
                        b'=' => Tok::Eq,
                        b'<' => Tok::Lt,
                        b'>' => Tok::Gt,
                        b'+' => Tok::Plus,
                        b'-' => Tok::Minus,
                        b'*' => Tok::Star,
                        b'/' => Tok::Slash,
                        b'%' => Tok::Percent,
                        b'(' => Tok::LParen,
                        b')' => Tok::RParen,
                        b',' => Tok::Comma,
                        b':' => Tok::Colon,
                        other => Tok::Other(char::from(other)),
                    },
                    1,
                ),
            };
            i += len;
            kind
        };
        out.push(Token {
            kind,
            offset: start,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_literals_have_the_value_parsing_gives() {
        for text in [
            "0",
            "7",
            "007",
            "1407514",
            "8388607",
            "9007199254740993",
            "123456789012345678",
            "1234567890123456789",
            "99999999999999999999999",
        ] {
            let parsed: f64 = text.parse().unwrap();
            assert_eq!(
                number_value(text, true).to_bits(),
                parsed.to_bits(),
                "{text}"
            );
        }
        assert_eq!(number_value("2.5", false), 2.5);
    }

    fn kinds(line: &str) -> Vec<Tok> {
        tokenize(line).into_iter().map(|t| t.kind).collect()
    }

    fn int(v: f64) -> Tok {
        Tok::Num {
            value: v,
            int: true,
        }
    }

    #[test]
    fn handshake_line() {
        assert_eq!(
            kinds("i6=1 i3=2 ver"),
            vec![
                Tok::Word("I".into()),
                int(6.0),
                Tok::Eq,
                int(1.0),
                Tok::Word("I".into()),
                int(3.0),
                Tok::Eq,
                int(2.0),
                Tok::Word("VER".into()),
            ]
        );
    }

    #[test]
    fn ranges_definitions_and_motor_commands() {
        assert_eq!(
            kinds("P1..3"),
            vec![Tok::Word("P".into()), int(1.0), Tok::DotDot, int(3.0)]
        );
        assert_eq!(
            kinds("M101->X:$078201,0,24,S"),
            vec![
                Tok::Word("M".into()),
                int(101.0),
                Tok::Arrow,
                Tok::Word("X".into()),
                Tok::Colon,
                int(f64::from(0x078201)),
                Tok::Comma,
                int(0.0),
                Tok::Comma,
                int(24.0),
                Tok::Comma,
                Tok::Word("S".into()),
            ]
        );
        assert_eq!(
            kinds("#1j/#2O-12.5"),
            vec![
                Tok::Hash,
                int(1.0),
                Tok::Word("J".into()),
                Tok::Slash,
                Tok::Hash,
                int(2.0),
                Tok::Word("O".into()),
                Tok::Minus,
                Tok::Num {
                    value: 12.5,
                    int: false
                },
            ]
        );
        assert_eq!(
            kinds("??? #1? $$$"),
            vec![
                Tok::Question(3),
                Tok::Hash,
                int(1.0),
                Tok::Question(1),
                Tok::Reset
            ]
        );
    }

    #[test]
    fn comparisons_comments_and_odd_characters() {
        assert_eq!(
            kinds("!= <= !> >= !< < > = ; ignored"),
            vec![
                Tok::Ne,
                Tok::Le,
                Tok::Le,
                Tok::Ge,
                Tok::Ge,
                Tok::Lt,
                Tok::Gt,
                Tok::Eq
            ]
        );
        assert_eq!(kinds("@ é"), vec![Tok::Other('@'), Tok::Other('é')]);
        assert_eq!(kinds("$"), vec![Tok::Other('$')]);
        assert_eq!(
            kinds("CMD\"#1K ; x\" P1 \"open"),
            vec![
                Tok::Word("CMD".into()),
                Tok::Str("#1K ; x".into()),
                Tok::Word("P".into()),
                int(1.0),
                Tok::Other('"'),
                Tok::Word("OPEN".into()),
            ]
        );
        assert_eq!(
            kinds(".5 2."),
            vec![
                Tok::Num {
                    value: 0.5,
                    int: false
                },
                Tok::Num {
                    value: 2.0,
                    int: false
                }
            ]
        );
        let toks = tokenize("  P10 = 3");
        assert_eq!(toks[0].offset, 2);
        assert_eq!(toks[3].offset, 8);
    }
}
