//! Fault injection while the daemon runs a trajectory, in lockstep: each of
//! sim-umac's injectors (connection closed, replies delayed past the
//! deadline, dropped, corrupted, ERRnnn, a frozen encoder, a tripped limit
//! switch, an amplifier fault), scheduled for the servo cycle 0.7 s into the
//! move, must bring the daemon to Fault with the right cause, the outputs to
//! zero with the amplifiers off within a bound of simulated time, and back
//! to Idle on `reset` without a restart (then `enable` works). Run with
//! `--nocapture` to see the measured times (`FAULT-RESULT` rows, simulated
//! ms). The link faults that act on binary replies in realtime (closed,
//! delayed, dropped) run in `dpram` cyclic mode too, with stale blocks
//! (PLC 0 stops scanning) and torn ones (every read straddles a scan).
//!
//! The bounds, from the shipped configuration (1 kHz: a control period
//! T = 1 ms; a servo cycle 0.443 ms; `umac.missed_cycle_limit` 3,
//! `safety.stop_ramp_ms` 500, `safety.stall_time_ms` 20). A time is read at
//! the end of an exchange (its step), so it includes the step that ran the
//! injection's cycle and the step of the exchange whose writes show the
//! result; each bound adds one period for the servo-cycle grid's rounding.

#[path = "support/fault_realtime.rs"]
mod fault_realtime;
#[path = "support/fault_run.rs"]
mod fault_run;
#[path = "support/faults.rs"]
mod faults;
#[path = "support/socket_client.rs"]
mod socket_client;

use std::time::Duration;

use fault_run::{run, run_with, Outcome, Scenario};

const LINK: &[&str] = &["link_lost", "link_missed_cycles"];
/// A link fault seen in the exchange it hits (closed, ERRnnn, corrupted)
/// drops the link in that cycle; the outputs are zero with the first
/// exchange after the reconnection (its take-over; in lockstep no simulated
/// time passes while the link is down, see docs/faults.md): 2 T, + T.
const IMMEDIATE: Duration = Duration::from_millis(3);
/// A late or dropped reply: `missed_cycle_limit` (3) missed cycles, the
/// third latches `link_missed_cycles` and drops the link, then as above:
/// (3 + 1) T, + T.
const MISSED: Duration = Duration::from_millis(5);
/// A controlled stop ramps for `safety.stop_ramp_ms` (500 ms) from the
/// cycle the fault is seen in, then the amplifiers go off in the next
/// exchange: 500 ms + 2 T, + T.
const CONTROLLED: Duration = Duration::from_millis(503);
/// The axis with its own fault (and its coupled axes) is zero in the cycle
/// the flag is seen: the flag is read in the injection's exchange, the zero
/// written in the next: 2 T, + T.
const OWN_AXIS: Duration = Duration::from_millis(3);
/// A frozen encoder: the effort must rise to `safety.stall_voltage` (the
/// controller pushing against a position that does not move; about 240 ms
/// on this move) and stay there `safety.stall_time_ms` (20 ms) without a
/// count; then an immediate stop (2 T). The bound leaves the rise 100 ms
/// more; the following-error check would come only after about 840 ms.
const FROZEN: Duration = Duration::from_millis(400);

/// A link fault: no axis of its own, every output safe and the fault
/// reported within `within`.
const fn link_fault(
    name: &'static str,
    inject: &'static str,
    causes: &'static [&'static str],
    within: Duration,
) -> Scenario {
    Scenario {
        name,
        inject,
        causes,
        axis: None,
        safe_within: within,
        axis_within: within,
        reported_within: within,
        release_may_jump: false,
        moved_within: None,
        twist_within: None,
    }
}

/// The socket closes: the exchange fails at once.
const CLOSED: Scenario = link_fault(
    "connection closed",
    "SIM FAULT CLOSE",
    &["link_lost"],
    IMMEDIATE,
);

const DELAYED: Scenario = link_fault(
    "replies delayed 50 ms (deadline 0.8 ms; 0.6 ms in the realtime table)",
    "SIM FAULT DELAY 50",
    &["link_missed_cycles"],
    MISSED,
);

const DROPPED: Scenario = link_fault(
    "reply dropped",
    "SIM FAULT DROP 1",
    &["link_missed_cycles"],
    MISSED,
);

const CORRUPTED: Scenario = link_fault(
    "reply byte corrupted",
    "SIM FAULT CORRUPT 1",
    LINK,
    IMMEDIATE,
);

/// ERR003 to the cyclic exchange drops the link.
const ERROR_REPLY: Scenario = link_fault(
    "ERR003 reply",
    "SIM FAULT ERR 3 1",
    &["link_lost"],
    IMMEDIATE,
);

const FROZEN_ENCODER: Scenario = Scenario {
    name: "encoder of axis 7 frozen",
    inject: "SIM FAULT ENCODER 7 ON",
    causes: &["effort_without_motion"],
    axis: Some(7),
    safe_within: FROZEN,
    axis_within: FROZEN,
    reported_within: FROZEN,
    release_may_jump: true,
    // Before the effort-without-motion check (realtime, docs/faults.md):
    // following_error after 836–847 ms and ≈ 261 mm.
    moved_within: Some(0.030),
    twist_within: None,
};

const LIMIT_SWITCH: Scenario = Scenario {
    name: "+ limit switch of axis 3",
    inject: "SIM FAULT LIMIT 3 PLUS",
    causes: &["limit_switch"],
    axis: Some(3),
    safe_within: CONTROLLED,
    axis_within: OWN_AXIS,
    reported_within: OWN_AXIS,
    release_may_jump: false,
    moved_within: None,
    twist_within: None,
};

const AMPLIFIER: Scenario = Scenario {
    name: "amplifier fault on axis 1",
    inject: "SIM FAULT AMP 1 ON",
    causes: &["amplifier_fault"],
    axis: Some(1),
    safe_within: CONTROLLED,
    axis_within: OWN_AXIS,
    reported_within: OWN_AXIS,
    release_may_jump: false,
    moved_within: None,
    twist_within: None,
};

const AMPLIFIER_WHEEL: Scenario = Scenario {
    name: "amplifier fault on axis 6 (wheel phi2)",
    inject: "SIM FAULT AMP 6 ON",
    causes: &["amplifier_fault"],
    axis: Some(6),
    safe_within: CONTROLLED,
    axis_within: OWN_AXIS,
    reported_within: OWN_AXIS,
    release_may_jump: false,
    moved_within: None,
    twist_within: Some((5, 6, 0.0005)),
};

#[test]
fn connection_closed() {
    run(&CLOSED);
}

/// A UMAC that stops answering while the host's loop runs on time (the
/// lockstep form of a SIGSTOP of sim-umac): the fault names the UMAC, not
/// the host.
fn names_the_umac(o: &Outcome) {
    assert!(
        o.reason
            .contains("the UMAC did not answer by the exchange deadline")
            && o.reason.contains("loop ran on time")
            && !o.reason.contains("held off"),
        "{}",
        o.reason
    );
}

#[test]
fn replies_delayed_past_the_deadline() {
    names_the_umac(&run(&DELAYED));
}

#[test]
fn replies_dropped() {
    names_the_umac(&run(&DROPPED));
}

fn dpram() -> faults::DaemonSettings {
    faults::DaemonSettings {
        cyclic_mode: "dpram",
        ..faults::DaemonSettings::lockstep()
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
    names_the_umac(&run_with(&scenario, &dpram()));
}

#[test]
fn replies_dropped_in_dpram_mode() {
    let scenario = Scenario {
        name: "reply dropped (dpram)",
        ..DROPPED
    };
    run_with(&scenario, &dpram());
}

/// PLC 0 stops scanning (every RTI overruns): each feedback block read
/// shows the same sequence number, a stale sample, never fed on; the
/// third in a row latches `link_missed_cycles`, as a late reply does.
#[test]
fn stale_dpram_blocks() {
    let scenario = Scenario {
        name: "PLC 0 stops scanning: stale blocks (dpram)",
        inject: "SIM FAULT SKIP 100000000",
        ..DELAYED
    };
    run_with(&scenario, &dpram());
}

/// Every GETMEM straddles the servo update: every block is torn (its two
/// sequence words differ), never fed on; the third in a row latches
/// `link_missed_cycles`.
#[test]
fn torn_dpram_blocks() {
    let scenario = Scenario {
        name: "every read torn (dpram)",
        inject: "SIM FAULT TEAR 100000000",
        ..DELAYED
    };
    run_with(&scenario, &dpram());
}

#[test]
fn reply_bytes_corrupted() {
    run(&CORRUPTED);
}

#[test]
fn error_replies() {
    run(&ERROR_REPLY);
}

#[test]
fn frozen_encoder() {
    run(&FROZEN_ENCODER);
}

#[test]
fn tripped_limit_switch() {
    run(&LIMIT_SWITCH);
}

#[test]
fn amplifier_fault() {
    run(&AMPLIFIER);
}

/// An amplifier fault on wheel φ2: φ1 (joined to it by the tie rod's
/// torsion) must brake with it, or the rod winds up during the others'
/// controlled ramp and snaps φ1 past its max speed at the next `enable`
/// (an `encoder_jump` at once; docs/faults.md, finding 6).
#[test]
fn amplifier_fault_on_a_wheel() {
    run(&AMPLIFIER_WHEEL);
}

/// SIGKILL leaves the host unable to stop anything: the UMAC-side heartbeat
/// watchdog PLC (downloaded by the daemon at link set-up) must zero every
/// DAC and amplifier enable. Recovery needs a new daemon (no `reset` is
/// possible): it comes up in fault `umac_watchdog_tripped` (the UMAC latched:
/// it cut powered drives), `reset` re-arms it and `enable` works.
#[test]
fn daemon_killed_with_sigkill() {
    killed_with_sigkill(
        &faults::DaemonSettings::lockstep(),
        "LIST PLC 1",
        "P1000",
        &[],
    );
}

/// The lines an operator could send to switch the watchdog off (issue 12),
/// each through `pmac.command` while idle; then enable, run, SIGKILL: every
/// DAC and amplifier enable must be off within the watchdog's bound,
/// whatever the passthrough accepted.
const HOSTILE: &[&str] = &[
    "DISABLE PLC 1",
    "I5=0",
    "OPEN PLC 1 CLEAR",
    "CLOSE",
    "OPEN PLC 2 CLEAR P1002=0 CLOSE ENABLE PLC 2",
    "M102->*",
    "M114->X:$000000,0",
    "M202->Y:$000000,8,16,S",
    "P1000=0",
    "I100=1",
    "$$$",
    "$$$***",
    "SAVE",
];

#[test]
fn hostile_raw_commands_then_sigkill() {
    killed_with_sigkill(
        &faults::DaemonSettings::lockstep(),
        "LIST PLC 1",
        "P1000",
        HOSTILE,
    );
}

/// The same in dpram mode: PLC 0 watches the DPRAM heartbeat word (M190)
/// and stops copying the host's last outputs.
#[test]
fn daemon_killed_with_sigkill_in_dpram_mode() {
    killed_with_sigkill(&dpram(), "LIST PLC 0", "M190", &[]);
}

/// The watchdog trips on the scan that finds more than its trip limit of
/// servo cycles (`umac.watchdog.trip_ms` = 45 ms: 102 cycles of the default
/// I10 = 3713992) on the servo counter since the heartbeat last changed: at
/// most 103 cycles after the last one the killed daemon wrote (45.6 ms;
/// counted here from the kill, which came after the held exchange's own
/// 2–3 cycles).
fn watchdog_cycles() -> u64 {
    u64::from(hcm_gateway::link::watchdog::TripLimit::new(45, 3_713_992).servo_cycles) + 1
}

fn killed_with_sigkill(
    settings: &faults::DaemonSettings,
    listing: &str,
    heartbeat: &str,
    hostile: &[&str],
) {
    use serde_json::json;
    let _serial = fault_run::SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let rt = fault_run::runtime();
    let mut rig = fault_run::Rig::start(settings);
    let mut c = rt.block_on(socket_client::Client::connect(&rig.daemon.socket));
    let mut accepted = Vec::new();
    rt.block_on(async {
        fault_run::status_until(&mut c, Duration::from_secs(20), |s| {
            s["state"] == "idle" && s["link_up"] == true
        })
        .await;
        for line in hostile {
            let r = c.call("pmac.command", json!({ "command": line })).await;
            if r.get("error").is_none() {
                accepted.push(*line);
            }
            // A line that reset the controller may have dropped the link.
            fault_run::status_until(&mut c, Duration::from_secs(20), |s| {
                s["state"] == "idle" && s["link_up"] == true
            })
            .await;
        }
    });
    if !hostile.is_empty() {
        println!(
            "HOSTILE | {} lines sent, accepted by the passthrough: {accepted:?} |",
            hostile.len()
        );
    }
    // Killed while its step reply 0.7 s into the move is held: the last
    // heartbeat it wrote is that exchange's.
    let (_, held) = fault_run::start_moving(&rt, &mut c, &rig, None);
    let plc = faults::sim_command(rig.addr, listing);
    assert!(
        plc.contains(heartbeat),
        "no watchdog PLC downloaded: {plc:?}"
    );
    rig.daemon.signal(libc::SIGKILL);
    let status = rig.daemon.wait(Duration::from_secs(10));
    assert!(status.is_some(), "the daemon survived SIGKILL");
    rig.sim.clear_break();

    // No host steps the lockstep clock now: the test runs it, as a UMAC's
    // runs on its own, one servo cycle at a time.
    let machine = rig.sim.machine();
    let before = fault_run::cycles(&rig.sim);
    assert_eq!(before, held, "the sim ran on after the kill");
    let watchdog_cycles = watchdog_cycles();
    let mut safe = None;
    for _ in 0..2 * watchdog_cycles {
        machine.lock().expect("machine lock").step(1);
        if faults::outputs_safe(&rig.sim) {
            safe = Some(fault_run::cycles(&rig.sim) - before);
            break;
        }
    }
    let safe = safe.unwrap_or_else(|| {
        panic!(
            "outputs not zeroed {} servo cycles after SIGKILL: DACs {:?}",
            2 * watchdog_cycles,
            faults::dacs(&rig.sim)
        )
    });
    assert!(
        safe <= watchdog_cycles,
        "safe {safe} servo cycles after SIGKILL, bound {watchdog_cycles}"
    );

    let config = rig.dir.path().join("gw.toml");
    let socket = rig.daemon.socket.clone();
    rig.daemon = faults::Daemon::start(
        std::path::Path::new(env!("CARGO_BIN_EXE_hcm-gateway")),
        &config,
        &socket,
    );
    let mut c = rt.block_on(socket_client::Client::connect(&socket));
    rt.block_on(async {
        // The UMAC's watchdog latched (it cut powered drives): the new
        // daemon reports it, and only `reset` re-arms it.
        let s = fault_run::status_until(&mut c, Duration::from_secs(20), |s| {
            s["state"] == "fault" && s["link_up"] == true
        })
        .await;
        assert_eq!(s["fault"]["code"], "umac_watchdog_tripped", "{s}");
        assert!(faults::outputs_safe(&rig.sim));
        assert_eq!(c.ok("reset", json!({})).await["state"], "idle");
        let (e, s) = fault_run::enable_holding(&mut c).await;
        assert_eq!(e["result"]["state"], "enabled", "{e}");
        assert!(
            s["state"] == "enabled" && !faults::outputs_safe(&rig.sim),
            "enable powers the amplifiers: {s}"
        );
        assert_eq!(c.ok("disable", json!({})).await["state"], "idle");
    });
    let bound = fault_run::servo_time(&rig.sim, watchdog_cycles);
    let scenario = Scenario {
        name: if !hostile.is_empty() {
            "hostile raw commands, then daemon killed (SIGKILL)"
        } else if settings.cyclic_mode == "dpram" {
            "daemon killed (SIGKILL, dpram)"
        } else {
            "daemon killed (SIGKILL)"
        },
        inject: if hostile.is_empty() {
            "kill -KILL <daemon>"
        } else {
            "pmac.command × 13 hostile lines, enable, run, kill -KILL <daemon>"
        },
        causes: &[],
        axis: None,
        safe_within: bound,
        axis_within: bound,
        reported_within: Duration::ZERO,
        release_may_jump: false,
        moved_within: None,
        twist_within: None,
    };
    fault_run::print_row(
        &scenario,
        &fault_run::Outcome {
            cause: "- (process gone; UMAC watchdog PLC)".into(),
            reason: "restart: comes up in fault umac_watchdog_tripped".into(),
            axis_safe: None,
            all_safe: fault_run::servo_time(&rig.sim, safe),
            reported: Duration::ZERO,
            moved: None,
            recovery: "restart → fault umac_watchdog_tripped, reset → idle, enable → enabled"
                .into(),
        },
    );
}

/// The lockstep table's scenarios, in its order.
const TABLE: [&Scenario; 9] = [
    &CLOSED,
    &DELAYED,
    &DROPPED,
    &CORRUPTED,
    &ERROR_REPLY,
    &FROZEN_ENCODER,
    &LIMIT_SWITCH,
    &AMPLIFIER,
    &AMPLIFIER_WHEEL,
];

/// The fault table in real time under sim-umac's Turbo PMAC task model
/// (issue 13/14: "the fault table re-measured under it"), selected by
/// `HCM_FAULTS_REALTIME=1`: wall-clock figures that depend on the machine's
/// load, so it reports (`REALTIME-FAULT` rows, the load average before and
/// after) and asserts no time; only that the outputs end up safe after
/// every injection. Without the variable it does nothing (the lockstep
/// tests above are the suite's proof). docs/faults.md has its last run.
#[test]
fn realtime_turbo_fault_table() {
    if std::env::var_os("HCM_FAULTS_REALTIME").is_none() {
        eprintln!("realtime fault table skipped: set HCM_FAULTS_REALTIME=1");
        return;
    }
    let ascii = fault_realtime::shipped_settings("ascii");
    let dpram = fault_realtime::shipped_settings("dpram");
    println!(
        "REALTIME-LOAD | before | {} | {} Hz, deadline {} µs, sim-umac realtime turbo (shipped costs) |",
        fault_realtime::load_average(),
        ascii.rate_hz,
        ascii.exchange_deadline_us
    );
    for scenario in TABLE {
        fault_realtime::run(scenario, &ascii);
    }
    fault_realtime::sigkill(&ascii);
    for scenario in [&CLOSED, &DELAYED, &DROPPED] {
        fault_realtime::run(scenario, &dpram);
    }
    fault_realtime::sigkill(&dpram);
    println!(
        "REALTIME-LOAD | after | {} |",
        fault_realtime::load_average()
    );
}
