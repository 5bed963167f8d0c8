//! Fault injection while the daemon runs a trajectory: each of sim-umac's
//! injectors (connection closed, replies delayed past the deadline, dropped,
//! corrupted, ERRnnn, a frozen encoder, a tripped limit switch, an amplifier
//! fault) must bring the daemon to Fault with the right cause, the outputs
//! to zero with the amplifiers off within a bound, and back to Idle on
//! `reset` without a restart (then `enable` works). Run with `--nocapture`
//! to see the measured times (`FAULT-RESULT` rows). The link faults that
//! act on binary replies (closed, delayed, dropped) run in `dpram` cyclic
//! mode too.

#[path = "support/fault_run.rs"]
mod fault_run;
#[path = "support/faults.rs"]
mod faults;
#[path = "support/socket_client.rs"]
mod socket_client;

use std::time::Duration;

use fault_run::{run, run_with, Scenario};

const LINK: &[&str] = &["link_lost", "link_missed_cycles"];
/// A link fault stops at once; the bound leaves room for a loaded machine.
const IMMEDIATE: Duration = Duration::from_millis(250);
/// A controlled stop ramps for `safety.stop_ramp_ms` (500 ms) first.
const CONTROLLED: Duration = Duration::from_millis(900);

const CLOSED: Scenario = Scenario {
    name: "connection closed",
    inject: "SIM FAULT CLOSE",
    causes: LINK,
    axis: None,
    safe_within: IMMEDIATE,
    axis_within: IMMEDIATE,
    release_jumps: false,
};

const DELAYED: Scenario = Scenario {
    name: "replies delayed 50 ms (deadline 1.5 ms)",
    inject: "SIM FAULT DELAY 50",
    causes: &["link_missed_cycles"],
    axis: None,
    safe_within: IMMEDIATE,
    axis_within: IMMEDIATE,
    release_jumps: false,
};

const DROPPED: Scenario = Scenario {
    name: "reply dropped",
    inject: "SIM FAULT DROP 1",
    causes: &["link_missed_cycles"],
    axis: None,
    safe_within: IMMEDIATE,
    axis_within: IMMEDIATE,
    release_jumps: false,
};

#[test]
fn connection_closed() {
    run(&CLOSED);
}

#[test]
fn replies_delayed_past_the_deadline() {
    run(&DELAYED);
}

#[test]
fn replies_dropped() {
    run(&DROPPED);
}

fn dpram() -> faults::DaemonSettings {
    faults::DaemonSettings {
        cyclic_mode: "dpram",
        ..faults::DaemonSettings::default()
    }
}

#[test]
fn connection_closed_in_dpram_mode() {
    let scenario = Scenario {
        name: "connection closed (dpram)",
        ..CLOSED
    };
    run_with(&scenario, &dpram());
}

#[test]
fn replies_delayed_past_the_deadline_in_dpram_mode() {
    let scenario = Scenario {
        name: "replies delayed 50 ms (dpram)",
        ..DELAYED
    };
    run_with(&scenario, &dpram());
}

#[test]
fn replies_dropped_in_dpram_mode() {
    let scenario = Scenario {
        name: "reply dropped (dpram)",
        ..DROPPED
    };
    run_with(&scenario, &dpram());
}

#[test]
fn reply_bytes_corrupted() {
    run(&Scenario {
        name: "reply byte corrupted",
        inject: "SIM FAULT CORRUPT 1",
        causes: LINK,
        axis: None,
        safe_within: IMMEDIATE,
        axis_within: IMMEDIATE,
        release_jumps: false,
    });
}

#[test]
fn error_replies() {
    run(&Scenario {
        name: "ERR003 reply",
        inject: "SIM FAULT ERR 3 1",
        causes: LINK,
        axis: None,
        safe_within: IMMEDIATE,
        axis_within: IMMEDIATE,
        release_jumps: false,
    });
}

#[test]
fn frozen_encoder() {
    run(&Scenario {
        name: "encoder of axis 7 frozen",
        inject: "SIM FAULT ENCODER 7 ON",
        causes: &["following_error", "voltage_clamp"],
        axis: Some(7),
        safe_within: Duration::from_millis(3000),
        axis_within: Duration::from_millis(3000),
        release_jumps: true,
    });
}

#[test]
fn tripped_limit_switch() {
    run(&Scenario {
        name: "+ limit switch of axis 3",
        inject: "SIM FAULT LIMIT 3 PLUS",
        causes: &["limit_switch"],
        axis: Some(3),
        safe_within: CONTROLLED,
        axis_within: Duration::from_millis(50),
        release_jumps: false,
    });
}

#[test]
fn amplifier_fault() {
    run(&Scenario {
        name: "amplifier fault on axis 1",
        inject: "SIM FAULT AMP 1 ON",
        causes: &["amplifier_fault"],
        axis: Some(1),
        safe_within: CONTROLLED,
        axis_within: Duration::from_millis(50),
        release_jumps: false,
    });
}

/// SIGKILL leaves the host unable to stop anything: the UMAC-side heartbeat
/// watchdog PLC (downloaded by the daemon at link set-up) must zero every
/// DAC and amplifier enable. Recovery needs a new daemon (no `reset` is
/// possible): it comes up idle and `enable` works.
#[test]
fn daemon_killed_with_sigkill() {
    use serde_json::json;
    let _serial = fault_run::SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut rig = fault_run::Rig::start(&faults::DaemonSettings::default());
    let rt = fault_run::runtime();
    let mut c = rt.block_on(socket_client::Client::connect(&rig.daemon.socket));
    rt.block_on(fault_run::start_moving(&mut c, &rig));
    let plc = faults::sim_command(rig.addr, "LIST PLC 1");
    assert!(plc.contains("P1000"), "no watchdog PLC downloaded: {plc:?}");

    let killed = std::time::Instant::now();
    rig.daemon.signal(libc::SIGKILL);
    let safe = faults::time_until(killed, Duration::from_secs(2), || {
        faults::outputs_safe(&rig.sim)
    });
    let status = rig.daemon.wait(Duration::from_secs(2));
    assert!(status.is_some(), "the daemon survived SIGKILL");
    let safe = safe.unwrap_or_else(|| {
        panic!(
            "outputs not zeroed 2 s after SIGKILL: DACs {:?}",
            faults::dacs(&rig.sim)
        )
    });
    // 100 servo cycles (44 ms) without a heartbeat, plus scheduling.
    assert!(safe <= Duration::from_millis(150), "safe after {safe:?}");

    let restarting = std::time::Instant::now();
    let config = rig.dir.path().join("gw.toml");
    let socket = rig.daemon.socket.clone();
    rig.daemon = faults::Daemon::start(
        std::path::Path::new(env!("CARGO_BIN_EXE_hcm-gateway")),
        &config,
        &socket,
    );
    let mut c = rt.block_on(socket_client::Client::connect(&socket));
    rt.block_on(async {
        fault_run::status_until(&mut c, Duration::from_secs(10), |s| {
            s["state"] == "idle" && s["link_up"] == true
        })
        .await;
        assert_eq!(c.ok("enable", json!({})).await["state"], "enabled");
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert!(
            !faults::outputs_safe(&rig.sim),
            "enable powers the amplifiers"
        );
        assert_eq!(c.ok("disable", json!({})).await["state"], "idle");
    });
    let scenario = Scenario {
        name: "daemon killed (SIGKILL)",
        inject: "kill -KILL <daemon>",
        causes: &[],
        axis: None,
        safe_within: Duration::from_millis(150),
        axis_within: Duration::from_millis(150),
        release_jumps: false,
    };
    fault_run::print_row(
        &scenario,
        &fault_run::Outcome {
            cause: "- (process gone; UMAC watchdog PLC)".into(),
            reason: "restart: comes up idle".into(),
            axis_safe: None,
            all_safe: safe,
            reported: Duration::ZERO,
            recovered: restarting.elapsed(),
            moved: None,
        },
    );
}
