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
/// A link fault stops at once: the UMAC's outputs are zero by the
/// reconnection's take-over or the heartbeat watchdog (44 ms), whichever
/// comes first; measured ≤ 47 ms, the bound leaves room for a loaded machine.
const IMMEDIATE: Duration = Duration::from_millis(150);
/// A controlled stop ramps for `safety.stop_ramp_ms` (500 ms), then the
/// amplifiers go off; measured ≤ 507 ms.
const CONTROLLED: Duration = Duration::from_millis(700);
/// The axis with its own fault (and its coupled axes) is zero in the cycle
/// the flag is seen: 2 ms cycles, measured ≤ 4.4 ms.
const OWN_AXIS: Duration = Duration::from_millis(25);
/// A frozen encoder: the effort must rise to `safety.stall_voltage` and
/// stay there `safety.stall_time_ms` (20 ms) without a count; then an
/// immediate stop.
const FROZEN: Duration = Duration::from_millis(600);

const CLOSED: Scenario = Scenario {
    name: "connection closed",
    inject: "SIM FAULT CLOSE",
    // The socket closes: the exchange fails at once.
    causes: &["link_lost"],
    axis: None,
    safe_within: IMMEDIATE,
    axis_within: IMMEDIATE,
    release_jumps: false,
    moved_within: None,
    twist_within: None,
};

const DELAYED: Scenario = Scenario {
    name: "replies delayed 50 ms (deadline 0.8 ms)",
    inject: "SIM FAULT DELAY 50",
    causes: &["link_missed_cycles"],
    axis: None,
    safe_within: IMMEDIATE,
    axis_within: IMMEDIATE,
    release_jumps: false,
    moved_within: None,
    twist_within: None,
};

const DROPPED: Scenario = Scenario {
    name: "reply dropped",
    inject: "SIM FAULT DROP 1",
    causes: &["link_missed_cycles"],
    axis: None,
    safe_within: IMMEDIATE,
    axis_within: IMMEDIATE,
    release_jumps: false,
    moved_within: None,
    twist_within: None,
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
        moved_within: None,
        twist_within: None,
    });
}

#[test]
fn error_replies() {
    run(&Scenario {
        name: "ERR003 reply",
        inject: "SIM FAULT ERR 3 1",
        // ERR003 to the cyclic exchange drops the link.
        causes: &["link_lost"],
        axis: None,
        safe_within: IMMEDIATE,
        axis_within: IMMEDIATE,
        release_jumps: false,
        moved_within: None,
        twist_within: None,
    });
}

#[test]
fn frozen_encoder() {
    run(&Scenario {
        name: "encoder of axis 7 frozen",
        inject: "SIM FAULT ENCODER 7 ON",
        causes: &["effort_without_motion"],
        axis: Some(7),
        safe_within: FROZEN,
        axis_within: FROZEN,
        release_jumps: true,
        // Before the effort-without-motion check: following_error after
        // 836–847 ms and ≈ 261 mm.
        moved_within: Some(0.030),
        twist_within: None,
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
        axis_within: OWN_AXIS,
        release_jumps: false,
        moved_within: None,
        twist_within: None,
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
        axis_within: OWN_AXIS,
        release_jumps: false,
        moved_within: None,
        twist_within: None,
    });
}

/// An amplifier fault on wheel φ2: φ1 (joined to it by the tie rod's
/// torsion) must brake with it, or the rod winds up during the others'
/// controlled ramp (7–13 mrad) and snaps φ1 past its max speed at the next
/// `enable` (an `encoder_jump` at once; this test failed so before the
/// fix). At the suite's 1 kHz (at 500 Hz the wheels' period-2 limit
/// cycle made about half the `enable`s after this stop end in an
/// `encoder_jump`; docs/faults.md, finding 6).
#[test]
fn amplifier_fault_on_a_wheel() {
    let scenario = Scenario {
        name: "amplifier fault on axis 6 (wheel phi2)",
        inject: "SIM FAULT AMP 6 ON",
        causes: &["amplifier_fault"],
        axis: Some(6),
        safe_within: CONTROLLED,
        axis_within: OWN_AXIS,
        release_jumps: false,
        moved_within: None,
        twist_within: Some((5, 6, 0.0005)),
    };
    run(&scenario);
}

/// SIGKILL leaves the host unable to stop anything: the UMAC-side heartbeat
/// watchdog PLC (downloaded by the daemon at link set-up) must zero every
/// DAC and amplifier enable. Recovery needs a new daemon (no `reset` is
/// possible): it comes up idle and `enable` works.
#[test]
fn daemon_killed_with_sigkill() {
    killed_with_sigkill(&faults::DaemonSettings::default(), "LIST PLC 1", "P1000");
}

/// The same in dpram mode: PLC 0 watches the DPRAM heartbeat word (M190)
/// and stops copying the host's last outputs.
#[test]
fn daemon_killed_with_sigkill_in_dpram_mode() {
    killed_with_sigkill(&dpram(), "LIST PLC 0", "M190");
}

fn killed_with_sigkill(settings: &faults::DaemonSettings, listing: &str, heartbeat: &str) {
    use serde_json::json;
    let _serial = fault_run::SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let rt = fault_run::runtime();
    let (mut rig, _client, _) = fault_run::moving_rig(&rt, settings);
    let plc = faults::sim_command(rig.addr, listing);
    assert!(
        plc.contains(heartbeat),
        "no watchdog PLC downloaded: {plc:?}"
    );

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
        name: if settings.cyclic_mode == "dpram" {
            "daemon killed (SIGKILL, dpram)"
        } else {
            "daemon killed (SIGKILL)"
        },
        inject: "kill -KILL <daemon>",
        causes: &[],
        axis: None,
        safe_within: Duration::from_millis(150),
        axis_within: Duration::from_millis(150),
        release_jumps: false,
        moved_within: None,
        twist_within: None,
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
