//! One fault-injection scenario, end to end and in lockstep: sim-umac
//! in-process in lockstep timing with the machine at the short move's
//! start, `hcm-gateway run` as a child with `rt.timing = "lockstep"` at the
//! shipped 1 kHz, an operator client that enables and runs the move. The
//! fault is scheduled in sim-umac for the servo cycle 0.7 s into the move
//! (`SIM FAULT AT n …`), and from that cycle on every reply to the daemon's
//! `SIM STEP` is held at a breakpoint (`SimHandle::break_at`) while the
//! test reads sim-umac's registers and the daemon's `status`: so the time
//! from the injection to the faulted axis safe, every output safe (DAC 0,
//! amplifier enable off) and the fault reported is counted in servo cycles
//! of simulated time, the same on every run and on any machine load. Then
//! the fault is cleared, `reset` (Idle, no restart) and `enable` again.
//! Each run prints one `FAULT-RESULT` table row. A fault before the
//! injection fails the run with its cause.

#![allow(dead_code)]

use std::net::SocketAddr;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use super::faults::{self, Daemon, DaemonSettings};
use super::socket_client::Client;

/// The daemons of a test binary run one at a time (2 loaded cores).
pub static SERIAL: Mutex<()> = Mutex::new(());

/// Into the short move at which the fault is injected (simulated time).
pub const INJECT_AFTER: Duration = Duration::from_millis(700);

/// Wall-clock patience for what the daemon does between two held replies
/// (a reconnection, a cycle): a backstop for a dead daemon, far above any
/// stall of a loaded machine; no outcome depends on it.
const PATIENCE: Duration = Duration::from_secs(20);

/// How a fault is injected and what it must lead to; every time is
/// simulated time from the injection.
#[derive(Debug, Clone, Copy)]
pub struct Scenario {
    pub name: &'static str,
    /// The sim-umac command that injects it (`SIM FAULT …`; the run
    /// schedules it with `SIM FAULT AT n …`).
    pub inject: &'static str,
    /// Acceptable fault codes (the first cause reported).
    pub causes: &'static [&'static str],
    /// The axis (1–8) the fault belongs to, if any: it must be zeroed first.
    pub axis: Option<usize>,
    /// Bound on the time to every output safe.
    pub safe_within: Duration,
    /// Bound on the time to the faulted axis safe.
    pub axis_within: Duration,
    /// Bound on the time to `status` reporting the fault.
    pub reported_within: Duration,
    /// The fault freezes the axis's encoder: releasing it steps the reading
    /// to the true position, an `encoder_jump` of its own when the step is
    /// beyond the daemon's bound (`encoder_jump_factor` × the axis's
    /// `max_speed` × the time since the last reading: at 500 Hz twice the
    /// 1 kHz bound).
    pub release_may_jump: bool,
    /// Bound on how far the faulted axis truly moves from the injection to
    /// the fault being reported (m or rad).
    pub moved_within: Option<f64>,
    /// Two axes joined by the tie rod whose twist (|difference| of their
    /// true positions, m or rad) must stay within the bound while braked.
    pub twist_within: Option<(usize, usize, f64)>,
}

impl Scenario {
    /// The bounds, written for the shipped 1 kHz, at another rate: a bound
    /// below 100 ms is a number of 1 ms periods (scaled whole); a longer
    /// one a fixed time (a stop ramp, a stall time) plus three periods.
    pub fn at_rate(&self, rate_hz: u32) -> Self {
        let period = Duration::from_secs_f64(1.0 / f64::from(rate_hz));
        let at_rate = |bound: Duration| {
            if bound < Duration::from_millis(100) {
                period.mul_f64(bound.as_secs_f64() / 1e-3)
            } else {
                bound - Duration::from_millis(3) + period * 3
            }
        };
        Self {
            safe_within: at_rate(self.safe_within),
            axis_within: at_rate(self.axis_within),
            reported_within: at_rate(self.reported_within),
            ..*self
        }
    }
}

/// What one run measured (simulated time from the injection).
#[derive(Debug, Clone)]
pub struct Outcome {
    pub cause: String,
    pub reason: String,
    pub axis_safe: Option<Duration>,
    pub all_safe: Duration,
    pub reported: Duration,
    /// How far the faulted axis truly moved from the injection to the fault
    /// being reported (m or rad).
    pub moved: Option<f64>,
    /// What recovery took (`reset → idle → enable`, …).
    pub recovery: String,
}

pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

/// Polls `status` until `ok` holds: a wait for the daemon (a link to come
/// up, a cycle to finish), never a measurement; `within` is wall-clock
/// patience for a dead daemon.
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

/// Sends `method` and returns its answer and `status` after it: the
/// daemon answers a loop command once the loop has published the cycle
/// that applied it, so that `status` is the state after that cycle (a
/// lockstep loop with nothing to do runs none after it).
pub async fn settled(c: &mut Client, method: &str) -> (Value, Value) {
    let r = c.call(method, json!({})).await;
    let s = c.ok("status", json!({})).await;
    (r, s)
}

fn axis_safe(sim: &sim_umac::SimHandle, axis: usize) -> bool {
    let m = sim.machine();
    let m = m.lock().expect("machine lock");
    m.controller.core.mem.dac(axis) == 0 && !m.controller.core.mem.amp_enable(axis)
}

/// Servo cycles since sim-umac's power-on.
pub fn cycles(sim: &sim_umac::SimHandle) -> u64 {
    sim.machine()
        .lock()
        .expect("machine lock")
        .controller
        .cycles()
}

/// Simulated time of `n` servo cycles.
pub fn servo_time(sim: &sim_umac::SimHandle, n: u64) -> Duration {
    let dt = sim.machine().lock().expect("machine lock").servo_period();
    Duration::from_secs_f64(n as f64 * dt)
}

/// Servo cycles in `d` of simulated time (rounded).
pub fn servo_cycles(sim: &sim_umac::SimHandle, d: Duration) -> u64 {
    let dt = sim.machine().lock().expect("machine lock").servo_period();
    (d.as_secs_f64() / dt).round() as u64
}

/// A started daemon in lockstep, linked and idle, with its sim.
pub struct Rig {
    pub sim: sim_umac::SimHandle,
    pub addr: SocketAddr,
    pub daemon: Daemon,
    pub dir: tempfile::TempDir,
    /// The daemon's configuration as it reads it.
    pub config: hcm_gateway::config::Config,
}

impl Rig {
    /// sim-umac in lockstep and a daemon on `settings`, which must be
    /// lockstep ([`DaemonSettings::lockstep`]).
    pub fn start(settings: &DaemonSettings) -> Self {
        assert!(settings.lockstep, "the rig runs the daemon in lockstep");
        let sim = faults::lockstep_sim_at_start(faults::start_of(faults::SHORT));
        let addr = sim.local_addr();
        let dir = tempfile::tempdir().expect("scratch directory");
        let (config, socket) = faults::write_config(dir.path(), addr, settings);
        let daemon = Daemon::start(
            std::path::Path::new(env!("CARGO_BIN_EXE_hcm-gateway")),
            &config,
            &socket,
        );
        let config = hcm_gateway::config::Config::load(&config).expect("the scratch configuration");
        Self {
            sim,
            addr,
            daemon,
            dir,
            config,
        }
    }

    /// `method` sent while the test holds the simulated clock: the daemon's
    /// loop is let through one exchange at a time until the call returns,
    /// so a move cannot end (nor time pass by more than the call's few
    /// cycles) while the call is on its way. A break must be armed (the
    /// loop runs); it is disarmed when the call is answered.
    pub fn call_stepping(&self, method: &'static str, params: Value) -> Value {
        let socket = self.daemon.socket.clone();
        let call = std::thread::spawn(move || {
            runtime().block_on(async {
                let mut c = Client::connect(&socket).await;
                c.call(method, params).await
            })
        });
        let end = Instant::now() + PATIENCE;
        while !call.is_finished() {
            if let Some(hit) = self.sim.wait_break(Duration::from_millis(5)) {
                self.sim.resume(Some(hit + 1));
            }
            assert!(Instant::now() < end, "`{method}` not answered");
        }
        self.sim.clear_break();
        call.join().expect("the call's thread")
    }
}

/// Enables and starts the short move with a break armed [`INJECT_AFTER`]
/// into it, and schedules `inject` (`SIM FAULT …`) for that same servo
/// cycle. Returns (the injection's cycle, the cycle the daemon's step reply
/// is held at: the end of the exchange that ran it). Any fault before it
/// fails the test with its cause.
pub fn start_moving(
    rt: &tokio::runtime::Runtime,
    c: &mut Client,
    rig: &Rig,
    inject: Option<&str>,
) -> (u64, u64) {
    rt.block_on(async {
        status_until(c, PATIENCE, |s| {
            s["state"] == "idle" && s["link_up"] == true
        })
        .await;
        let (r, s) = settled(c, "enable").await;
        assert_eq!(r["result"]["state"], "enabled", "{r}");
        assert_eq!(s["state"], "enabled", "a fault before the injection: {s}");
    });
    // Enabled and holding: the lockstep loop runs no cycle, the simulated
    // clock stands still until `run`.
    let start = cycles(&rig.sim);
    let at = start + servo_cycles(&rig.sim, INJECT_AFTER);
    if let Some(inject) = inject {
        let rest = inject
            .strip_prefix("SIM FAULT ")
            .expect("a SIM FAULT command");
        faults::sim_command(rig.addr, &format!("SIM FAULT AT {at} {rest}"));
    }
    rig.sim.break_at(at);
    rt.block_on(async {
        let r = c.call("run", json!({ "trajectory": "short" })).await;
        assert_eq!(r["result"]["state"], "running", "{r}");
    });
    let hit = rig
        .sim
        .wait_break(PATIENCE)
        .expect("the daemon did not step to the injection");
    let s = rt.block_on(c.ok("status", json!({})));
    assert_eq!(s["state"], "running", "a fault before the injection: {s}");
    assert!(
        !faults::outputs_safe(&rig.sim),
        "amplifiers are off while running"
    );
    (at, hit)
}

/// Runs `scenario`; panics on a wrong state, cause or a missed bound.
pub fn run(scenario: &Scenario) -> Outcome {
    run_with(scenario, &DaemonSettings::lockstep())
}

/// What the held replies from the injection on showed: the first held
/// reply (servo cycles since power-on) at which each held.
struct Seen {
    axis_safe: Option<u64>,
    all_safe: Option<u64>,
    reported: Option<(u64, Value)>,
    q_reported: [f64; 8],
}

/// Holds every step reply from `hit` on until the faulted axis and every
/// output are safe and `status` reports the fault, or `limit` servo cycles
/// past `at` (then what was not seen stays `None`); returns with the last
/// reply still held.
fn watch(
    rt: &tokio::runtime::Runtime,
    c: &mut Client,
    rig: &Rig,
    axis: Option<usize>,
    (at, mut hit): (u64, u64),
    limit: u64,
) -> Seen {
    let mut seen = Seen {
        axis_safe: None,
        all_safe: None,
        reported: None,
        q_reported: [0.0; 8],
    };
    loop {
        // The registers as this exchange's writes left them; `status` as
        // the daemon's previous cycle left it.
        if let Some(k) = axis {
            if seen.axis_safe.is_none() && axis_safe(&rig.sim, k) {
                seen.axis_safe = Some(hit);
            }
        }
        if seen.all_safe.is_none() && faults::outputs_safe(&rig.sim) {
            seen.all_safe = Some(hit);
        }
        if seen.reported.is_none() {
            let s = rt.block_on(c.ok("status", json!({})));
            if s["state"] == "fault" {
                let m = rig.sim.machine();
                let m = m.lock().expect("machine lock");
                seen.q_reported = std::array::from_fn(|i| m.plant().state().q[i]);
                seen.reported = Some((hit, s));
            }
        }
        let done = seen.reported.is_some()
            && seen.all_safe.is_some()
            && (axis.is_none() || seen.axis_safe.is_some());
        if done || hit > at + limit {
            // Still held: the fault is cleared before the daemon goes on.
            return seen;
        }
        rig.sim.resume(Some(hit + 1));
        match rig.sim.wait_break(PATIENCE) {
            Some(next) => hit = next,
            None => {
                rig.sim.clear_break();
                return seen;
            }
        }
    }
}

/// [`run`] with the daemon configured by `settings` (lockstep).
pub fn run_with(scenario: &Scenario, settings: &DaemonSettings) -> Outcome {
    let scenario = &scenario.at_rate(settings.rate_hz);
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let rt = runtime();
    let rig = Rig::start(settings);
    let mut c = rt.block_on(Client::connect(&rig.daemon.socket));
    let (at, hit) = start_moving(&rt, &mut c, &rig, Some(scenario.inject));
    let q_at_injection: [f64; 8] = {
        let m = rig.sim.machine();
        let m = m.lock().expect("machine lock");
        std::array::from_fn(|i| m.plant().state().q[i])
    };
    let longest = scenario
        .safe_within
        .max(scenario.axis_within)
        .max(scenario.reported_within);
    let limit = servo_cycles(&rig.sim, longest) + 1;
    let seen = watch(&rt, &mut c, &rig, scenario.axis, (at, hit), limit);
    let since = |cycle: u64| servo_time(&rig.sim, cycle - at);

    let (reported_at, s) = seen.reported.unwrap_or_else(|| {
        panic!(
            "{}: no fault reported within {:?} of simulated time: {}; log:\n{}",
            scenario.name,
            scenario.reported_within,
            rt.block_on(c.ok("status", json!({}))),
            rig.daemon.log_text()
        )
    });
    let reported = since(reported_at);
    let cause = s["fault"]["code"].as_str().unwrap_or("").to_string();
    let reason = s["fault"]["reason"].as_str().unwrap_or("").to_string();
    assert!(
        scenario.causes.contains(&cause.as_str()),
        "{}: cause {cause} ({reason}), wanted one of {:?}; log:\n{}",
        scenario.name,
        scenario.causes,
        rig.daemon.log_text()
    );
    assert!(
        reported <= scenario.reported_within,
        "{}: fault reported after {reported:?}, bound {:?}",
        scenario.name,
        scenario.reported_within
    );
    let all_safe = since(seen.all_safe.unwrap_or_else(|| {
        panic!(
            "{}: outputs not safe {longest:?} after the fault: DACs {:?}",
            scenario.name,
            faults::dacs(&rig.sim)
        )
    }));
    assert!(
        all_safe <= scenario.safe_within,
        "{}: every output safe after {all_safe:?}, bound {:?}",
        scenario.name,
        scenario.safe_within
    );
    let axis_safe = scenario.axis.map(|_| {
        let a = since(
            seen.axis_safe
                .unwrap_or_else(|| panic!("{}: the faulted axis was never zeroed", scenario.name)),
        );
        assert!(
            a <= scenario.axis_within,
            "{}: faulted axis safe after {a:?}, bound {:?}",
            scenario.name,
            scenario.axis_within
        );
        a
    });
    let moved = scenario
        .axis
        .map(|k| (seen.q_reported[k - 1] - q_at_injection[k - 1]).abs());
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

    let recovery = recover(&rt, &mut c, &rig, scenario);
    let outcome = Outcome {
        cause,
        reason,
        axis_safe,
        all_safe,
        reported,
        moved,
        recovery,
    };
    print_row(scenario, &outcome);
    outcome
}

/// Recovery without a restart: clear the fault at its source while the
/// daemon's step reply is still held (so every later exchange is clean:
/// a reply held late is released at the next step), let the daemon go on,
/// reset, enable again; returns the path taken.
fn recover(rt: &tokio::runtime::Runtime, c: &mut Client, rig: &Rig, scenario: &Scenario) -> String {
    let jumps = scenario.release_may_jump && {
        let k = scenario.axis.expect("a frozen encoder has an axis") - 1;
        let frozen = rt.block_on(c.ok("status", json!({})))["position"][k]
            .as_f64()
            .expect("a position");
        let truth = {
            let m = rig.sim.machine();
            let m = m.lock().expect("machine lock");
            m.plant().state().q[k]
        };
        // The daemon judges the step against the most time that can have
        // passed since its last reading: that was the reply held at the
        // break, taken no earlier than its request a period before the
        // cycle it arrived in, so two periods.
        let bound = rig.config.safety.encoder_jump_factor
            * rig.config.axes[k].max_speed
            * 2.0
            * rig.config.period().as_secs_f64();
        let step = (truth - frozen).abs();
        println!(
            "FROZEN-RELEASE | axis {} | step {:.2} mm | bound {:.2} mm |",
            k + 1,
            step * 1e3,
            bound * 1e3
        );
        step > bound
    };
    faults::sim_command(rig.addr, "SIM FAULT CLEAR");
    rig.sim.clear_break();
    rt.block_on(async {
        let s = status_until(c, PATIENCE, |s| s["link_up"] == true).await;
        assert_eq!(
            s["state"], "fault",
            "a reconnect never clears the fault: {s}"
        );
        let mut path = vec!["reset → idle"];
        let (r, mut s) = settled(c, "reset").await;
        assert_eq!(r["result"]["state"], "idle", "{r}");
        if jumps {
            // The encoder frozen during the fault jumps to the true
            // position when released: read in the reset's own cycle, a
            // step beyond the bound is a fault of its own (encoder_jump,
            // seen while idle). Within it, reset goes straight to idle.
            assert_eq!(s["state"], "fault", "{s}");
            assert_eq!(s["fault"]["code"], "encoder_jump", "{s}");
            let (r, again) = settled(c, "reset").await;
            assert_eq!(r["result"]["state"], "idle", "{r}");
            s = again;
            path = vec!["`encoder_jump` on release", "reset → idle"];
        }
        assert_eq!(s["state"], "idle", "{s}");
        let (e, s) = enable_holding(c).await;
        assert_eq!(e["result"]["state"], "enabled", "enable after reset: {e}");
        assert!(
            s["state"] == "enabled" && !faults::outputs_safe(&rig.sim),
            "enable after reset powers the amplifiers: {s}, DACs {:?}",
            faults::dacs(&rig.sim)
        );
        assert_eq!(c.ok("disable", json!({})).await["state"], "idle");
        path.push("enable → enabled");
        path.join(", ")
    })
}

/// `enable`, then once more: a lockstep loop that holds runs no cycle, so
/// the outputs the first `enable`'s cycle computed reach the controller
/// with the exchange of the second's (a no-op in Enabled). Returns the
/// first answer and the status after the second's cycle.
pub async fn enable_holding(c: &mut Client) -> (Value, Value) {
    let (e, _) = settled(c, "enable").await;
    let (_, s) = settled(c, "enable").await;
    (e, s)
}

/// One table row (collected by `grep FAULT-RESULT`); times are simulated.
pub fn print_row(scenario: &Scenario, o: &Outcome) {
    let ms = |d: Duration| format!("{:.1} ms", d.as_secs_f64() * 1e3);
    println!(
        "FAULT-RESULT | {} | `{}` | {} | {} ({}) | axis: {} | all: {} (bound {}) | reported {} | moved {} | {} |",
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
        o.recovery,
    );
}
