//! Entry points for fuzzing the command interpreter and the PLC compiler
//! (cargo-fuzz targets and the property tests call them): arbitrary bytes
//! must never panic, allocate without bound or hang.

use crate::command::{execute, Session};
use crate::pmac::Controller;

/// Run `data` as one GETRESPONSE payload on a fresh controller, then a few
/// servo cycles with every PLC enabled (target `command_line`).
pub fn command_bytes(data: &[u8]) {
    let mut c = Controller::new();
    let mut s = Session::new(&mut c);
    let _ = execute(&mut c, &mut s, &String::from_utf8_lossy(data));
    let _ = execute(&mut c, &mut s, "CLOSE I5=3 ENABLE PLC 0..31");
    for _ in 0..3 {
        c.servo_cycle();
    }
}

/// Download `data` as the body of PLC 3 (`OPEN PLC 3 CLEAR … CLOSE`), enable
/// it and scan it a few times (target `plc_program`).
pub fn plc_bytes(data: &[u8]) {
    let mut c = Controller::new();
    let mut s = Session::new(&mut c);
    let text = String::from_utf8_lossy(data);
    let program = format!("OPEN PLC 3 CLEAR\r{text}\rCLOSE\rI5=3 ENABLE PLC 3");
    let _ = execute(&mut c, &mut s, &program);
    for _ in 0..5 {
        c.servo_cycle();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Tokens the grammar knows, so random lines reach deep into the parser.
    const WORDS: &[&str] = &[
        "P1",
        "M102",
        "I169",
        "Q5",
        "=",
        "->",
        "X:$078201,0,24,S",
        "DP:$060450",
        "F:$60451",
        "#3",
        "?",
        "???",
        "O",
        "J/",
        "K",
        "P",
        "V",
        "F",
        "IF",
        "(",
        ")",
        "ELSE",
        "ENDIF",
        "AND",
        "OR",
        "<",
        ">=",
        "!=",
        "+",
        "-",
        "*",
        "/",
        "%",
        "ABS",
        "OPEN PLC 1",
        "CLEAR",
        "CLOSE",
        "ENABLE PLC",
        "DISABLE PLC",
        "LIST PLC",
        "SIM STEP",
        "SIM",
        "..",
        ",",
        "$$$",
        "SAVE",
        "VER",
        "9999999999999999999999",
        "0.5",
        "$FFFFFFFFFFFFFFFFFF",
        "\r",
        "\u{7}",
        "é",
    ];

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

        #[test]
        fn arbitrary_bytes_never_panic(data in proptest::collection::vec(any::<u8>(), 0..200)) {
            command_bytes(&data);
            plc_bytes(&data);
        }

        #[test]
        fn token_soup_never_panics(picks in proptest::collection::vec(0..WORDS.len(), 0..40),
                                   numbers in proptest::collection::vec(any::<u32>(), 0..40)) {
            let mut line = String::new();
            for (k, p) in picks.iter().enumerate() {
                line.push_str(WORDS[*p]);
                if let Some(n) = numbers.get(k) {
                    if n % 3 == 0 {
                        line.push_str(&(n % 9000).to_string());
                    }
                }
                line.push(' ');
            }
            command_bytes(line.as_bytes());
            plc_bytes(line.as_bytes());
        }
    }
}
