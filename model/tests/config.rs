//! Loading `config/hcm.toml`: the shipped file is valid and matches the
//! paper's tables; errors name the file and the key.

use hcm_model::config::SHIPPED_HCM_TOML;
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
        (10_000.0, 1_000.0)
    );
    assert_eq!(c.disturbance.friction_coulomb, [2.0; 8]);
    assert_eq!(c.disturbance.fluid_amplitude, 100.0);
}

#[test]
fn shipped_file_on_disk_matches_the_embedded_one() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/hcm.toml");
    assert_eq!(HcmConfig::from_file(path).unwrap(), HcmConfig::shipped());
}

#[test]
fn unknown_key_is_named() {
    let text = SHIPPED_HCM_TOML.replace("m_p = 25.0", "m_p = 25.0\nm_payload = 3.0");
    match parse(&text) {
        Err(ConfigError::Parse { file, key, message }) => {
            assert_eq!(file, "test-hcm.toml");
            assert_eq!(key, "mechanism.m_payload");
            assert!(message.contains("unknown field"), "{message}");
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
    let err = parse(&text).unwrap_err().to_string();
    assert!(
        err.starts_with("test-hcm.toml: key `mechanism.m_payload`"),
        "{err}"
    );
}

#[test]
fn wrong_type_is_named() {
    let text = SHIPPED_HCM_TOML.replacen("kt = 0.959", "kt = \"fast\"", 1);
    match parse(&text) {
        Err(ConfigError::Parse { key, message, .. }) => {
            assert_eq!(key, "motors.wheel.kt");
            assert!(message.contains("invalid type"), "{message}");
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
    let short_array = SHIPPED_HCM_TOML.replace(
        "friction_coulomb = [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]",
        "friction_coulomb = [2.0, 2.0]",
    );
    match parse(&short_array) {
        Err(ConfigError::Parse { key, .. }) => assert_eq!(key, "disturbance.friction_coulomb"),
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn missing_key_is_named() {
    let text = SHIPPED_HCM_TOML.replace("gravity = 9.81", "");
    match parse(&text) {
        Err(ConfigError::Parse { key, message, .. }) => {
            assert_eq!(key, "added");
            assert!(message.contains("gravity"), "{message}");
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn syntax_error_is_reported_with_the_file() {
    match parse("[mechanism\nm_p = 1") {
        Err(ConfigError::Parse { file, .. }) => assert_eq!(file, "test-hcm.toml"),
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn impossible_values_are_named() {
    let cases = [
        ("m_l2 = 10.0", "m_l2 = -1.0", "mechanism.m_l2"),
        ("deviation = 0.1", "deviation = 1.5", "plant.deviation"),
        (
            "plant_rate_hz = 10000.0",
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
        match parse(&text) {
            Err(ConfigError::Invalid { key: k, file, .. }) => {
                assert_eq!(k, key);
                assert_eq!(file, "test-hcm.toml");
            }
            other => panic!("{to}: expected a validation error naming {key}, got {other:?}"),
        }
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
