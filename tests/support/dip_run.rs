//! Runs the demo session's dip to its end through the operator core:
//! `run`, then `status` polled until the machine holds again with no
//! trajectory; any fault on the way fails the test.

#![allow(dead_code)]

use std::time::{Duration, Instant};

use hcm_gateway::commands::demo::DemoSession;
use hcm_gateway::operator::Call;
use serde_json::Value;

/// Starts the dip and waits (up to `within`) until it has ended; returns
/// the final status and the wall time from `run`.
pub async fn run_dip(session: &DemoSession, within: Duration) -> (Value, Duration) {
    let started = Instant::now();
    let r = session
        .call(
            "run",
            Call::Run {
                trajectory: "dip".into(),
            },
        )
        .await
        .unwrap();
    assert_eq!(r["state"], "running", "{r}");
    loop {
        let s = session.call("status", Call::Status).await.unwrap();
        assert!(s["fault"].is_null(), "fault during the dip: {s}");
        if s["state"] == "enabled" && s["trajectory"].is_null() {
            return (s, started.elapsed());
        }
        assert!(started.elapsed() < within, "the dip did not end: {s}");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}
