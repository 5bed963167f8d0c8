//! Bad numbers in the configuration files never panic: every numeric value
//! of the shipped files, replaced by NaN, ±∞, a negative, zero or a huge
//! number, either loads into a model that runs or is refused with an error
//! naming the file.

use hcm_model::config::SHIPPED_HCM_TOML;
use hcm_model::trajectory::SHIPPED_TRAJECTORY_TOML;
use hcm_model::{ConfigError, HcmConfig, Plant, PlantOptions, Trajectory, AXES};

const REPLACEMENTS: [&str; 6] = ["nan", "inf", "-inf", "-1.0", "0.0", "1e300"];

/// Byte ranges of the numeric literals on the value side of `key = value` lines.
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut offset = 0;
    for line in text.split_inclusive('\n') {
        let code = line.split('#').next().unwrap_or("");
        if let Some(eq) = code.find('=') {
            let bytes = code.as_bytes();
            let mut i = eq + 1;
            while i < code.len() {
                let c = bytes[i];
                if c.is_ascii_digit()
                    || (c == b'-' && i + 1 < code.len() && bytes[i + 1].is_ascii_digit())
                {
                    let start = i;
                    i += 1;
                    while i < code.len()
                        && (bytes[i].is_ascii_alphanumeric() || b".-+".contains(&bytes[i]))
                    {
                        i += 1;
                    }
                    out.push((offset + start, offset + i));
                } else {
                    i += 1;
                }
            }
        }
        offset += line.len();
    }
    out
}

fn refused_with_file(e: &ConfigError, file: &str) -> bool {
    e.to_string().starts_with(file)
}

#[test]
fn bad_numbers_in_the_parameter_file_never_panic() {
    let spots = numbers(SHIPPED_HCM_TOML);
    assert!(spots.len() > 80, "found {} numbers", spots.len());
    let (mut loaded, mut refused) = (0, 0);
    for (start, end) in spots {
        for replacement in REPLACEMENTS {
            let text = format!(
                "{}{}{}",
                &SHIPPED_HCM_TOML[..start],
                replacement,
                &SHIPPED_HCM_TOML[end..]
            );
            match HcmConfig::from_toml_str(&text, "mutated.toml") {
                Ok(config) => {
                    loaded += 1;
                    let mut plant = Plant::new(&config, PlantOptions::case2(&config));
                    plant.advance(&[1.0; AXES], 0.0, 1e-3);
                    let _ = plant.applied_disturbances();
                }
                Err(e) => {
                    refused += 1;
                    assert!(refused_with_file(&e, "mutated.toml"), "{e}");
                }
            }
        }
    }
    assert!(
        loaded > 0 && refused > 0,
        "loaded {loaded}, refused {refused}"
    );
}

#[test]
fn bad_numbers_in_the_trajectory_file_never_panic() {
    let config = HcmConfig::shipped();
    let (mut loaded, mut refused) = (0, 0);
    for (start, end) in numbers(SHIPPED_TRAJECTORY_TOML) {
        for replacement in REPLACEMENTS {
            let text = format!(
                "{}{}{}",
                &SHIPPED_TRAJECTORY_TOML[..start],
                replacement,
                &SHIPPED_TRAJECTORY_TOML[end..]
            );
            match Trajectory::from_toml_str(&text, "mutated-dip.toml", &config) {
                Ok(trajectory) => {
                    loaded += 1;
                    for k in 0..=100 {
                        let d = trajectory.eval(trajectory.duration() * k as f64 / 100.0);
                        assert!(
                            d.q.iter().chain(d.qddd.iter()).all(|v| v.is_finite()),
                            "{text}"
                        );
                    }
                }
                Err(e) => {
                    refused += 1;
                    assert!(refused_with_file(&e, "mutated-dip.toml"), "{e}");
                }
            }
        }
    }
    assert!(
        loaded > 0 && refused > 0,
        "loaded {loaded}, refused {refused}"
    );
}
