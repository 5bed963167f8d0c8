//! `hcm-gateway demo` as a user runs it: a child process with no
//! configuration, a shortened dip, `--json`. Checks the summary's shape and
//! that the over-the-wire run really tracked (RMSE bounded, loop cycled,
//! trace and figures written).

#[path = "support/figure_files.rs"]
mod figure_files;

use std::process::Command;

use serde_json::Value;

#[test]
fn demo_runs_a_short_dip_against_its_own_sim_umac_and_prints_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_hcm-gateway"))
        .args(["demo", "--json", "--duration", "2", "--out"])
        .arg(dir.path())
        // Run from an empty directory: nothing on disk may be needed.
        .current_dir(dir.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "demo failed: {stderr}");
    assert!(
        stderr.contains("t =   1.0 s  running"),
        "no progress line: {stderr}"
    );
    let summary: Value = serde_json::from_slice(&out.stdout).unwrap();
    let rmse = summary["rmse"].as_object().unwrap();
    assert_eq!(rmse.len(), 8, "{summary}");
    for (axis, r) in rmse {
        let r = r.as_f64().unwrap();
        // Sliders and travel in m, wheels in rad: all far inside their
        // following-error limits (5 mm, 0.05 rad, 20 mm) when tracking.
        assert!(r > 0.0 && r < 0.01, "{axis}: RMSE {r}");
    }
    let timing = &summary["timing"];
    assert!(
        timing["period"]["count"].as_u64().unwrap() > 1000,
        "{timing}"
    );
    assert!(
        timing["wake_latency"]["p50_ns"].as_u64().unwrap() > 0,
        "{timing}"
    );
    assert_eq!(summary["faults"], Value::Array(vec![]), "{summary}");
    assert_eq!(summary["final_state"], "enabled", "{summary}");
    assert!(summary["samples"].as_u64().unwrap() > 300, "{summary}");
    let csv = std::fs::read_to_string(dir.path().join("demo-trace.csv")).unwrap();
    assert!(csv.starts_with("t,q_l1,"), "{}", &csv[..40.min(csv.len())]);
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
