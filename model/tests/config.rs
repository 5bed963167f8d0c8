//! Loading `config/hcm.toml`: the shipped file is valid and matches the
//! paper's tables; errors name the file and the key.

use hcm_model::config::SHIPPED_HCM_TOML;
use hcm_model::located::{KeyError, Location};
use hcm_model::{ConfigError, HcmConfig};

fn parse(text: &str) -> Result<HcmConfig, ConfigError> {
    HcmConfig::from_toml_str(text, "test-hcm.toml")
}

#[test]
fn shipped_file_holds_tables_1_and_2() {
    let c = HcmConfig::shipped();
    let m = &c.mechanism;
    assert_eq!(
        (m.m_p, m.m_l1, m.m_l2, m.m_l3, m.m_l4),
        (25.0, 10.0, 10.0, 10.0, 25.0)
    );
    assert_eq!((m.m1, m.m2, m.m_a, m.m_b), (5.0, 5.0, 1.5, 1.5));
    assert_eq!(
        (m.a, m.b, m.c, m.r_l3, m.r1, m.r2),
        (0.58, 0.23, 0.2, 0.03, 0.06, 0.03)
    );
    assert_eq!((m.L1, m.L5, m.theta_deg), (0.495, 0.6, 90.0));
    let s = &c.motors.slider;
    let w = &c.motors.wheel;
    assert_eq!(
        (s.kt, s.inductance, s.resistance, s.ke),
        (0.562, 2.87e-3, 1.638, 0.0937)
    );
    assert_eq!(
        (w.kt, w.inductance, w.resistance, w.ke, w.n),
        (0.959, 3.506e-3, 0.655, 0.16, 20.0)
    );
    assert!((s.n - 200.0 * std::f64::consts::PI).abs() < 1e-12);
    assert_eq!(c.plant.deviation, 0.1);
    assert_eq!(
        (c.plant.plant_rate_hz, c.plant.control_rate_hz),
        (2_000.0, 1_000.0)
    );
    assert_eq!(c.disturbance.friction_coulomb, [2.0; 8]);
    assert_eq!(c.disturbance.fluid_amplitude, 100.0);
}

#[test]
fn shipped_file_on_disk_matches_the_embedded_one() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/hcm.toml");
    assert_eq!(HcmConfig::from_file(path).unwrap(), HcmConfig::shipped());
}

/// Every error of `text`, each located.
fn errors(text: &str) -> Vec<KeyError> {
    match parse(text) {
        Err(ConfigError::Located { file, errors }) => {
            assert_eq!(file, "test-hcm.toml");
            errors
        }
        other => panic!("expected located errors, got {other:?}"),
    }
}

/// The one error of `text`.
fn only(text: &str) -> KeyError {
    let errors = errors(text);
    assert_eq!(errors.len(), 1, "{errors:#?}");
    errors.into_iter().next().unwrap_or_else(|| unreachable!())
}

/// The 1-based line of the first occurrence of `needle` in `text`.
fn line_of(text: &str, needle: &str) -> usize {
    let at = text
        .find(needle)
        .unwrap_or_else(|| panic!("{needle} not in the text"));
    text[..at].matches('\n').count() + 1
}

#[test]
fn unknown_key_is_named() {
    let text = SHIPPED_HCM_TOML.replace("m_p = 25.0", "m_p = 25.0\nm_payload = 3.0");
    let e = only(&text);
    assert_eq!(e.key, "mechanism.m_payload");
    assert!(e.message.contains("unknown field"), "{}", e.message);
    let line = line_of(&text, "m_payload");
    assert_eq!(e.at, Some(Location { line, column: 1 }));
    let err = parse(&text).unwrap_err().to_string();
    assert!(
        err.starts_with(&format!(
            "test-hcm.toml:{line}:1: key `mechanism.m_payload`"
        )),
        "{err}"
    );
}

#[test]
fn wrong_type_is_named() {
    let text = SHIPPED_HCM_TOML.replacen("kt = 0.959", "kt = \"fast\"", 1);
    let e = only(&text);
    assert_eq!(e.key, "motors.wheel.kt");
    assert!(e.message.contains("invalid type"), "{}", e.message);
    assert_eq!(e.at.map(|at| at.line), Some(line_of(&text, "\"fast\"")));
    let short_array = SHIPPED_HCM_TOML.replace(
        "friction_coulomb = [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]",
        "friction_coulomb = [2.0, 2.0]",
    );
    assert_eq!(only(&short_array).key, "disturbance.friction_coulomb");
}

#[test]
fn missing_key_is_named() {
    let text = SHIPPED_HCM_TOML.replace("gravity = 9.81", "");
    let e = only(&text);
    assert_eq!(e.key, "added");
    assert!(e.message.contains("gravity"), "{}", e.message);
    assert_eq!(e.at.map(|at| at.line), Some(line_of(&text, "[added]")));
}

#[test]
fn syntax_error_is_reported_with_the_file_and_line() {
    let e = only("[mechanism]\nm_p = 1\n[added\n");
    assert_eq!(e.key, "");
    assert_eq!(e.at.map(|at| at.line), Some(3));
    assert!(e.message.contains("TOML syntax error"), "{}", e.message);
}

/// Schema errors in different sections and array elements, all at once,
/// each with its line and column.
#[test]
fn every_schema_error_is_reported_with_its_position() {
    let text = SHIPPED_HCM_TOML
        .replacen("m_p = 25.0", "m_p = \"heavy\"", 1)
        .replacen("kt = 0.959", "kt = 0.959\nspeed = 1", 1)
        .replace(
            "friction_coulomb = [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]",
            "friction_coulomb = [2.0, \"a\", 2.0, 2.0, 2.0, true, 2.0, 2.0]",
        )
        .replace("deviation = 0.1", "deviation = \"small\"");
    let found: Vec<(String, Option<Location>)> =
        errors(&text).into_iter().map(|e| (e.key, e.at)).collect();
    // The line of `needle`, the column of `within` on it (ASCII).
    let at = |needle: &str, within: &str| {
        let line = line_of(&text, needle);
        let row = text.lines().nth(line - 1).unwrap_or_default();
        row.find(within).map(|c| Location {
            line,
            column: c + 1,
        })
    };
    let coulomb = "friction_coulomb = [2.0, \"a\"";
    assert_eq!(
        found,
        vec![
            (
                "mechanism.m_p".to_string(),
                at("m_p = \"heavy\"", "\"heavy\"")
            ),
            ("motors.wheel.speed".to_string(), at("speed = 1", "speed")),
            (
                "disturbance.friction_coulomb[1]".to_string(),
                at(coulomb, "\"a\"")
            ),
            (
                "disturbance.friction_coulomb[5]".to_string(),
                at(coulomb, "true")
            ),
            (
                "plant.deviation".to_string(),
                at("deviation = \"small\"", "\"small\"")
            ),
        ]
    );
    let shown = parse(&text).unwrap_err().to_string();
    assert!(
        shown.starts_with("test-hcm.toml: 5 errors\n  test-hcm.toml:"),
        "{shown}"
    );
}

/// Broken rules in different sections and array elements, all at once,
/// each located at its key (an array's element at the element).
#[test]
fn every_broken_rule_is_reported_with_its_position() {
    let text = SHIPPED_HCM_TOML
        .replacen("m_l2 = 10.0", "m_l2 = -1.0", 1)
        .replacen("resistance = 1.638", "resistance = 0.0", 1)
        .replace("deviation = 0.1", "deviation = 1.5");
    let coulomb = "friction_coulomb = [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]";
    assert!(text.contains(coulomb));
    let text = text.replace(
        coulomb,
        "friction_coulomb = [2.0, -1.0, 2.0, 2.0, 2.0, 2.0, -3.0, 2.0]",
    );
    let found: Vec<(String, Option<usize>)> = errors(&text)
        .into_iter()
        .map(|e| (e.key, e.at.map(|at| at.line)))
        .collect();
    let line = |needle: &str| Some(line_of(&text, needle));
    for expected in [
        ("mechanism.m_l2".to_string(), line("m_l2 = -1.0")),
        (
            "motors.slider.resistance".to_string(),
            line("resistance = 0.0"),
        ),
        ("plant.deviation".to_string(), line("deviation = 1.5")),
        (
            "disturbance.friction_coulomb[1]".to_string(),
            line("-1.0, 2.0, 2.0, 2.0, 2.0, -3.0"),
        ),
        (
            "disturbance.friction_coulomb[6]".to_string(),
            line("-1.0, 2.0, 2.0, 2.0, 2.0, -3.0"),
        ),
    ] {
        assert!(found.contains(&expected), "{expected:?} not in {found:#?}");
    }
    let e = errors(&text);
    let sixth = e
        .iter()
        .find(|e| e.key == "disturbance.friction_coulomb[6]")
        .and_then(|e| e.at)
        .unwrap();
    let row = text.lines().nth(sixth.line - 1).unwrap();
    assert_eq!(sixth.column, row.find("-3.0").unwrap() + 1);
}

#[test]
fn impossible_values_are_named() {
    let cases = [
        ("m_l2 = 10.0", "m_l2 = -1.0", "mechanism.m_l2"),
        ("deviation = 0.1", "deviation = 1.5", "plant.deviation"),
        (
            "plant_rate_hz = 2000.0",
            "plant_rate_hz = 2500.5",
            "plant.plant_rate_hz",
        ),
        (
            "theta_deg = 90.0",
            "theta_deg = 190.0",
            "mechanism.theta_deg",
        ),
        (
            "resistance = 1.638",
            "resistance = 0.0",
            "motors.slider.resistance",
        ),
        (
            "upper = [0.2, 0.1, 0.2, 0.1, 3.45",
            "upper = [0.2, 0.1, 0.2, 0.4, 3.45",
            "limits.upper[3]",
        ),
    ];
    for (from, to, key) in cases {
        assert!(
            SHIPPED_HCM_TOML.contains(from),
            "test case {from} no longer in the file"
        );
        let text = SHIPPED_HCM_TOML.replacen(from, to, 1);
        let found = errors(&text);
        assert!(
            found.iter().any(|e| e.key == key && e.at.is_some()),
            "{to}: expected a located error naming {key}, got {found:#?}"
        );
    }
}

#[test]
fn unreadable_file_is_named() {
    match HcmConfig::from_file("/nonexistent/hcm.toml") {
        Err(ConfigError::Read { file, .. }) => assert_eq!(file, "/nonexistent/hcm.toml"),
        other => panic!("expected a read error, got {other:?}"),
    }
}

#[test]
fn deviation_follows_the_documented_pattern() {
    let c = HcmConfig::shipped();
    let t = c.deviated(0.1, hcm_model::DeviationPattern::Adverse);
    assert!((t.mechanism.m_p - 27.5).abs() < 1e-12);
    assert!((t.motors.slider.kt - 0.562 * 0.9).abs() < 1e-12);
    assert!((t.motors.wheel.resistance - 0.655 * 1.1).abs() < 1e-12);
    assert_eq!(t.mechanism.L1, c.mechanism.L1, "geometry stays nominal");
    let f = c.deviated(0.1, hcm_model::DeviationPattern::Favourable);
    assert!((f.mechanism.m_p - 22.5).abs() < 1e-12);
}

#[test]
fn seeded_deviation_is_reproducible_and_bounded() {
    use hcm_model::DeviationPattern::Seeded;
    let c = HcmConfig::shipped();
    let a = c.deviated(0.1, Seeded(7));
    assert_eq!(a, c.deviated(0.1, Seeded(7)), "same seed, same machine");
    assert_ne!(
        a,
        c.deviated(0.1, Seeded(8)),
        "another seed, another machine"
    );
    let pairs = [
        (a.mechanism.m_p, c.mechanism.m_p),
        (a.mechanism.m_l4, c.mechanism.m_l4),
        (a.added.tie_stiffness, c.added.tie_stiffness),
        (a.motors.slider.kt, c.motors.slider.kt),
        (a.motors.wheel.resistance, c.motors.wheel.resistance),
        (a.motors.travel.ke, c.motors.travel.ke),
    ];
    let mut signs = (0, 0);
    for (deviated, nominal) in pairs {
        let ratio = deviated / nominal;
        assert!((0.9..=1.1).contains(&ratio), "ratio {ratio} outside ±10 %");
        if ratio > 1.0 {
            signs.0 += 1
        } else {
            signs.1 += 1
        }
    }
    assert!(
        signs.0 > 0 && signs.1 > 0,
        "a draw goes both ways: {signs:?}"
    );
    assert_eq!(a.mechanism.L1, c.mechanism.L1, "geometry stays nominal");
}
