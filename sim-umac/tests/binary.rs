//! The `sim-umac` binary: `listening on ADDR` first on stdout with port 0,
//! served over TCP, SIGTERM ends it cleanly, bad configuration is named.

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Command, Stdio};
use std::time::Duration;

#[test]
fn prints_its_address_serves_and_stops_on_sigterm() {
    serve_then_signal("-TERM");
}

#[test]
fn stops_on_sigint_too() {
    serve_then_signal("-INT");
}

fn serve_then_signal(signal: &str) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_sim-umac"))
        .args(["--listen", "127.0.0.1:0", "--timing", "lockstep"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    stdout.read_line(&mut first).unwrap();
    let addr = first
        .trim_end()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("first line: {first:?}"));
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let text = b"i6=1 i3=2 ver";
    let mut packet = vec![0x40, 0xBF, 0, 0, 0, 0, 0, text.len() as u8];
    packet.extend_from_slice(text);
    s.write_all(&packet).unwrap();
    let mut buf = [0u8; 64];
    let n = s.read(&mut buf).unwrap();
    assert_eq!(&buf[..n], b"1.947  \r\x06");
    let status = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let exit = child.wait().unwrap();
    assert!(exit.success(), "{exit:?}");
}

#[test]
fn a_bad_configuration_names_file_and_key() {
    let dir = std::env::temp_dir().join(format!("sim-umac-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(&path, "[timing]\nservo_hz = 1.0\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sim-umac"))
        .arg("--config")
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("timing.servo_hz"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
