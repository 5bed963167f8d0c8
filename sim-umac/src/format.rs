//! How the simulated Turbo PMAC prints numbers in replies: integers plainly,
//! fractions with up to 12 significant digits and no trailing zeros, address
//! I-variables as `$` hex.

/// Print a value the way Turbo PMAC prints a variable.
pub fn number(v: f64) -> String {
    if !v.is_finite() {
        return "0".into();
    }
    if v == v.trunc() && v.abs() < 1e15 {
        return format!("{}", v as i64);
    }
    let magnitude = v.abs().log10().floor() as i32;
    let decimals = (11 - magnitude).clamp(0, 15) as usize;
    let text = format!("{v:.decimals$}");
    let text = if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    };
    if text == "-0" {
        "0".into()
    } else {
        text
    }
}

/// Print a value as `$` hex (address I-variables with I9 = 2).
pub fn hex(v: f64) -> String {
    format!("${:X}", v as i64 as u64 & 0xFFFF_FFFF_FFFF)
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
    fn hex_addresses() {
        assert_eq!(hex(f64::from(0x078202u32)), "$78202");
        assert_eq!(hex(f64::from(0x800000u32)), "$800000");
    }
}
