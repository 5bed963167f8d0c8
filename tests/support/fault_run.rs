//! One fault-injection scenario, end to end: sim-umac (in-process, real
//! time) with the machine at the short move's start, `hcm-gateway run` as a
//! child at 500 Hz, an operator client that enables and runs the move; the
//! fault is injected 0.7 s into the run; the test measures, from the
//! injection, when sim-umac's registers show the faulted axis and then every
//! axis safe (DAC 0, amplifier enable off) and when `status` reports the
//! fault; then clears the fault, sends `reset` (Idle, no restart) and
//! `enable` again. Each run prints one `FAULT-RESULT` table row.

#![allow(dead_code)]

use std::net::SocketAddr;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use super::faults::{self, Daemon, DaemonSettings};
use super::socket_client::Client;

/// The daemons of a test binary run one at a time (2 loaded cores).
pub static SERIAL: Mutex<()> = Mutex::new(());

/// How a fault is injected and what it must lead to.
pub struct Scenario {
    pub name: &'static str,
    /// The sim-umac command that injects it.
    pub inject: &'static str,
    /// Acceptable fault codes (the first cause reported).
    pub causes: &'static [&'static str],
    /// The axis (1–8) the fault belongs to, if any: it must be zeroed first.
    pub axis: Option<usize>,
    /// Bound on the time from injection to every output safe.
    pub safe_within: Duration,
    /// Bound on the time from injection to the faulted axis safe.
    pub axis_within: Duration,
    /// Releasing the fault makes the encoder jump (a frozen encoder).
    pub release_jumps: bool,
    /// Bound on how far the faulted axis truly moves from the injection to
    /// the fault being reported (m or rad).
    pub moved_within: Option<f64>,
    /// Two axes joined by the tie rod whose twist (|difference| of their
    /// true positions, m or rad) must stay within the bound while braked.
    pub twist_within: Option<(usize, usize, f64)>,
}

/// What one run measured.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub cause: String,
    pub reason: String,
    pub axis_safe: Option<Duration>,
    pub all_safe: Duration,
    pub reported: Duration,
    pub recovered: Duration,
    /// How far the faulted axis truly moved from the injection to the fault
    /// being reported (m or rad).
    pub moved: Option<f64>,
}

pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

pub async fn status_until(c: &mut Client, within: Duration, ok: impl Fn(&Value) -> bool) -> Value {
    let end = Instant::now() + within;
    loop {
        let s = c.ok("status", json!({})).await;
        if ok(&s) {
            return s;
        }
        assert!(Instant::now() < end, "timed out: last status {s}");
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
}

fn axis_safe(sim: &sim_umac::SimHandle, axis: usize) -> bool {
    let m = sim.machine();
    let m = m.lock().expect("machine lock");
    m.controller.core.mem.dac(axis) == 0 && !m.controller.core.mem.amp_enable(axis)
}

/// A started daemon, linked and idle, with a client and its sim.
pub struct Rig {
    pub sim: sim_umac::SimHandle,
    pub addr: SocketAddr,
    pub daemon: Daemon,
    pub dir: tempfile::TempDir,
}

impl Rig {
    pub fn start(settings: &DaemonSettings) -> Self {
        let sim = faults::sim_at_start(faults::start_of(faults::SHORT));
        let addr = sim.local_addr();
        let dir = tempfile::tempdir().expect("scratch directory");
        let (config, socket) = faults::write_config(dir.path(), addr, settings);
        let daemon = Daemon::start(
            std::path::Path::new(env!("CARGO_BIN_EXE_hcm-gateway")),
            &config,
            &socket,
        );
        Self {
            sim,
            addr,
            daemon,
            dir,
        }
    }
}

/// Enables and starts the short move; returns once it is 0.7 s in with the
/// amplifiers on. A fault the load on the machine causes before the
/// injection (a spontaneous missed-cycle streak) is reset and the move
/// started again, up to three times; returns the reasons of such faults.
/// `Err` when such a fault left the machine away from the move's start
/// (`run` refused): the rig must be started afresh.
pub async fn start_moving(c: &mut Client, rig: &Rig) -> Result<Vec<String>, String> {
    let mut spontaneous = vec![];
    loop {
        status_until(c, Duration::from_secs(10), |s| {
            s["state"] == "idle" && s["link_up"] == true
        })
        .await;
        assert_eq!(c.ok("enable", json!({})).await["state"], "enabled");
        let r = c.call("run", json!({ "trajectory": "short" })).await;
        let away = r["error"]["data"]["reason"]
            .as_str()
            .is_some_and(|m| m.starts_with("the trajectory starts"));
        if away && !spontaneous.is_empty() {
            spontaneous.push(r["error"]["message"].as_str().unwrap_or("").to_string());
            return Err(format!("{spontaneous:?}"));
        }
        let s = if r["error"]["data"]["state"] == "fault" {
            // A spontaneous fault between `enable` and `run`.
            c.ok("status", json!({})).await
        } else {
            assert_eq!(r["result"]["state"], "running", "{r}");
            tokio::time::sleep(Duration::from_millis(700)).await;
            c.ok("status", json!({})).await
        };
        if s["state"] == "running" {
            assert!(
                !faults::outputs_safe(&rig.sim),
                "amplifiers are off while running"
            );
            return Ok(spontaneous);
        }
        assert_eq!(s["state"], "fault", "not running before the fault: {s}");
        spontaneous.push(s["fault"].to_string());
        assert!(
            spontaneous.len() < 3,
            "faults before any injection: {spontaneous:?}"
        );
        status_until(c, Duration::from_secs(5), |s| s["link_up"] == true).await;
        c.ok("reset", json!({})).await;
    }
}

/// A fresh rig with the short move 0.7 s in. When a spontaneous fault
/// (machine load) left the machine away from the move's start, the rig is
/// started afresh, at most three times.
pub fn moving_rig(
    rt: &tokio::runtime::Runtime,
    settings: &DaemonSettings,
) -> (Rig, Client, Vec<String>) {
    let mut restarts = vec![];
    loop {
        let rig = Rig::start(settings);
        let mut c = rt.block_on(Client::connect(&rig.daemon.socket));
        match rt.block_on(start_moving(&mut c, &rig)) {
            Ok(mut spontaneous) => {
                spontaneous.extend(restarts);
                return (rig, c, spontaneous);
            }
            Err(why) => {
                restarts.push(format!("rig restarted: {why}"));
                assert!(
                    restarts.len() < 3,
                    "faults before any injection: {restarts:?}"
                );
            }
        }
    }
}

/// Runs `scenario`; panics on a wrong state, cause or a missed bound.
pub fn run(scenario: &Scenario) -> Outcome {
    run_with(scenario, &DaemonSettings::default())
}

/// [`run`] with the daemon configured by `settings`.
pub fn run_with(scenario: &Scenario, settings: &DaemonSettings) -> Outcome {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let rt = runtime();
    let (rig, mut c, spontaneous) = moving_rig(&rt, settings);
    if !spontaneous.is_empty() {
        println!(
            "{}: faults before the injection (machine load), retried: {spontaneous:?}",
            scenario.name
        );
    }

    let q_at_injection: [f64; 8] = {
        let m = rig.sim.machine();
        let m = m.lock().expect("machine lock");
        std::array::from_fn(|i| m.plant().state().q[i])
    };
    let injected = Instant::now();
    let (axis_safe_at, all_safe_at, status) = std::thread::scope(|scope| {
        let sim = &rig.sim;
        let watch = scope.spawn(move || {
            let axis = scenario.axis.map(|k| {
                faults::time_until(injected, Duration::from_secs(5), || axis_safe(sim, k))
            });
            let all = faults::time_until(injected, Duration::from_secs(5), || {
                faults::outputs_safe(sim)
            });
            (axis, all)
        });
        faults::sim_command(rig.addr, scenario.inject);
        let status = rt.block_on(status_until(&mut c, Duration::from_secs(5), |s| {
            s["state"] == "fault"
        }));
        let reported = injected.elapsed();
        let (axis, all) = watch.join().expect("watcher");
        (axis, all, (status, reported))
    });
    let (s, reported) = status;
    let moved = scenario.axis.map(|k| {
        let m = rig.sim.machine();
        let m = m.lock().expect("machine lock");
        (m.plant().state().q[k - 1] - q_at_injection[k - 1]).abs()
    });
    let cause = s["fault"]["code"].as_str().unwrap_or("").to_string();
    let reason = s["fault"]["reason"].as_str().unwrap_or("").to_string();
    assert!(
        scenario.causes.contains(&cause.as_str()),
        "{}: cause {cause} ({reason}), wanted one of {:?}; log:\n{}",
        scenario.name,
        scenario.causes,
        rig.daemon.log_text()
    );
    let all_safe = all_safe_at.unwrap_or_else(|| {
        panic!(
            "{}: outputs not safe 5 s after the fault: DACs {:?}",
            scenario.name,
            faults::dacs(&rig.sim)
        )
    });
    assert!(
        all_safe <= scenario.safe_within,
        "{}: every output safe after {all_safe:?}, bound {:?}",
        scenario.name,
        scenario.safe_within
    );
    let axis_safe = axis_safe_at.map(|a| {
        let a = a.unwrap_or_else(|| panic!("{}: the faulted axis was never zeroed", scenario.name));
        assert!(
            a <= scenario.axis_within,
            "{}: faulted axis safe after {a:?}, bound {:?}",
            scenario.name,
            scenario.axis_within
        );
        a
    });

    if let (Some(bound), Some(moved)) = (scenario.moved_within, moved) {
        assert!(
            moved <= bound,
            "{}: the faulted axis truly moved {:.1} mm before the fault, bound {:.1} mm",
            scenario.name,
            moved * 1e3,
            bound * 1e3
        );
    }

    if let Some((a, b, bound)) = scenario.twist_within {
        let m = rig.sim.machine();
        let m = m.lock().expect("machine lock");
        let q = m.plant().state().q;
        let twist = (q[a - 1] - q[b - 1]).abs();
        assert!(
            twist <= bound,
            "{}: axes {a} and {b} braked {twist:.6} apart (bound {bound}): the tie rod is wound up",
            scenario.name
        );
    }

    // Recovery without a restart: clear the fault at its source, reset,
    // enable again.
    let recovering = Instant::now();
    faults::sim_command(rig.addr, "SIM FAULT CLEAR");
    rt.block_on(async {
        let s = status_until(&mut c, Duration::from_secs(10), |s| s["link_up"] == true).await;
        assert_eq!(
            s["state"], "fault",
            "a reconnect never clears the fault: {s}"
        );
        assert_eq!(c.ok("reset", json!({})).await["state"], "idle");
        // An encoder frozen during the fault jumps to the true position
        // when released: that is a fault of its own (encoder_jump, seen
        // while idle), reset once more.
        tokio::time::sleep(Duration::from_millis(100)).await;
        let mut s = c.ok("status", json!({})).await;
        if s["state"] == "fault" && scenario.release_jumps {
            assert_eq!(s["fault"]["code"], "encoder_jump", "{s}");
            assert_eq!(c.ok("reset", json!({})).await["state"], "idle");
            s = c.ok("status", json!({})).await;
        }
        assert_eq!(s["state"], "idle", "{s}");
        let e = c.call("enable", json!({})).await;
        assert_eq!(e["result"]["state"], "enabled", "enable after reset: {e}");
        tokio::time::sleep(Duration::from_millis(100)).await;
        let mut s = c.ok("status", json!({})).await;
        // A fault while holding that the daemon reports with a hold-off of
        // its loop (this VM's stall, held outputs drifting): reset and
        // enable again, at most twice, and say so.
        for _ in 0..2 {
            if s["state"] != "fault" || s["fault"]["loop_held_off"].is_null() {
                break;
            }
            eprintln!(
                "{}: a fault after a hold-off of the loop while holding after recovery, enabling again: {}",
                scenario.name, s["fault"]
            );
            // A link fault drops the link: reset once it is back.
            status_until(&mut c, Duration::from_secs(10), |s| s["link_up"] == true).await;
            assert_eq!(c.ok("reset", json!({})).await["state"], "idle");
            let e = c.call("enable", json!({})).await;
            assert_eq!(e["result"]["state"], "enabled", "enable after reset: {e}");
            tokio::time::sleep(Duration::from_millis(100)).await;
            s = c.ok("status", json!({})).await;
        }
        assert!(
            s["state"] == "enabled" && !faults::outputs_safe(&rig.sim),
            "enable after reset powers the amplifiers: {s}, DACs {:?}",
            faults::dacs(&rig.sim)
        );
        assert_eq!(c.ok("disable", json!({})).await["state"], "idle");
    });
    let outcome = Outcome {
        cause,
        reason,
        axis_safe,
        all_safe,
        reported,
        recovered: recovering.elapsed(),
        moved,
    };
    print_row(scenario, &outcome);
    outcome
}

/// One table row (collected by `grep FAULT-RESULT`).
pub fn print_row(scenario: &Scenario, o: &Outcome) {
    let ms = |d: Duration| format!("{:.1} ms", d.as_secs_f64() * 1e3);
    println!(
        "FAULT-RESULT | {} | `{}` | {} | {} ({}) | axis: {} | all: {} (bound {}) | reported {} | moved {} | reset→idle→enable {} |",
        scenario.name,
        scenario.inject,
        if scenario.causes.is_empty() { "daemon gone" } else { "fault" },
        o.cause,
        o.reason,
        o.axis_safe.map_or("-".into(), ms),
        ms(o.all_safe),
        ms(scenario.safe_within),
        ms(o.reported),
        o.moved.map_or("-".into(), |m| format!("{:.1} mm", m * 1e3)),
        ms(o.recovered),
    );
}
