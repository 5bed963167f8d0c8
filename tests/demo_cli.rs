//! `hcm-gateway demo` as a user runs it: a child process with no
//! configuration, a shortened dip, `--json`. Checks the summary's shape and
//! that the over-the-wire run really tracked (RMSE bounded, loop cycled,
//! trace and figures written).

#[path = "support/figure_files.rs"]
mod figure_files;

use std::process::Command;

use serde_json::Value;

/// Runs the demo in `dir` (an empty directory: nothing on disk may be
/// needed). A run that ends in a fault the daemon reports with a hold-off
/// of its loop (this VM stalls for up to 57 ms, docs/performance.md) is
/// repeated, at most twice, and said; any other failure is final.
fn run_demo(dir: &std::path::Path) -> (std::process::Output, String) {
    let mut attempt = 1;
    loop {
        let out = Command::new(env!("CARGO_BIN_EXE_hcm-gateway"))
            .args(["demo", "--json", "--duration", "2", "--out"])
            .arg(dir)
            .current_dir(dir)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        let held_off = stderr.lines().find(|l| {
            l.trim_start().starts_with("fault:") && l.contains("after the loop was held off")
        });
        match held_off {
            Some(line) if !out.status.success() && attempt < 3 => {
                eprintln!("demo attempt {attempt} ended in a fault after a hold-off of the loop, repeating: {line}");
                attempt += 1;
            }
            _ => return (out, stderr),
        }
    }
}

#[test]
fn demo_runs_a_short_dip_against_its_own_sim_umac_and_prints_json() {
    let dir = tempfile::tempdir().unwrap();
    let (out, stderr) = run_demo(dir.path());
    assert!(out.status.success(), "demo failed: {stderr}");
    assert!(
        stderr.contains("t =   1.0 s  running"),
        "no progress line: {stderr}"
    );
    let summary: Value = serde_json::from_slice(&out.stdout).unwrap();
    // Bursts of a desktop's or VM's latency are tolerated (shipped: 5).
    assert_eq!(summary["overrun_streak_limit"], 25, "{summary}");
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
