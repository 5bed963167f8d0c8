//! Configuration loading: the shipped file is valid, and every kind of bad
//! input is reported with the file, the key path and the rule.

use std::path::{Path, PathBuf};
use std::process::Command;

use hcm_gateway::config::{Config, ConfigError, ControllerKind, CyclicMode, Gains};

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml")
}

fn shipped_text() -> String {
    std::fs::read_to_string(shipped()).unwrap()
}

/// Parses `text` and returns the error message, which must exist.
fn error_of(text: &str) -> String {
    match Config::parse(text, Path::new("test.toml")) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn shipped_config_is_valid_and_has_the_papers_gains() {
    let c = Config::load(&shipped()).unwrap();
    assert_eq!(c.umac.address, "127.0.0.1:1025");
    assert_eq!(c.umac.cyclic_mode, CyclicMode::Ascii);
    assert_eq!(c.rt.rate_hz, 1000);
    assert_eq!(c.axes.len(), 8);
    assert_eq!(c.axes[6].mvar_base(), 700);
    assert_eq!(c.controller.kind, ControllerKind::AbsmcNdo);
    assert_eq!(c.controller.absmc_ndo.p2[4], 400.0);
    assert_eq!(c.controller.bc.c3[0], 15.0);
    assert_eq!(c.controller.absmc.h[5], 3.0);
    assert_eq!(
        c.operator.socket_path,
        Path::new("/run/hcm-gateway/hcm-gateway.sock")
    );
}

#[test]
fn unknown_key_is_named_with_its_path() {
    let text = shipped_text().replace("stop_ramp_ms = 500", "stop_ramp_msec = 500");
    let e = error_of(&text);
    assert!(
        e.starts_with("test.toml: key `safety.stop_ramp_msec`"),
        "{e}"
    );
    assert!(e.contains("unknown field"), "{e}");
}

#[test]
fn wrong_type_in_an_axis_is_named_with_its_index() {
    let text = shipped_text().replacen("channel = 3", "channel = \"three\"", 1);
    let e = error_of(&text);
    assert!(e.contains("key `axes[2].channel`"), "{e}");
}

#[test]
fn syntax_error_names_line_and_column() {
    let e = error_of("[umac]\naddress = \"127.0.0.1:1025\"\n[rt\n");
    assert!(e.starts_with("test.toml:3:"), "{e}");
    assert!(e.contains("TOML syntax error"), "{e}");
}

#[test]
fn every_broken_rule_is_reported_at_once() {
    let text = shipped_text()
        .replace("rate_hz = 1000", "rate_hz = 50")
        .replacen("channel = 2", "channel = 1", 1)
        .replacen("max_speed = 0.2", "max_speed = -1.0", 1)
        .replace("lambda = 5.0\nc1 = [4.8", "lambda = 0.0\nc1 = [4.8")
        .replace("c3 = [15.0, 15.0", "c3 = [-15.0, 15.0")
        .replace(
            "voltage_clamp = 10.0\nclamp_time_limit_ms = 500\n\n[[axes]]\nname = \"phi2\"",
            "voltage_clamp = 12.0\nclamp_time_limit_ms = 500\n\n[[axes]]\nname = \"phi2\"",
        )
        .replace("address = \"127.0.0.1:1025\"", "address = \"localhost\"")
        .replace("max_clients = 16", "max_clients = 0")
        .replace(
            "socket_path = \"/run/hcm-gateway/hcm-gateway.sock\"",
            "socket_path = \"relative.sock\"",
        );
    let err = Config::parse(&text, Path::new("test.toml")).unwrap_err();
    let ConfigError::Invalid { violations, .. } = &err else {
        panic!("{err}")
    };
    let keys: Vec<&str> = violations.iter().map(|v| v.key.as_str()).collect();
    for want in [
        "rt.rate_hz",
        "axes[1].channel",
        "axes[1].mvar_base",
        "axes[0].max_speed",
        "controller.absmc_ndo.lambda",
        "controller.bc.c3[0]",
        "axes[4].voltage_clamp",
        "umac.address",
        "operator.max_clients",
        "operator.socket_path",
    ] {
        assert!(keys.contains(&want), "missing {want} in {keys:?}");
    }
    let msg = err.to_string();
    assert!(msg.contains("must be in 100..=5000 Hz"), "{msg}");
    assert!(
        msg.contains("channel 1 is already used by axes[0]"),
        "{msg}"
    );
}

#[test]
fn axis_layout_and_count_are_enforced() {
    let mut c = Config::load(&shipped()).unwrap();
    c.axes.swap(3, 4);
    let e = c.validate(Path::new("x.toml")).unwrap_err().to_string();
    assert!(
        e.contains("key `axes[3].kind`: axis 4 must be a slider"),
        "{e}"
    );
    c.axes.truncate(7);
    let e = c.validate(Path::new("x.toml")).unwrap_err().to_string();
    assert!(e.contains("must have exactly 8 entries"), "{e}");
}

#[test]
fn exchange_deadline_must_fit_in_the_period() {
    let text = shipped_text().replace("rate_hz = 1000", "rate_hz = 2000");
    let e = error_of(&text.replace("exchange_deadline_us = 600", "exchange_deadline_us = 500"));
    assert!(e.contains("umac.exchange_deadline_us"), "{e}");
    assert!(e.contains("500 µs"), "{e}");
    let ok = text.replace("exchange_deadline_us = 600", "exchange_deadline_us = 400");
    Config::parse(&ok, Path::new("t.toml")).unwrap();
}

#[test]
fn missing_trajectory_file_is_an_error_and_relative_paths_resolve() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("gw.toml");
    let text = shipped_text().replace("dip = \"trajectory-dip.toml\"", "dip = \"dip.toml\"");
    assert!(text.contains("dip = \"dip.toml\""));
    std::fs::write(&file, &text).unwrap();
    let e = Config::load(&file).unwrap_err().to_string();
    assert!(e.contains("key `trajectories.dip`: file"), "{e}");
    assert!(e.contains("does not exist"), "{e}");
    std::fs::write(dir.path().join("dip.toml"), "").unwrap();
    let c = Config::load(&file).unwrap();
    assert_eq!(c.trajectories["dip"], dir.path().join("dip.toml"));
}

#[test]
fn unreadable_file_is_named() {
    let e = Config::load(Path::new("/nonexistent/gw.toml")).unwrap_err();
    assert!(matches!(e, ConfigError::Read { .. }));
    assert!(e
        .to_string()
        .starts_with("/nonexistent/gw.toml: cannot read"));
}

#[test]
fn gains_from_json_are_validated_and_round_trip() {
    let c = Config::load(&shipped()).unwrap();
    let g = c.controller.gains(ControllerKind::Absmc);
    let back = Gains::from_json(ControllerKind::Absmc, g.to_json()).unwrap();
    assert_eq!(back, g);
    let mut bad = g.to_json();
    bad["k"][2] = serde_json::json!(0.0);
    let e = Gains::from_json(ControllerKind::Absmc, bad).unwrap_err();
    assert!(e.contains("key `k[2]`"), "{e}");
    let mut unknown = g.to_json();
    unknown["p9"] = serde_json::json!(1.0);
    let e = Gains::from_json(ControllerKind::Absmc, unknown).unwrap_err();
    assert!(e.contains("unknown field `p9`"), "{e}");
}

#[test]
fn check_config_subcommand_exit_codes() {
    let bin = env!("CARGO_BIN_EXE_hcm-gateway");
    let ok = Command::new(bin)
        .arg("check-config")
        .arg(shipped())
        .output()
        .unwrap();
    assert!(ok.status.success());
    assert!(String::from_utf8_lossy(&ok.stdout).contains(": OK"));
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        shipped_text().replace("priority = 80", "priority = 0"),
    )
    .unwrap();
    let out = Command::new(bin)
        .arg("check-config")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml"), "{err}");
    assert!(
        err.contains("key `rt.priority`: must be in 1..=99, got 0"),
        "{err}"
    );
}

/// `[safety]` effort-without-motion settings: each kind's stall voltage in
/// (0, that kind's voltage_clamp], the stall time at least two periods and
/// at most a second; unknown kinds rejected; the shipped values load.
#[test]
fn stall_voltage_and_time_are_validated() {
    let shipped = Config::load(&shipped()).unwrap();
    assert_eq!(shipped.safety.stall_time_ms, 20);
    assert_eq!(shipped.safety.stall_voltage.travel, 1.5);
    let text = shipped_text();
    let e = error_of(&text.replace("travel = 1.5 ", "travel = 0.0 "));
    assert!(
        e.contains("key `safety.stall_voltage.travel`: must be a number of volts in (0, 10]"),
        "{e}"
    );
    let e = error_of(&text.replace("slider = 3.0 ", "slider = 12.0 "));
    assert!(e.contains("key `safety.stall_voltage.slider`"), "{e}");
    let e = error_of(&text.replace("stall_time_ms = 20 ", "stall_time_ms = 1 "));
    assert!(
        e.contains("key `safety.stall_time_ms`: must be in 2..=1000 ms"),
        "{e}"
    );
    let e = error_of(&text.replace("wheel = 2.0 ", "wheel = 2.0\nhoist = 1.0 "));
    assert!(e.contains("hoist"), "{e}");
}
