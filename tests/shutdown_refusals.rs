//! Issue 12: `run dip` sent 1 ms after SIGTERM was accepted. Once shutdown
//! has begun the core carries out only the safe calls (status, stats,
//! gains.get, stop, disable, estop); every other is refused with −32007.
//! In process against the socket server (every method), and against the
//! daemon (`hcm-gateway run`, lockstep) whose shutdown is held mid-stop by
//! sim-umac's breakpoint, so the calls surely arrive during it.

#[path = "support/operator_fake_core.rs"]
mod fake_core;
#[path = "support/fault_run.rs"]
mod fault_run;
#[path = "support/faults.rs"]
mod faults;
#[path = "support/socket_client.rs"]
mod socket_client;

use std::time::{Duration, Instant};

use fake_core::{frame, test_config, FakeCore};
use hcm_gateway::operator::{spawn_core, OperatorServer, ServerSettings};
use serde_json::json;
use socket_client::Client;

#[tokio::test]
async fn every_state_change_is_refused_once_shutdown_has_begun() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("gw.sock");
    let config = test_config(&path);
    let core = spawn_core(FakeCore::new(&config)).unwrap();
    let (_telemetry, rx) = tokio::sync::watch::channel(frame(0));
    let server =
        OperatorServer::bind(ServerSettings::from(&config.operator), core.clone(), rx).unwrap();
    tokio::spawn(server.serve(std::future::pending()));
    let mut c = Client::connect(&path).await;
    assert_eq!(c.ok("enable", json!({})).await["state"], "enabled");
    let gains = c
        .ok("gains.get", json!({ "controller": "absmc-ndo" }))
        .await;

    core.begin_shutdown();
    for (method, params) in [
        ("enable", json!({})),
        ("run", json!({ "trajectory": "dip" })),
        ("approach", json!({ "trajectory": "dip" })),
        ("reset", json!({})),
        ("controller.set", json!({ "controller": "bc" })),
        (
            "gains.set",
            json!({ "controller": "absmc-ndo", "gains": gains["gains"] }),
        ),
        ("pmac.command", json!({ "command": "I10" })),
    ] {
        let (code, msg) = c.err(method, params).await;
        assert_eq!(code, -32007, "{method}: {msg}");
        assert_eq!(
            msg,
            format!("refused: the daemon is shutting down (SIGTERM); `{method}` is not carried out, only status, stats, gains.get, stop, disable, estop")
        );
    }
    // The safe calls are carried out.
    assert_eq!(c.ok("status", json!({})).await["state"], "enabled");
    c.ok("stats", json!({})).await;
    c.ok("gains.get", json!({})).await;
    assert_eq!(c.ok("stop", json!({})).await["state"], "enabled");
    assert_eq!(c.ok("disable", json!({})).await["state"], "idle");
    assert_eq!(c.ok("estop", json!({})).await["state"], "fault");
    let (code, _) = c.err("reset", json!({})).await;
    assert_eq!(code, -32007);
    assert_eq!(c.ok("status", json!({})).await["state"], "fault");
}

#[test]
fn a_run_sent_during_the_daemons_shutdown_is_refused() {
    let _serial = fault_run::SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut rig = fault_run::Rig::start(&faults::DaemonSettings::lockstep());
    let rt = fault_run::runtime();
    let mut c = rt.block_on(Client::connect(&rig.daemon.socket));
    // Running, the simulated clock held 0.7 s into the move: the daemon's
    // controlled stop cannot finish while the break holds.
    fault_run::start_moving(&rt, &mut c, &rig, None);
    let held = Instant::now();
    rig.daemon.signal(libc::SIGTERM);
    let end = Instant::now() + Duration::from_secs(20);
    while !std::fs::read_to_string(&rig.daemon.log)
        .unwrap_or_default()
        .contains("only safe calls are answered now")
    {
        assert!(
            Instant::now() < end,
            "the daemon did not begin its shutdown"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    rt.block_on(async {
        let mut late = Client::connect(&rig.daemon.socket).await;
        let (code, msg) = late.err("run", json!({ "trajectory": "dip" })).await;
        assert_eq!(code, -32007, "{msg}");
        assert!(msg.contains("`run` is not carried out"), "{msg}");
        let (code, msg) = late.err("enable", json!({})).await;
        assert_eq!(code, -32007, "{msg}");
        println!("SHUTDOWN | `run` during the daemon's shutdown: {code} `{msg}` |");
    });
    // Refused at once, not queued behind the controlled stop the break
    // holds: the lockstep link gives a held reply up after
    // `connect_timeout_ms` (2 s), which would lose the link mid-stop.
    let waited = held.elapsed();
    assert!(
        waited < Duration::from_millis(1500),
        "the refusals waited {waited:?} behind the held stop"
    );
    rig.sim.clear_break();
    let end = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = rig.daemon.child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < end, "the daemon did not exit");
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(status.success(), "{status}");
    assert!(
        faults::outputs_safe(&rig.sim),
        "outputs off after the shutdown"
    );
}
