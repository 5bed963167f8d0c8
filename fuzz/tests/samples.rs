//! The fuzz target bodies on sample inputs (and on every finding so far, as
//! regression tests), so a plain `cargo test` in `fuzz/` checks them without
//! a nightly toolchain.

use hcm_gateway_fuzz::{config, operator, sim};

#[test]
fn sim_command_samples() {
    for input in [
        &b""[..],
        b"VER",
        b"I3=2 I6=1 VER CID TYPE CPU",
        b"#1O20 SIM STEP 100 #1P",
        b"SIM STEP 1000000",
        b"SIM STEP 4294967295",
        b"P1=3 P2=P1*2 P2 Q3=SQRT(P2)",
        b"M1->X:$78000,0,24,S M1",
        b"OPEN PLC 3 CLEAR P1=P1+1 CLOSE ENABLE PLC 3 I5=3 SIM STEP 10 P1",
        b"OPEN PLC 3 CLEAR IF (P1=1) P2=1",
        b"SAVE $$$ I3 I6",
        b"\xff\xfe\x00\r\n\x07",
        b"SIM FAULT DROP 1 SIM STATE 9",
        b"LIST PLC 0..31",
    ] {
        sim::command_line(input);
    }
}

#[test]
fn sim_plc_samples() {
    for input in [
        &b""[..],
        b"P1=P1+1",
        b"IF (P1<10) P1=P1+1 ELSE P1=0 ENDIF",
        b"IF (P1=0 AND P2!>3 OR Q1!<2) P2=ABS(-P2)%3 ENDIF",
        b"P3=1/0 P4=SQRT(-1) P5=INT(P3)",
        b"ELSE",
        b"IF (P1=1)",
        b"ENDIF ENDIF",
        b"M10->Y:$C0,0,24 P1=M10 M10=P1+1",
        b"CLOSE OPEN PLC 2 CLEAR P1=2",
        b"P1=1\rP2=2\nP3=3\0P4=4",
        b"$$$ P1=1",
        b"P1=0 WHILE (P1<5) P1=P1+1 ENDWHILE",
        b"WHILE (1=1) ENDWHILE",
        b"CMD\"P7=7 #1O5\" P8=1",
        b"CMD\"SIM STEP 1\" CMD\"OPEN PLC 1 CLEAR\"",
    ] {
        sim::plc_program(input);
    }
}

#[test]
fn operator_line_samples() {
    let lines: &[&[u8]] = &[
        b"",
        b"   ",
        br#"{"jsonrpc":"2.0","id":1,"method":"status"}"#,
        br#"{"jsonrpc":"2.0","id":"a","method":"enable"}"#,
        br#"{"jsonrpc":"2.0","id":2,"method":"run","params":{"trajectory":"dip"}}"#,
        br#"{"jsonrpc":"2.0","id":3,"method":"run","params":{"trajectory":"nope"}}"#,
        br#"{"jsonrpc":"2.0","id":4,"method":"gains.set","params":{"controller":"bc","gains":{"c1":[1,1,1,1,1,1]}}}"#,
        br#"{"jsonrpc":"2.0","id":5,"method":"pmac.command","params":{"command":"I10"}}"#,
        br#"{"jsonrpc":"2.0","id":6,"method":"estop"}"#,
        br#"{"jsonrpc":"2.0","id":7,"method":"controller.set","params":{"controller":"absmc"}}"#,
        br#"{"jsonrpc":"2.0","method":"reset"}"#,
        br#"{"jsonrpc":"2.0","id":null,"method":"methods"}"#,
        br#"{"jsonrpc":"2.0","id":8,"method":"subscribe","params":{"rate_hz":10}}"#,
        br#"{"jsonrpc":"2.0","id":[1],"method":"status"}"#,
        br#"{"jsonrpc":"1.0","id":9,"method":"status"}"#,
        br#"[{"jsonrpc":"2.0","id":1,"method":"status"}]"#,
        br#"{"jsonrpc":"2.0","id":10,"method":"status","params":[1]}"#,
        br#"{"jsonrpc":"2.0","id":11,"method":"status","extra":1}"#,
        b"{\"jsonrpc\":\"2.0\",\"id\":12,\"method\":\"nope\"}\r",
        b"\xff not json",
    ];
    for line in lines {
        operator::request_lines(line);
    }
    operator::request_lines(&lines.join(&b'\n'));
}

#[test]
fn config_load_samples() {
    let gateway = include_bytes!("../../config/hcm-gateway.toml");
    let model = include_bytes!("../../config/hcm.toml");
    for (select, text) in [(0u8, &gateway[..]), (1, &model[..])] {
        let mut input = vec![select];
        input.extend_from_slice(text);
        config::load(&input);
        // Truncated at every 97th byte: syntax, schema and validation errors.
        for cut in (0..text.len()).step_by(97) {
            input.truncate(1 + cut);
            config::load(&input);
            input.extend_from_slice(&text[cut..]);
        }
    }
    for input in [
        &b""[..],
        b"\0",
        b"\x01",
        b"\0[umac",
        b"\x01x = \xff",
        b"\0axes = []",
    ] {
        config::load(input);
    }
}

/// The fuzz target runs the server's own line handling: subscriptions are
/// numbered, bounded per connection (the fifth is −32005) and released by
/// `unsubscribe`, as on the socket.
#[test]
fn operator_line_runs_the_servers_subscription_bookkeeping() {
    use hcm_gateway::operator::session::Connection;
    use hcm_gateway_fuzz::operator::{handle_line, limits, stand_in_core, FakeSession};
    let mut c = Connection::new(FakeSession::new(stand_in_core()), limits());
    let sub = br#"{"jsonrpc":"2.0","id":1,"method":"subscribe","params":{"rate_hz":10}}"#;
    for n in 1..=4 {
        let r = handle_line(&mut c, sub).expect("a reply");
        assert!(r.contains(&format!("\"subscription\":{n}")), "{r}");
    }
    let r = handle_line(&mut c, sub).expect("a reply");
    assert!(r.contains("-32005"), "{r}");
    let r = handle_line(
        &mut c,
        br#"{"jsonrpc":"2.0","id":2,"method":"subscribe","params":{"rate_hz":1000}}"#,
    )
    .expect("a reply");
    assert!(r.contains("-32602") && r.contains("rate_hz"), "{r}");
    let r = handle_line(
        &mut c,
        br#"{"jsonrpc":"2.0","id":3,"method":"unsubscribe","params":{"subscription":2}}"#,
    )
    .expect("a reply");
    assert!(r.contains("\"result\""), "{r}");
    assert_eq!(c.subscriptions(), 3);
    assert!(handle_line(&mut c, sub)
        .expect("a reply")
        .contains("\"subscription\":5"));
}

/// Finding of `operator_line` (2026-12-13): a 72-digit numeric id was
/// echoed as the float `1.777777777777778e+71`. Numeric ids must now be
/// 64-bit integers; this one is refused with id null.
#[test]
fn operator_line_finding_a_long_numeric_id() {
    let line = br#"{"js+nrpc":"2.0","id":177777777777777777777777777777777777777777777777777777777777777777777777}"#;
    operator::request_lines(line);
    operator::request_lines(
        &[
            &line[..],
            b"\n",
            br#"{"jsonrpc":"2.0","id":1e400,"method":"status"}"#,
        ]
        .concat(),
    );
}
