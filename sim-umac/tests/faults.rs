//! Fault injection through the sim-only `SIM FAULT …` channel and the
//! configuration, observed by a second client over real TCP.

mod common;

use common::{start, start_with, Client};
use pmac_protocol::Request;
use sim_umac::TimingMode;
use std::io::{Read, Write};
use std::time::{Duration, Instant};

fn raw_command(s: &mut std::net::TcpStream, text: &str) -> Vec<u8> {
    let mut packet = vec![0x40, 0xBF, 0, 0, 0, 0, 0, text.len() as u8];
    packet.extend_from_slice(text.as_bytes());
    s.write_all(&packet).unwrap();
    let mut buf = [0u8; 1500];
    let n = s.read(&mut buf).unwrap();
    buf[..n].to_vec()
}

#[tokio::test]
async fn delayed_dropped_and_error_replies() {
    let sim = start(TimingMode::Lockstep);
    let mut control = Client::handshake(&sim).await;
    let mut host = Client::handshake(&sim).await;

    assert_eq!(
        control.command("SIM FAULT DELAY 300").await,
        "\u{6}",
        "SIM lines are spared"
    );
    let t = Instant::now();
    assert_eq!(host.command("P1").await, "0\r\u{6}");
    assert!(
        t.elapsed() >= Duration::from_millis(300),
        "{:?}",
        t.elapsed()
    );
    control.command("SIM FAULT DELAY 0").await;
    let t = Instant::now();
    host.command("P1").await;
    assert!(
        t.elapsed() < Duration::from_millis(300),
        "{:?}",
        t.elapsed()
    );

    control.command("SIM FAULT ERR 12 2").await;
    assert_eq!(host.command("P1").await, "\u{7}ERR012\r");
    assert_eq!(host.command("P1").await, "\u{7}ERR012\r");
    assert_eq!(host.command("P1").await, "0\r\u{6}");

    control.command("SIM FAULT DROP").await;
    let request = Request::get_response(bytes::Bytes::from_static(b"P1")).unwrap();
    assert_eq!(
        host.try_request(request, Duration::from_millis(300)).await,
        None
    );
    // A fresh connection is answered again.
    let mut host = Client::handshake(&sim).await;
    assert_eq!(host.command("P1").await, "0\r\u{6}");
}

#[tokio::test]
async fn corrupted_reply_and_closed_connections() {
    let sim = start(TimingMode::Lockstep);
    let mut control = Client::handshake(&sim).await;
    let mut raw = std::net::TcpStream::connect(sim.local_addr()).unwrap();
    raw.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    assert_eq!(raw_command(&mut raw, "I3=2"), b"\x06");
    control.command("SIM FAULT CORRUPT").await;
    let reply = raw_command(&mut raw, "CID");
    assert_eq!(reply.len(), 8);
    assert_ne!(reply, b"602413\r\x06", "one byte flipped");
    assert_eq!(raw_command(&mut raw, "CID"), b"602413\r\x06");

    control.command("SIM FAULT CLOSE").await;
    let mut buf = [0u8; 8];
    assert_eq!(
        raw.read(&mut buf).unwrap(),
        0,
        "the other connection is closed"
    );
    assert_eq!(
        control.command("CID").await,
        "602413\r\u{6}",
        "the injecting one stays"
    );
}

#[tokio::test]
async fn sensor_and_drive_faults() {
    let sim = start(TimingMode::Lockstep);
    let mut c = Client::handshake(&sim).await;
    c.command("M123->X:$078200,15 M321->X:$078210,17 M801->X:$078319,0,24,S")
        .await;
    // Amplifier fault on a closed-loop motor: it is killed, status shows it.
    c.command("#1J/ SIM STEP 2").await;
    assert_eq!(c.lines("#1?").await, ["882000000001"]);
    c.command("SIM FAULT AMP 1 SIM STEP 1").await;
    assert_eq!(c.lines("M123 #1?").await, ["1", "842000000008"]);
    // A tripped + limit switch.
    c.command("SIM FAULT LIMIT 3 PLUS SIM STEP 1").await;
    assert_eq!(c.lines("M321").await, ["1"]);
    c.command("SIM FAULT LIMIT 3 OFF SIM STEP 1").await;
    assert_eq!(c.lines("M321").await, ["0"]);
    // A frozen encoder while its axis moves.
    c.command("#8O40 SIM STEP 100 SIM FAULT ENCODER 8 SIM STEP 1")
        .await;
    let frozen = c.lines("M801").await;
    c.command("SIM STEP 200").await;
    assert_eq!(c.lines("M801").await, frozen);
    let lines = c.lines("SIM FAULT CLEAR SIM STEP 1 M801").await;
    assert_ne!(lines, frozen);
    assert_eq!(c.command("SIM FAULT MELT").await, "\u{7}ERR003\r");
}

#[tokio::test]
async fn faults_from_the_configuration() {
    let sim = start_with(TimingMode::Lockstep, |c| {
        c.file.faults.error_replies = 1;
        c.file.faults.error_code = 5;
        c.file.faults.amp_faults = vec![4];
    });
    let mut c = Client::connect(&sim).await;
    assert_eq!(c.command("I3=2 I6=1").await, "\u{7}ERR005\r");
    assert_eq!(c.command("I3=2 I6=1").await, "\u{6}");
    c.command("M423->X:$078218,15").await;
    assert_eq!(c.lines("M423").await, ["1"]);
}
