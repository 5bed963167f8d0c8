//! Configuration loading: the shipped file is valid, and every kind of bad
//! input is reported with the file, the key path and the rule.

use std::path::{Path, PathBuf};
use std::process::Command;

use hcm_gateway::config::{Config, ConfigError, ControllerKind, CyclicMode};
use hcm_gateway::control::settings::{gains_from_json, gains_to_json};

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml")
}

fn shipped_text() -> String {
    std::fs::read_to_string(shipped()).unwrap()
}

/// The shipped mechanism file's text with `from` (which it must contain)
/// replaced once by `to`.
fn mechanism_with(from: &str, to: &str) -> String {
    let hcm =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm.toml"))
            .unwrap();
    let machine = hcm.replacen(from, to, 1);
    assert_ne!(machine, hcm, "config/hcm.toml has no `{from}`");
    machine
}

/// The controllers `settings` build on the shipped mechanism's nominal
/// models, as the daemon builds them.
fn shipped_controllers(
    settings: &hcm_gateway::control::ControllerSettings,
) -> hcm_gateway::control::AxisControllers {
    let hcm = hcm_model::HcmConfig::shipped();
    hcm_gateway::control::AxisControllers::from_settings(
        settings,
        hcm_model::HcmDynamics::from_config(&hcm),
        [
            hcm_model::TravelAxis::from_config(&hcm, 0),
            hcm_model::TravelAxis::from_config(&hcm, 1),
        ],
        hcm.drive.voltage_limit,
    )
    .unwrap()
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
    // A UMAC's 3U Turbo PMAC2 CPU is accepted out of the box.
    assert_eq!(c.umac.accepted_cids, [603382]);
    assert_eq!(c.umac.cyclic_mode, CyclicMode::Ascii);
    assert_eq!(c.rt.rate_hz, 1000);
    assert_eq!(c.axes.len(), 8);
    assert_eq!(c.axes[6].mvar_base(), 700);
    assert_eq!(c.controller.kind, ControllerKind::AbsmcNdo2);
    assert_eq!(c.controller.absmc_ndo.observer.p2.0[4], 400.0);
    assert_eq!(c.controller.bc.c3.0[0], 15.0);
    assert_eq!(c.controller.absmc.h.0[5], 3.0);
    // The file spells out the defaults: the same as leaving [controller] out.
    assert_eq!(
        c.controller,
        hcm_gateway::config::ControllerSettings::default()
    );
    assert_eq!(
        c.operator.socket_path,
        Path::new("/run/hcm-gateway/hcm-gateway.sock")
    );
}

#[test]
fn unknown_key_is_named_with_its_path() {
    let text = shipped_text().replace("stop_ramp_ms = 500", "stop_ramp_msec = 500");
    let e = error_of(&text);
    let (line, column) = line_column(&text, "stop_ramp_msec");
    assert!(
        e.starts_with(&format!(
            "test.toml: 1 schema error(s)\n  test.toml:{line}:{column}: key `safety.stop_ramp_msec`"
        )),
        "{e}"
    );
    assert!(e.contains("unknown field"), "{e}");
}

/// 1-based line and column of the first `needle` in `text`.
fn line_column(text: &str, needle: &str) -> (usize, usize) {
    let at = text.find(needle).unwrap_or_else(|| panic!("no {needle:?}"));
    let before = &text[..at];
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    (
        before.matches('\n').count() + 1,
        before[line_start..].chars().count() + 1,
    )
}

/// One bad key hides neither another key's error in its section, nor one
/// in another section, nor a later `[[axes]]` entry's: every schema error
/// is reported at once, each at its line and column.
#[test]
fn every_schema_error_is_reported_at_once_with_its_location() {
    let text = shipped_text()
        .replacen("channel = 3", "channel = \"three\"", 1)
        .replacen("channel = 6", "channel = -6", 1)
        .replace("stop_ramp_ms = 500", "stop_ramp_msec = 500")
        .replace("priority = 80", "priority = \"high\"")
        .replace("[operator]", "[operator]\nmax_clientz = 3");
    let e = error_of(&text);
    assert!(e.starts_with("test.toml: 5 schema error(s)"), "{e}");
    for (key, needle) in [
        ("axes[2].channel", "\"three\""),
        ("axes[5].channel", "-6\n"),
        ("safety.stop_ramp_msec", "stop_ramp_msec"),
        ("rt.priority", "\"high\""),
        ("operator.max_clientz", "max_clientz"),
    ] {
        let (line, column) = line_column(&text, needle);
        let want = format!("test.toml:{line}:{column}: key `{key}`");
        assert!(e.contains(&want), "missing {want:?} in {e}");
    }
    // A dropped required key is not reported missing as well.
    assert!(!e.contains("missing field `channel`"), "{e}");
}

/// A broken rule names the line and column of its key; a rule a default
/// breaks names the nearest table that is in the file.
#[test]
fn broken_rules_are_located() {
    let text = shipped_text().replace("priority = 80", "priority = 0");
    let e = error_of(&text);
    let (line, column) = line_column(&text, "priority = 0");
    assert!(
        e.contains(&format!(
            "test.toml:{line}:{column}: key `rt.priority`: must be in 1..=99, got 0"
        )),
        "{e}"
    );
    let text = shipped_text().replace("[[axes]]", "[[axes]]\nbogus = 1");
    let e = error_of(&text);
    assert!(e.contains("test.toml: 8 schema error(s)"), "{e}");
    let text = "[rt]\nrate_hz = 1000\n";
    let e = error_of(text);
    assert!(
        e.contains("test.toml: key `(top level)`: missing field `axes`"),
        "{e}"
    );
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
            "voltage_clamp = 10.0\nclamp_time_limit_ms = 500\napproach_speed = 0.375\napproach_acceleration = 0.75\n\n[[axes]]\nname = \"phi2\"",
            "voltage_clamp = 12.0\nclamp_time_limit_ms = 500\napproach_speed = 0.375\napproach_acceleration = 0.75\n\n[[axes]]\nname = \"phi2\"",
        )
        .replace("address = \"127.0.0.1:1025\"", "address = \"localhost\"")
        .replace("max_clients = 16", "max_clients = 0")
        .replace("reserved_clients = 2", "reserved_clients = 0")
        .replace("idle_timeout_ms = 60000", "idle_timeout_ms = 5")
        .replace("factor = 4.0", "factor = 1.0")
        .replace("delta_initial_max = 50.0", "delta_initial_max = -1.0")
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
        "controller.absmc_ndo.sliding.lambda",
        "controller.bc.c3[0]",
        "axes[4].voltage_clamp",
        "umac.address",
        "operator.max_clients",
        "operator.reserved_clients",
        "operator.idle_timeout_ms",
        "safety.gain_limits.factor",
        "safety.gain_limits.delta_initial_max",
        "operator.socket_path",
    ] {
        assert!(keys.contains(&want), "missing {want} in {keys:?}");
    }
    let msg = err.to_string();
    assert!(msg.contains("must be in 100..=5000 Hz"), "{msg}");
    assert!(
        msg.contains("key `operator.idle_timeout_ms`: must be in 100..=86400000, got 5"),
        "{msg}"
    );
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
fn dpram_blocks_must_lie_in_user_space_apart() {
    let text = shipped_text();
    // The old layout at $060400 lies over the firmware's ASCII response
    // buffer and background-variable controls.
    let e = error_of(&text.replace("output_block = 0x060450", "output_block = 0x060400"));
    assert!(
        e.contains("umac.dpram.output_block") && e.contains("automatic functions"),
        "{e}"
    );
    let e = error_of(&text.replace("feedback_block = 0x060460", "feedback_block = 0x060455"));
    assert!(
        e.contains("key `umac.dpram.feedback_block`: overlaps the output block"),
        "{e}"
    );
    let e = error_of(&text.replace("base = 0x060000", "base = 0x061000"));
    assert!(
        e.contains("key `umac.dpram.base`: must be a DPRAM IC's base"),
        "{e}"
    );
    // A UBUS IC: 8k x 16 from its base.
    let ubus = text
        .replace("base = 0x060000", "base = 0x06C000")
        .replace("output_block = 0x060450", "output_block = 0x06C450")
        .replace("feedback_block = 0x060460", "feedback_block = 0x06CFF0");
    let e = error_of(&ubus);
    assert!(
        e.contains("umac.dpram.feedback_block") && e.contains("0x06C450..0x06D000"),
        "{e}"
    );
    let ok = ubus.replace("feedback_block = 0x06CFF0", "feedback_block = 0x06C460");
    let config = Config::parse(&ok, Path::new("test.toml")).unwrap();
    assert_eq!(config.umac.dpram.base, 0x06_C000);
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
    let back = gains_from_json(ControllerKind::Absmc, gains_to_json(&g)).unwrap();
    assert_eq!(back, g);
    let mut bad = gains_to_json(&g);
    bad["k"][2] = serde_json::json!(0.0);
    let e = gains_from_json(ControllerKind::Absmc, bad).unwrap_err();
    assert!(e.contains("key `k[2]`"), "{e}");
    let mut unknown = gains_to_json(&g);
    unknown["p9"] = serde_json::json!(1.0);
    let e = gains_from_json(ControllerKind::Absmc, unknown).unwrap_err();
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

/// `check-config` on the shipped files with the dip edited by `edit`: the
/// edited text, its path and the command's stderr (it must fail).
fn check_config_with_dip(edit: impl FnOnce(String) -> String) -> (String, PathBuf, String) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    let scratch = tempfile::tempdir().unwrap();
    let dir = scratch.path();
    for f in ["hcm-gateway.toml", "hcm.toml"] {
        std::fs::copy(root.join(f), dir.join(f)).unwrap();
    }
    let dip = edit(std::fs::read_to_string(root.join("trajectory-dip.toml")).unwrap());
    let file = dir.join("trajectory-dip.toml");
    std::fs::write(&file, &dip).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_hcm-gateway"))
        .arg("check-config")
        .arg(dir.join("hcm-gateway.toml"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    (dip, file, err)
}

/// `err` has, for each (needle, key), a line at `file`'s line of the
/// needle in `dip` naming the key.
fn assert_reported(err: &str, dip: &str, file: &Path, expected: &[(&str, &str)]) {
    for (needle, key) in expected {
        let (line, _) = line_column(dip, needle);
        let at = format!("{}:{line}:", file.display());
        assert!(
            err.lines()
                .any(|l| l.contains(&at) && l.contains(&format!("key `{key}`"))),
            "{key} at {needle} (line {line}) not in {err}"
        );
    }
}

/// `check-config` reads every trajectory file the configuration names, as
/// `run` does, and reports each of its schema errors at its position.
#[test]
fn check_config_reports_every_trajectory_error_with_its_position() {
    let (dip, file, err) = check_config_with_dip(|dip| {
        dip.replacen("duration = 22.0", "duration = \"long\"", 1)
            .replacen("depth = 0.25", "depth = 0.25\nextra = 1", 1)
            .replacen("coordinate = \"travel\"", "coordinate = \"sideways\"", 1)
    });
    assert!(err.contains("key `trajectories.dip`"), "{err}");
    assert_reported(
        &err,
        &dip,
        &file,
        &[
            ("\"long\"", "duration"),
            ("extra = 1", "start.extra"),
            ("\"sideways\"", "move[0].coordinate"),
        ],
    );
}

/// `check-config` lists every broken rule of a trajectory (after its schema
/// passed), each at its line: here a move past the duration and a lift that
/// overlaps the lowering.
#[test]
fn check_config_reports_every_broken_trajectory_rule_with_its_position() {
    let (dip, file, err) = check_config_with_dip(|dip| {
        dip.replacen("end = 20.0\nto = 0.8", "end = 30.0\nto = 0.8", 1)
            .replacen("start = 16.0", "start = 5.0", 1)
    });
    assert_reported(
        &err,
        &dip,
        &file,
        &[
            ("end = 30.0", "move[0].end"),
            ("start = 5.0", "move[3].start"),
        ],
    );
}

/// Two broken trajectory files: `run` (before any UMAC traffic) and
/// `check-config` both list each file's errors, not only the first file's.
#[test]
fn run_and_check_config_report_every_broken_trajectory_file() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    let scratch = tempfile::tempdir().unwrap();
    let dir = scratch.path();
    std::fs::copy(root.join("hcm.toml"), dir.join("hcm.toml")).unwrap();
    let config = std::fs::read_to_string(root.join("hcm-gateway.toml"))
        .unwrap()
        .replace(
            "dip = \"trajectory-dip.toml\"",
            "dip = \"trajectory-dip.toml\"\nback = \"back.toml\"",
        );
    std::fs::write(dir.join("hcm-gateway.toml"), config).unwrap();
    let dip = std::fs::read_to_string(root.join("trajectory-dip.toml")).unwrap();
    std::fs::write(
        dir.join("trajectory-dip.toml"),
        dip.replacen("start = 16.0", "start = 5.0", 1),
    )
    .unwrap();
    std::fs::write(
        dir.join("back.toml"),
        dip.replacen("duration = 22.0", "duration = -1.0", 1),
    )
    .unwrap();
    let socket = dir.join("gw.sock");
    for args in [
        vec!["check-config".into(), dir.join("hcm-gateway.toml")],
        vec![
            "run".into(),
            "--config".into(),
            dir.join("hcm-gateway.toml"),
            "--umac".into(),
            "127.0.0.1:9".into(),
            "--socket".into(),
            socket.clone(),
        ],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_hcm-gateway"))
            .args(&args)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?} succeeded");
        let err = String::from_utf8_lossy(&out.stderr);
        for needle in [
            "trajectory `dip` (key `trajectories.dip`)",
            "key `move[3].start`",
            "trajectory `back` (key `trajectories.back`)",
            "key `duration`",
        ] {
            assert!(err.contains(needle), "{args:?}: {needle} not in {err}");
        }
    }
}

/// The control options `simulate` exposes are settable under [controller],
/// validated with the key named, and reach the controllers the daemon builds.
#[test]
fn controller_options_are_configured_validated_and_applied() {
    use hcm_gateway::control::{Adaptation, AlphaDot, ResistiveTerm, Switching};
    let text = shipped_text()
        .replace("kind = \"absmc-ndo2\"", "kind = \"absmc\"")
        .replace("resistive_term = \"damped\"", "resistive_term = \"paper\"")
        .replace(
            "alpha_dot = { kind = \"model\", step = 1e-5 }",
            "alpha_dot = { kind = \"command-filter\", bandwidth = 300.0, damping = 0.9 }",
        )
        .replace(
            "h = [5.0, 5.0, 5.0, 5.0, 3.0, 3.0]\ndelta_initial = 0.0\nswitching = { kind = \"sign\" }\nadaptation = { kind = \"paper\" }",
            "h = [5.0, 5.0, 5.0, 5.0, 3.0, 3.0]\ndelta_initial = 15.0\nswitching = { kind = \"saturation\", width = 0.05 }\nadaptation = { kind = \"projection\", max = 40.0 }",
        );
    let c = Config::parse(&text, Path::new("t.toml")).unwrap();
    assert_eq!(c.controller.kind, ControllerKind::Absmc);
    let built = shipped_controllers(&c.controller);
    let config = built.hcm.config();
    assert_eq!(config.resistive_term, ResistiveTerm::Paper);
    assert!(matches!(config.alpha_dot, AlphaDot::CommandFilter { .. }));
    let hcm_gateway::control::ControllerGains::Absmc(g) = config.gains else {
        panic!("{:?}", config.gains)
    };
    assert_eq!(g.switching, Switching::Saturation { width: 0.05 });
    assert_eq!(g.adaptation, Adaptation::Projection { max: 40.0 });
    assert_eq!(g.delta_initial, 15.0);
    let travel = built.travel[1].config();
    assert_eq!(travel.resistive_term, ResistiveTerm::Paper);
    assert_eq!(travel.gains.name(), "absmc");

    // Broken options are named with their key; all at once.
    let bad = text
        .replace("width = 0.05", "width = -0.05")
        .replace("bandwidth = 300.0", "bandwidth = 0.0")
        .replace(
            "p2 = [600.0, 600.0, 600.0, 600.0, 400.0, 400.0]",
            "p2 = [600.0, 600.0, 600.0, 600.0, 400.0, -4.0]",
        );
    let e = error_of(&bad);
    for want in [
        "key `controller.absmc.switching.width`: must be a finite number > 0, got -0.05",
        "key `controller.alpha_dot.bandwidth`: must be a finite number > 0, got 0",
        "key `controller.absmc_ndo.observer.p2[5]`: gain must be a finite number > 0, got -4",
    ] {
        assert!(e.contains(want), "missing {want:?} in {e}");
    }
    let e = error_of(&text.replace("resistive_term = \"paper\"", "resistive_term = \"ohmic\""));
    assert!(e.contains("key `controller.resistive_term`"), "{e}");
    assert!(e.contains("unknown variant `ohmic`"), "{e}");
    let e = error_of(&text.replace(
        "kind = \"projection\", max",
        "kind = \"projection\", maximum",
    ));
    assert!(e.contains("key `controller.absmc.adaptation`"), "{e}");
    // Without a [controller] section: today's behaviour, the paper's gains.
    let start = shipped_text().find("[controller]").unwrap();
    let end = shipped_text().find("# The eight drives").unwrap();
    let mut without = shipped_text();
    without.replace_range(start..end, "");
    let c = Config::parse(&without, Path::new("t.toml")).unwrap();
    assert_eq!(
        c.controller,
        hcm_gateway::config::ControllerSettings::default()
    );
}

/// The encoder scaling is the mechanism's unless an axis says otherwise, and
/// an explicit value that disagrees with the mechanism is refused.
#[test]
fn encoder_scaling_comes_from_the_mechanism_and_is_checked() {
    let c = Config::load(&shipped()).unwrap();
    assert!(c.axes.iter().all(|a| a.counts_per_unit.is_none()));
    let want = [
        13_107_200.0,
        13_107_200.0,
        13_107_200.0,
        13_107_200.0,
        417_215.13,
        417_215.13,
        6_953_585.57,
        6_953_585.57,
    ];
    for (axis, want) in want.iter().enumerate() {
        let got = c.counts_per_unit(axis);
        assert!((got - want).abs() < 0.1, "axis {axis}: {got} vs {want}");
    }
    // A hand-written value that agrees (to its rounding), either direction.
    let explicit = |text: &str, axis: &str, counts: &str| {
        text.replacen(
            &format!("name = \"{axis}\"\n"),
            &format!("name = \"{axis}\"\ncounts_per_unit = {counts}\n"),
            1,
        )
    };
    let ok = explicit(&shipped_text(), "phi1", "417215.1");
    let ok = explicit(&ok, "l2", "-13107200.0");
    let c = Config::parse(&ok, Path::new("t.toml")).unwrap();
    assert_eq!(c.counts_per_unit(4), 417215.1);
    assert_eq!(c.counts_per_unit(1), -13107200.0);
    // One that does not.
    let e = error_of(&explicit(&shipped_text(), "travel2", "6900000.0"));
    assert!(e.contains("key `axes[7].counts_per_unit`: 6900000 counts per unit disagrees with the mechanism (the shipped config/hcm.toml: motors.travel.encoder_counts_per_rev 131072 × motors.travel.n 333.3"), "{e}");
    assert!(e.contains("leave counts_per_unit out"), "{e}");
    let e = error_of(&explicit(&shipped_text(), "l1", "0.0"));
    assert!(
        e.contains("key `axes[0].counts_per_unit`: must be a finite, non-zero number, got 0"),
        "{e}"
    );
}

/// The voltage settings are DAC volts: the mechanism's DAC full scale
/// (`drive.dac_full_scale_volts`, here 5 V) bounds the voltage clamps, and
/// the daemon's scaling converts on it.
#[test]
fn the_voltage_clamps_are_bounded_by_the_mechanism_dac_full_scale() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("trajectory-dip.toml"), "").unwrap();
    let machine = mechanism_with("dac_full_scale_volts = 10.0", "dac_full_scale_volts = 5.0");
    std::fs::write(dir.path().join("hcm5.toml"), machine).unwrap();
    let gw = dir.path().join("gw.toml");
    let text = shipped_text().replace("# mechanism = \"hcm.toml\"", "mechanism = \"hcm5.toml\"");
    std::fs::write(&gw, &text).unwrap();
    let e = Config::load(&gw).unwrap_err().to_string();
    assert!(
        e.contains("key `axes[0].voltage_clamp`: must be in (0, 5] V (the DAC's full scale, drive.dac_full_scale_volts of the mechanism), got 10"),
        "{e}"
    );
    std::fs::write(
        &gw,
        text.replace("voltage_clamp = 10.0", "voltage_clamp = 5.0"),
    )
    .unwrap();
    let c = Config::load(&gw).unwrap();
    let slider = c.scaling().axes[0];
    assert_eq!(slider.dac_full_scale_volts, 5.0);
    assert_eq!(slider.dac_count(5.0), 32767);
    assert_eq!(slider.dac_count(2.5), 16384);
}

/// `[model] mechanism` names the machine's parameter file, relative to the
/// configuration; it is read and validated, and the scaling follows it.
#[test]
fn the_mechanism_file_is_loaded_relative_to_the_configuration() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("trajectory-dip.toml"), "").unwrap();
    let gw = dir.path().join("gw.toml");
    let with_mechanism = |text: &str, file: &str| {
        text.replace(
            "# mechanism = \"hcm.toml\"",
            &format!("mechanism = \"{file}\""),
        )
    };
    // A machine whose slider encoders have 16 bits instead of 17.
    let machine = mechanism_with(
        "encoder_counts_per_rev = 131072     # 17-bit motor encoder (added)",
        "encoder_counts_per_rev = 65536",
    );
    std::fs::create_dir(dir.path().join("machine")).unwrap();
    std::fs::write(dir.path().join("machine/hcm.toml"), &machine).unwrap();
    std::fs::write(&gw, with_mechanism(&shipped_text(), "machine/hcm.toml")).unwrap();
    let c = Config::load(&gw).unwrap();
    assert_eq!(
        c.model.mechanism.as_deref(),
        Some(dir.path().join("machine/hcm.toml").as_path())
    );
    assert_eq!(c.mechanism().motors.slider.encoder_counts_per_rev, 65536.0);
    assert!((c.counts_per_unit(0) - 6_553_600.0).abs() < 1e-6);
    assert!((c.counts_per_unit(4) - 417_215.13).abs() < 0.1);

    // The shipped scaling now disagrees, and the error names the file.
    let text = with_mechanism(&shipped_text(), "machine/hcm.toml").replacen(
        "name = \"l3\"\n",
        "name = \"l3\"\ncounts_per_unit = 13107200.0\n",
        1,
    );
    std::fs::write(&gw, text).unwrap();
    let e = Config::load(&gw).unwrap_err().to_string();
    assert!(
        e.contains("key `axes[2].counts_per_unit`: 13107200 counts per unit disagrees"),
        "{e}"
    );
    assert!(
        e.contains("machine/hcm.toml: motors.slider.encoder_counts_per_rev 65536"),
        "{e}"
    );

    // A missing file, and an invalid one (its own file and key named).
    std::fs::write(&gw, with_mechanism(&shipped_text(), "nope.toml")).unwrap();
    let e = Config::load(&gw).unwrap_err().to_string();
    assert!(e.contains("key `model.mechanism`: file"), "{e}");
    assert!(e.contains("nope.toml does not exist"), "{e}");
    // Every error of the mechanism file, each at its line and column there
    // (an array's bad elements each), under the `model.mechanism` key.
    let coulomb = "friction_coulomb = [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]";
    let broken = mechanism_with("kt = 0.562", "kt = -0.562").replace(
        coulomb,
        "friction_coulomb = [2.0, 2.0, -1.0, 2.0, 2.0, 2.0, 2.0, -4.0]",
    );
    let line_of = |needle: &str| broken[..broken.find(needle).unwrap()].matches('\n').count() + 1;
    let kt = format!(
        "broken.toml:{}:1: key `motors.slider.kt`",
        line_of("kt = -0.562")
    );
    let row = line_of("-1.0, 2.0");
    let first = format!("broken.toml:{row}:31: key `disturbance.friction_coulomb[2]`");
    let last = format!("broken.toml:{row}:57: key `disturbance.friction_coulomb[7]`");
    std::fs::write(dir.path().join("broken.toml"), &broken).unwrap();
    std::fs::write(&gw, with_mechanism(&shipped_text(), "broken.toml")).unwrap();
    let e = Config::load(&gw).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("{}: 3 invalid setting(s)", gw.display())),
        "{e}"
    );
    assert!(
        e.contains("key `model.mechanism`: invalid mechanism: "),
        "{e}"
    );
    for line in [&kt, &first, &last] {
        assert!(e.contains(line.as_str()), "{line} not in {e}");
    }
    // A schema error of the mechanism file is located the same way.
    let schema = mechanism_with("kt = 0.562", "kt = \"strong\"\nkt_max = 1.0");
    std::fs::write(dir.path().join("schema.toml"), &schema).unwrap();
    std::fs::write(&gw, with_mechanism(&shipped_text(), "schema.toml")).unwrap();
    let e = Config::load(&gw).unwrap_err().to_string();
    let at = |needle: &str| schema[..schema.find(needle).unwrap()].matches('\n').count() + 1;
    assert!(
        e.contains(&format!(
            "schema.toml:{}:6: key `motors.slider.kt`: invalid type",
            at("\"strong\"")
        )),
        "{e}"
    );
    assert!(
        e.contains(&format!(
            "schema.toml:{}:1: key `motors.slider.kt_max`: unknown field",
            at("kt_max")
        )),
        "{e}"
    );
    std::fs::write(&gw, with_mechanism(&shipped_text(), "broken.toml")).unwrap();
    let unknown = with_mechanism(&shipped_text(), "hcm.toml").replacen(
        "\n[model]\n",
        "\n[model]\nmechanisms = 1\n",
        1,
    );
    let e = error_of(&unknown);
    assert!(e.contains("key `model.mechanisms`: unknown field"), "{e}");
    // Text parsed without the file system cannot stand in for the file.
    let e = error_of(&with_mechanism(&shipped_text(), "machine/hcm.toml"));
    assert!(
        e.contains("key `model.mechanism`: the mechanism file was not read"),
        "{e}"
    );

    // check-config reports it the same way.
    let out = Command::new(env!("CARGO_BIN_EXE_hcm-gateway"))
        .arg("check-config")
        .arg(&gw)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    for line in [&kt, &first, &last] {
        assert!(err.contains(line.as_str()), "{line} not in {err}");
    }
}

/// The approach limits default from max_speed and are range-checked.
#[test]
fn approach_limits_default_and_are_checked() {
    let c = Config::load(&shipped()).unwrap();
    assert_eq!(c.axes[0].approach_speed(), 0.05);
    assert_eq!(c.axes[4].approach_acceleration(), 0.75);
    let text = shipped_text()
        .replacen("approach_speed = 0.05\n", "", 1)
        .replacen("approach_acceleration = 0.1\n", "", 1);
    let c = Config::parse(&text, Path::new("t.toml")).unwrap();
    assert_eq!(c.axes[0].approach_speed, None);
    assert_eq!(c.axes[0].approach_speed(), 0.2 / 4.0);
    assert_eq!(c.axes[0].approach_acceleration(), 0.1);
    let bad = shipped_text()
        .replacen("approach_speed = 0.05", "approach_speed = 0.3", 1)
        .replacen(
            "approach_acceleration = 0.25",
            "approach_acceleration = -1.0",
            1,
        );
    let e = error_of(&bad);
    assert!(
        e.contains(
            "key `axes[0].approach_speed`: must be > 0 and at most max_speed (0.2), got 0.3"
        ),
        "{e}"
    );
    assert!(
        e.contains("key `axes[6].approach_acceleration`: must be a finite number > 0, got -1"),
        "{e}"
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

/// The configured travel lies between the mechanism's limit switches.
#[test]
fn travel_beyond_the_limit_switches_is_refused() {
    let text = shipped_text()
        .replacen("position_min = -0.1", "position_min = -0.15", 1)
        .replacen("position_max = 3.45", "position_max = 3.5", 1);
    let e = error_of(&text);
    assert!(
        e.contains("key `axes[0].position_min`: -0.15 is beyond the − limit switch at -0.1 (the shipped config/hcm.toml: limits.lower[0])"),
        "{e}"
    );
    assert!(
        e.contains("key `axes[4].position_max`: 3.5 is beyond the + limit switch at 3.45"),
        "{e}"
    );
    // Inside them is fine.
    let inside = shipped_text().replacen("position_max = 0.2", "position_max = 0.15", 1);
    Config::parse(&inside, Path::new("t.toml")).unwrap();
}

/// `[estimator] bandwidth`: absent, the default 400 rad/s; given, it must be
/// positive, finite and below the Nyquist rate π·`rt.rate_hz`, and errors
/// name the file, the key and the rule.
#[test]
fn estimator_bandwidth_is_configured_and_validated_against_the_rate() {
    use hcm_gateway::control::EstimatorConfig;
    let shipped = Config::load(&shipped()).unwrap();
    assert_eq!(shipped.estimator.bandwidth, None);
    assert_eq!(shipped.estimator().bandwidth, 400.0);
    let text = shipped_text();
    let at_500 = text.replace("rate_hz = 1000 ", "rate_hz = 500 ");
    assert_ne!(at_500, text);
    let c = Config::parse(&at_500, Path::new("t.toml")).unwrap();
    assert_eq!(c.estimator(), EstimatorConfig::default());
    let with = |text: &str, bandwidth: &str| {
        text.replace("# bandwidth = 400.0 ", &format!("bandwidth = {bandwidth} "))
    };
    assert_ne!(with(&text, "650.0"), text);
    let c = Config::parse(&with(&at_500, "650.0"), Path::new("t.toml")).unwrap();
    assert_eq!(c.estimator(), EstimatorConfig { bandwidth: 650.0 });

    for bad in ["0.0", "-400.0", "nan", "inf", "3141.6"] {
        let e = error_of(&with(&text, bad));
        assert!(
            e.starts_with("test.toml: 1 invalid setting(s)")
                && e.contains("key `estimator.bandwidth`: must be a finite number of rad/s > 0 and below the Nyquist rate π·rt.rate_hz = 3141.6 rad/s (rt.rate_hz = 1000)")
                && e.contains("leave it out for the default (400 rad/s)"),
            "{bad}: {e}"
        );
    }
    // Just below π·rate is accepted; at 500 Hz the limit halves.
    assert!(Config::parse(&with(&text, "3141.5"), Path::new("t.toml")).is_ok());
    let e = error_of(&with(&at_500, "1600.0"));
    assert!(
        e.contains("key `estimator.bandwidth`") && e.contains("= 1570.8 rad/s (rt.rate_hz = 500)"),
        "{e}"
    );
    // Absent, the default must fit the rate too: at 110 Hz π·rate = 345.6.
    let at_110 = text
        .replace("rate_hz = 1000 ", "rate_hz = 110 ")
        .replace("telemetry_max_hz = 200.0", "telemetry_max_hz = 100.0");
    let e = error_of(&at_110);
    assert!(
        e.contains("key `estimator.bandwidth`: absent, the default 400 rad/s is not below the Nyquist rate π·rt.rate_hz = 345.6 rad/s (rt.rate_hz = 110)"),
        "{e}"
    );
    if let Err(e) = Config::parse(&with(&at_110, "200.0"), Path::new("t.toml")) {
        panic!("110 Hz with 200 rad/s: {e}");
    }
    let e = error_of(&text.replace("[estimator]", "[estimator]\nbandwith = 400.0"));
    assert!(e.starts_with("test.toml: 1 schema error(s)"), "{e}");
    assert!(e.contains(": key `estimator.bandwith`"), "{e}");
    assert!(e.contains("unknown field"), "{e}");
    let e = error_of(&with(&text, "\"fast\""));
    assert!(e.starts_with("test.toml: 1 schema error(s)"), "{e}");
    assert!(e.contains(": key `estimator.bandwidth`"), "{e}");
}

/// The configured bandwidth reaches the estimator `simulate --gateway-config`
/// runs (the daemon's path, `MechanismController` built from
/// `Config::estimator`, is shown in `tests/wheel_antiphase.rs`): the file's
/// 150 rad/s gives the run of `--estimator-bandwidth 150`, not the
/// default's.
#[test]
fn the_configured_estimator_bandwidth_is_the_one_simulated() {
    use hcm_gateway::commands::simulate::{execute, CaseArg, LawArg, ResistiveArg, SimulateArgs};
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let run = |gateway_config: Option<PathBuf>, estimator_bandwidth: Option<f64>| {
        let text = execute(&SimulateArgs {
            case: CaseArg::Two,
            controller: Some(LawArg::AbsmcNdo),
            out: None,
            json: true,
            config: None,
            trajectory: None,
            duration: Some(0.3),
            estimator_bandwidth,
            resistive_term: ResistiveArg::Damped,
            delta_initial: 0.0,
            boundary_layer: None,
            deviation_seed: None,
            current_noise: None,
            noise_seed: 1,
            link_delay: 0.0,
            d2_reading: hcm_gateway::commands::simulate::D2Arg::Volts,
            lead_in: None,
            gateway_config,
        })
        .unwrap();
        serde_json::from_str::<serde_json::Value>(&text).unwrap()["rmse"].clone()
    };
    let dir = tempfile::tempdir().unwrap();
    let text = shipped_text()
        .replace(
            "dip = \"trajectory-dip.toml\"",
            &format!(
                "dip = \"{}\"",
                root.join("config/trajectory-dip.toml").display()
            ),
        )
        .replace("# bandwidth = 400.0 ", "bandwidth = 150.0 ");
    let file = dir.path().join("gw.toml");
    std::fs::write(&file, &text).unwrap();
    let configured = run(Some(file), None);
    assert_eq!(configured, run(None, Some(150.0)));
    assert_ne!(configured, run(None, None));
}

/// The bounds on run-time gain changes must admit the configured gains: a
/// configured δ̂(0) above `safety.gain_limits.delta_initial_max` is refused.
#[test]
fn gain_limits_must_admit_the_configured_gains() {
    let mut c = Config::load(&shipped()).unwrap();
    c.controller.absmc.delta_initial = 80.0;
    let e = c.validate(Path::new("x.toml")).unwrap_err().to_string();
    assert!(
        e.contains("key `controller.absmc.delta_initial`: 80 A/s is above safety.gain_limits.delta_initial_max (50 A/s)"),
        "{e}"
    );
    c.safety.gain_limits.delta_initial_max = 100.0;
    c.validate(Path::new("x.toml")).unwrap();
}

/// ABSMC+NDO2 is selected by `kind`, its gains live under
/// `[controller.absmc_ndo2]`, and broken ones are named with their key.
#[test]
fn absmc_ndo2_is_configured_and_its_errors_name_the_key() {
    let text = shipped_text().replace("kind = \"absmc-ndo\"", "kind = \"absmc-ndo2\"");
    let c = Config::parse(&text, Path::new("t.toml")).unwrap();
    assert_eq!(c.controller.kind, ControllerKind::AbsmcNdo2);
    assert_eq!(c.controller.absmc_ndo2.observer.p2.0[0], 150.0);
    assert_eq!(c.controller.absmc_ndo2.observer.p3.0[4], 120.0);
    let built = shipped_controllers(&c.controller);
    assert_eq!(built.hcm.config().gains.name(), "absmc-ndo2");
    assert_eq!(built.travel[0].config().gains.name(), "absmc-ndo2");

    let bad = text
        .replace(
            "p3 = [150.0, 150.0, 150.0, 150.0, 120.0, 120.0]\n\n# Issue 15's",
            "p3 = [150.0, 150.0, 150.0, 150.0, 120.0, 0.0]\n\n# Issue 15's",
        )
        .replace(
            "output_delay_periods = \"link\"",
            "output_delay_periods = -1.0",
        );
    let e = error_of(&bad);
    assert!(
        e.contains(
            "key `controller.absmc_ndo2.observer.p3[5]`: gain must be a finite number > 0, got 0"
        ),
        "{e}"
    );
    let e = error_of(&text.replace(
        "output_delay_periods = \"link\"",
        "output_delay_periods = -1.0",
    ));
    assert!(
        e.contains(
            "key `controller.absmc_ndo2.output_delay_periods`: must be a finite number ≥ 0, got -1"
        ),
        "{e}"
    );
    // The shipped "link", a number, and a word that is neither.
    assert_eq!(
        c.controller.absmc_ndo2.output_delay_periods,
        hcm_gateway::control::OutputDelay::Link
    );
    let one = text.replace(
        "output_delay_periods = \"link\"",
        "output_delay_periods = 1",
    );
    assert_eq!(
        Config::parse(&one, Path::new("t.toml"))
            .unwrap()
            .controller
            .absmc_ndo2
            .output_delay_periods,
        hcm_gateway::control::OutputDelay::Periods(1.0)
    );
    let e = error_of(&text.replace(
        "output_delay_periods = \"link\"",
        "output_delay_periods = \"auto\"",
    ));
    assert!(
        e.contains("controller.absmc_ndo2.output_delay_periods")
            && e.contains("\"link\" or a number"),
        "{e}"
    );
    let e = error_of(&text.replace("output_delay_periods = \"link\"", "output_delay = \"link\""));
    assert!(e.contains("controller.absmc_ndo2"), "{e}");
    assert!(e.contains("unknown field `output_delay`"), "{e}");
}

#[test]
fn slots_are_checked_and_located() {
    let text = shipped_text()
        .replace("dpram_plc = 0 ", "dpram_plc = 1 ")
        .replace("p_base = 1000 ", "p_base = 8180 ")
        .replace("# global_mvar_base = 190", "global_mvar_base = 160");
    let e = error_of(&text);
    let at = |needle: &str| {
        let (line, column) = line_column(&text, needle);
        format!("test.toml:{line}:{column}: key ")
    };
    assert!(
        e.contains(&format!(
            "{}`umac.slots.dpram_plc`: must differ from umac.slots.watchdog_plc",
            at("dpram_plc = 1")
        )),
        "{e}"
    );
    assert!(
        e.contains(&format!(
            "{}`umac.slots.p_base`: must be in 0..=8172, got 8180",
            at("p_base = 8180")
        )),
        "{e}"
    );
    assert!(
        e.contains(&format!("{}`umac.slots.global_mvar_base`: its M-variables M160..M166 overlap M160, one of axes[0]'s", at("global_mvar_base = 160"))),
        "{e}"
    );
    let text = shipped_text().replace("watchdog_plc = 1 ", "watchdog_plc = 32 ");
    assert!(error_of(&text).contains("`umac.slots.watchdog_plc`: must be in 0..=31, got 32"));
}

/// `[opcua]`: policy None only on a loopback endpoint; a secured endpoint
/// needs Sign&Encrypt and an accounts file; each error at its key.
#[test]
fn opcua_security_rules_are_located() {
    let text = shipped_text().replace(
        "endpoint = \"opc.tcp://127.0.0.1:4840/\"",
        "endpoint = \"opc.tcp://10.40.0.7:4840/\"",
    );
    let e = error_of(&text);
    let (line, column) = line_column(&text, "security_policy = \"none\"");
    assert!(
        e.contains(&format!(
            "test.toml:{line}:{column}: key `opcua.security_policy`: \"none\" is accepted only on a loopback endpoint"
        )),
        "{e}"
    );
    let text = text.replace(
        "security_policy = \"none\"",
        "security_policy = \"basic256sha256\"",
    );
    let e = error_of(&text);
    assert!(
        e.contains("key `opcua.security_mode`: must be \"sign_and_encrypt\""),
        "{e}"
    );
    assert!(
        e.contains("key `opcua.users_file`: a secured endpoint requires"),
        "{e}"
    );
    let text = text
        .replace(
            "security_mode = \"none\"",
            "security_mode = \"sign_and_encrypt\"",
        )
        .replace(
            "# users_file = \"opcua-users\"",
            "users_file = \"opcua-users\"",
        );
    Config::parse(&text, Path::new("test.toml")).expect("a secured endpoint is accepted");
    let e = error_of(&shipped_text().replace("update_rate_hz = 10.0", "update_rate_hz = 0.0"));
    assert!(
        e.contains("key `opcua.update_rate_hz`: must be in 0.1..=50, got 0"),
        "{e}"
    );
    let e = error_of(
        &shipped_text().replace("opc.tcp://127.0.0.1:4840/", "opc.tcp://scada-host:4840/"),
    );
    assert!(
        e.contains("key `opcua.endpoint`: HOST must be an IP address or localhost"),
        "{e}"
    );
    let e = error_of(&shipped_text().replace("allow_stop = false", "allow_start = true"));
    assert!(e.contains("key `opcua.allow_start`"), "{e}");
}
