//! How the simulated Turbo PMAC prints numbers in replies: integers plainly,
//! fractions with up to 12 significant digits and no trailing zeros, address
//! I-variables as `$` hex.

use std::fmt::Write;

/// Print a value the way Turbo PMAC prints a variable.
pub fn number(v: f64) -> String {
    let mut text = String::new();
    push_number(&mut text, v);
    text
}

/// [`number`], appended to `out` (the reply is built without a string per
/// value).
pub fn push_number(out: &mut String, v: f64) {
    let start = out.len();
    if !v.is_finite() {
        out.push('0');
        return;
    }
    // Writing into a String cannot fail.
    if v == v.trunc() && v.abs() < 1e15 {
        let _ = write!(out, "{}", v as i64);
        return;
    }
    let magnitude = v.abs().log10().floor() as i32;
    let decimals = (11 - magnitude).clamp(0, 15) as usize;
    let _ = write!(out, "{v:.decimals$}");
    if out[start..].contains('.') {
        let kept = out[start..]
            .trim_end_matches('0')
            .trim_end_matches('.')
            .len();
        out.truncate(start + kept);
    }
    if &out[start..] == "-0" {
        out.truncate(start);
        out.push('0');
    }
}

/// Print a value as `$` hex (address I-variables with I9 = 2).
pub fn hex(v: f64) -> String {
    let mut text = String::new();
    push_hex(&mut text, v);
    text
}

/// [`hex`], appended to `out`.
pub fn push_hex(out: &mut String, v: f64) {
    let _ = write!(out, "${:X}", v as i64 as u64 & 0xFFFF_FFFF_FFFF);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integers_and_fractions() {
        assert_eq!(number(25.0), "25");
        assert_eq!(number(-3.0), "-3");
        assert_eq!(number(0.5), "0.5");
        assert_eq!(number(1.0 / 3.0), "0.333333333333");
        assert_eq!(number(-1234.5678), "-1234.5678");
        assert_eq!(number(f64::NAN), "0");
        assert_eq!(number(-1e-20), "0");
    }

    #[test]
    fn appending_keeps_what_the_line_already_holds() {
        let mut out = String::from("12\r");
        push_number(&mut out, -0.25);
        out.push('\r');
        push_number(&mut out, -1e-20);
        out.push('\r');
        push_number(&mut out, 2.50);
        push_hex(&mut out, f64::from(0x078202u32));
        assert_eq!(out, "12\r-0.25\r0\r2.5$78202");
    }

    #[test]
    fn hex_addresses() {
        assert_eq!(hex(f64::from(0x078202u32)), "$78202");
        assert_eq!(hex(f64::from(0x800000u32)), "$800000");
    }
}
