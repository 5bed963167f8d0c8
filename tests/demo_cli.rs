//! `hcm-gateway demo` as a user runs it: a child process with no
//! configuration, a shortened dip, `--json`; in lockstep timing
//! (`--lockstep`, hidden), so the run is the same whatever else the host is
//! doing. Checks the summary's shape and that the over-the-wire run really
//! tracked (RMSE bounded, loop cycled, trace and figures written).

#[path = "support/figure_files.rs"]
mod figure_files;

use std::process::Command;

use hcm_gateway::config::Config;
use serde_json::Value;

#[test]
fn demo_runs_a_short_dip_against_its_own_sim_umac_and_prints_json() {
    let dir = tempfile::tempdir().unwrap();
    // In an empty directory: nothing on disk may be needed.
    let out = Command::new(env!("CARGO_BIN_EXE_hcm-gateway"))
        .args(["demo", "--lockstep", "--json", "--duration", "2", "--out"])
        .arg(dir.path())
        .current_dir(dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "demo failed: {stderr}");
    // A progress line per second of the run's loop time, from the
    // telemetry the pump thread forwards every 2 ms of wall time: in
    // lockstep (about 6× real time here, slower under load) a line in the
    // run's second second needs one forwarded frame in 170 ms of wall
    // time, a pause of the pump 80 times its period.
    let progress: Vec<f64> = stderr
        .lines()
        .filter_map(|l| l.trim_start().strip_prefix("t ="))
        .filter(|l| l.contains("running"))
        .filter_map(|l| l.trim_start().split(' ').next()?.parse().ok())
        .collect();
    assert!(
        progress.iter().any(|t| (1.0..2.0).contains(t)),
        "no progress line after 1 s: {stderr}"
    );
    let summary: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["rt_timing"], "lockstep", "{summary}");
    assert_eq!(summary["controller"], "ABSMC+NDO2", "{summary}");
    assert_eq!(summary["cyclic_mode"], "ascii", "{summary}");
    assert_eq!(summary["rate_hz"], 1000, "{summary}");
    // Lockstep runs with the shipped limit (the realtime demo's tolerance
    // is a statement about hosts, not something this run could exercise).
    let shipped = Config::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml"),
    )
    .unwrap();
    assert_eq!(
        summary["overrun_streak_limit"], shipped.safety.overrun_streak_limit,
        "{summary}"
    );
    let rmse = summary["rmse"].as_object().unwrap();
    assert_eq!(rmse.len(), 8, "{summary}");
    for (axis, r) in rmse {
        let r = r.as_f64().unwrap();
        // Sliders and travel in m, wheels in rad: all far inside their
        // following-error limits (5 mm, 0.05 rad, 20 mm) when tracking.
        assert!(r > 0.0 && r < 0.01, "{axis}: RMSE {r}");
    }
    let peak = summary["peak_voltage"].as_object().unwrap();
    assert_eq!(peak.len(), 8, "{summary}");
    for (axis, v) in peak {
        let v = v.as_f64().unwrap();
        assert!(v > 0.0 && v <= 10.0, "{axis}: peak DAC {v} V");
    }
    let timing = &summary["timing"];
    // Every cycle of the 2 s dip at 1 kHz, each exchanged once, none
    // overrun (a lockstep loop cannot be late).
    assert_eq!(summary["samples"], 2000, "{summary}");
    assert_eq!(summary["missing_samples"], 0, "{summary}");
    assert!(
        timing["exchange"]["count"].as_u64().unwrap() >= 2000,
        "{timing}"
    );
    assert_eq!(timing["overruns"], 0, "{timing}");
    assert_eq!(summary["faults"], Value::Array(vec![]), "{summary}");
    assert_eq!(summary["final_state"], "enabled", "{summary}");
    let csv = std::fs::read_to_string(dir.path().join("demo-trace.csv")).unwrap();
    assert!(csv.starts_with("t,q_l1,"), "{}", &csv[..40.min(csv.len())]);
    assert_eq!(csv.lines().count(), 2001, "a header and a line per cycle");
    figure_files::assert_written(
        dir.path(),
        "demo",
        &["tracking-error", "voltage", "overview"],
    );
}

#[test]
fn demo_refuses_a_nonsense_duration() {
    let out = Command::new(env!("CARGO_BIN_EXE_hcm-gateway"))
        .args(["demo", "--duration", "0", "--out", "/nonexistent/never"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--duration must be a positive number"),
        "{stderr}"
    );
}
