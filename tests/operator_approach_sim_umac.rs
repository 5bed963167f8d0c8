//! `approach` end to end: sim-umac powered on at zero position (not the
//! dip's start), the daemon's gateway with the paper's ABSMC+NDO over
//! loopback TCP. `run dip` is refused there; `approach dip` moves every axis
//! to the dip's start within its approach speed, under the same safety as a
//! trajectory (a `stop` during it comes to rest and holds), ends enabled and
//! holding at the start, and `run dip` is accepted afterwards.

#[path = "support/held_off.rs"]
mod held_off;
#[path = "support/socket_client.rs"]
mod socket_client;

use std::time::{Duration, Instant};

use hcm_gateway::config::{Config, AXES};
use hcm_gateway::daemon::paper::{ModelTrajectory, PaperController};
use hcm_gateway::daemon::{Gateway, Trajectory};
use hcm_gateway::operator::{OperatorServer, ServerSettings, TelemetryFrame};
use serde_json::{json, Value};
use sim_umac::{SimConfig, TimingMode};
use socket_client::Client;

async fn wait_for(c: &mut Client, what: &str, secs: u64, ok: impl Fn(&Value) -> bool) -> Value {
    let end = Instant::now() + Duration::from_secs(secs);
    loop {
        let s = status(c).await;
        if ok(&s) {
            return s;
        }
        assert!(Instant::now() < end, "timed out waiting for {what}: {s}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// `status`, noted for [`held_off::repeat_after_hold_offs`].
async fn status(c: &mut Client) -> Value {
    let s = c.ok("status", json!({})).await;
    held_off::note_status(&s);
    s
}

fn positions(s: &Value) -> [f64; AXES] {
    std::array::from_fn(|a| s["position"][a].as_f64().unwrap())
}

#[test]
fn approach_brings_the_machine_to_the_start_and_run_is_accepted() {
    held_off::block_on_repeating("approach", 3, approach_once);
}

async fn approach_once() {
    let mut sim_config = SimConfig::shipped();
    assert_eq!(sim_config.file.plant.initial_position, [0.0; AXES]);
    sim_config.file.server.listen = "127.0.0.1:0".parse().unwrap();
    sim_config.file.timing.mode = TimingMode::Realtime;
    // Below the loop (80), above the load sharing the machine, as a UMAC.
    sim_config.file.timing.fifo_priority = Some(70);
    let sim = sim_umac::spawn(sim_config).unwrap();

    let dir = tempfile::tempdir().unwrap();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml");
    let mut config = Config::load(&path).unwrap();
    config.umac.address = sim.local_addr().to_string();
    config.umac.reconnect_backoff_initial_ms = 10;
    config.rt.mlockall = false;
    // The simulator shares this 2-core machine (and its compile jobs) with
    // the loop: the reply may take 90 % of the period, and late replies in
    // a row (up to 50 ms) are not the point of this test. The shipped
    // 1 kHz: at 500 Hz the law holds the wheels in a period-2 limit cycle
    // (control.md, "What was left at 500 Hz").
    config.rt.rate_hz = 1000;
    config.umac.exchange_deadline_us = 900;
    config.umac.missed_cycle_limit = 50;
    config.safety.overrun_streak_limit = 50;
    // sim-umac's realtime plant catches up in bursts when its thread is
    // starved (the whole workspace's tests run beside it), which reads as an
    // encoder jump at motion speed; that check has its own tests.
    config.safety.encoder_jump_factor = 20.0;
    config.operator.socket_path = dir.path().join("gw.sock");
    // Twice the shipped approach speed, to keep the test short.
    for a in &mut config.axes {
        a.approach_speed = Some(a.max_speed / 2.0);
        a.approach_acceleration = Some(a.max_speed);
    }
    config.validate(&path).unwrap();
    let hcm = config.mechanism().clone();
    let dip = hcm_model::Trajectory::from_file(&config.trajectories["dip"], &hcm).unwrap();
    let dip = ModelTrajectory(dip);
    let start = dip.sample(0.0).position;
    let controller = PaperController::new(&config.controller, &hcm, config.estimator()).unwrap();
    let gateway = Gateway::start(
        &config,
        Box::new(controller),
        vec![Box::new(dip)],
        PaperController::factory(hcm, config.estimator()),
    )
    .unwrap();
    let server = OperatorServer::bind(
        ServerSettings::from(&config.operator),
        gateway.core.clone(),
        gateway.telemetry.clone(),
    )
    .unwrap();
    let socket = server.path().to_path_buf();
    tokio::spawn(server.serve(std::future::pending()));
    let mut c = Client::connect(&socket).await;

    wait_for(&mut c, "idle", 5, |s| {
        s["state"] == "idle" && s["link_up"] == true
    })
    .await;
    let (code, msg) = c.err("approach", json!({ "trajectory": "dip" })).await;
    assert_eq!(code, -32000, "not before enable: {msg}");
    assert!(msg.contains("send `enable` first"), "{msg}");
    assert_eq!(c.ok("enable", json!({})).await["state"], "enabled");
    let here = positions(&status(&mut c).await);
    let far = (0..AXES)
        .max_by(|&a, &b| {
            let d = |k: usize| (start[k] - here[k]).abs() / config.axes[k].approach_speed();
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    assert!(
        (start[far] - here[far]).abs() > config.axes[far].following_error_limit,
        "the machine must start away from the dip: {here:?} vs {start:?}"
    );
    let (code, msg) = c.err("run", json!({ "trajectory": "dip" })).await;
    assert_eq!(code, -32000);
    assert!(
        msg.contains("send `approach` with this trajectory first"),
        "{msg}"
    );
    let (code, msg) = c.err("approach", json!({ "trajectory": "nope" })).await;
    assert_eq!(code, -32002, "{msg}");

    // A stop during the approach decelerates it to rest and holds there.
    assert_eq!(
        c.ok("approach", json!({ "trajectory": "dip" })).await["state"],
        "running"
    );
    let s = status(&mut c).await;
    assert_eq!(s["approaching"], true, "{s}");
    assert_eq!(s["trajectory"], "dip", "{s}");
    let (code, _) = c.err("run", json!({ "trajectory": "dip" })).await;
    assert_eq!(code, -32000, "no run while approaching");
    tokio::time::sleep(Duration::from_millis(400)).await;
    assert_eq!(c.ok("stop", json!({})).await["state"], "stopping");
    let s = wait_for(&mut c, "the stop to end", 5, |s| {
        s["state"] == "fault" || s["state"] == "enabled"
    })
    .await;
    assert_eq!(s["state"], "enabled", "{s}");
    assert_eq!(s["approaching"], false, "{s}");
    let stopped = positions(&s);
    assert!(
        (stopped[far] - here[far]).abs() > 1e-4 && (stopped[far] - start[far]).abs() > 1e-3,
        "axis {} stopped part way: from {} to {}, at {}",
        far + 1,
        here[far],
        start[far],
        stopped[far]
    );
    let (code, _) = c.err("run", json!({ "trajectory": "dip" })).await;
    assert_eq!(code, -32000, "still not at the start");

    // The whole approach, watched through telemetry.
    let mut telemetry = gateway.telemetry.clone();
    let watch = tokio::spawn(async move {
        let mut frames: Vec<TelemetryFrame> = Vec::new();
        while telemetry.changed().await.is_ok() {
            let frame = telemetry.borrow_and_update().clone();
            let done = frame.state != "running" && !frames.is_empty();
            if frame.state == "running" {
                frames.push(frame);
            }
            if done {
                break;
            }
        }
        frames
    });
    assert_eq!(
        c.ok("approach", json!({ "trajectory": "dip" })).await["state"],
        "running"
    );
    let s = wait_for(&mut c, "the approach to end", 20, |s| {
        s["state"] == "fault" || (s["state"] == "enabled" && s["trajectory"].is_null())
    })
    .await;
    assert_eq!(s["state"], "enabled", "{s}");
    let frames = watch.await.unwrap();
    assert!(frames.len() > 20, "{} frames", frames.len());
    // The reference never exceeds an axis's approach speed (telemetry is
    // sampled: differences of samples bound the speed from below).
    for pair in frames.windows(2) {
        let dt = pair[1].time_s - pair[0].time_s;
        for (axis, a) in config.axes.iter().enumerate() {
            let speed = (pair[1].desired[axis] - pair[0].desired[axis]).abs() / dt;
            assert!(
                speed <= a.approach_speed() * 1.01,
                "axis {}: {speed} > {}",
                axis + 1,
                a.approach_speed()
            );
        }
    }
    let last = frames.last().unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    let s = status(&mut c).await;
    let at = positions(&s);
    for (axis, a) in config.axes.iter().enumerate() {
        assert!(
            (last.desired[axis] - start[axis]).abs() < a.following_error_limit,
            "the reference ends at the start"
        );
        assert!(
            (at[axis] - start[axis]).abs() < a.following_error_limit / 5.0,
            "axis {} holds at {} for the start {}: {s}",
            axis + 1,
            at[axis],
            start[axis]
        );
    }
    assert_eq!(
        c.ok("run", json!({ "trajectory": "dip" })).await["state"],
        "running"
    );
    let s = status(&mut c).await;
    assert_eq!(s["approaching"], false, "{s}");
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(status(&mut c).await["state"], "running");
    assert_eq!(c.ok("estop", json!({})).await["state"], "fault");
    gateway.stop();
    sim.shutdown();
}
