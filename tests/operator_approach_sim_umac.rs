//! `approach` end to end: sim-umac powered on at zero position (not the
//! dip's start), the daemon's gateway with the paper's ABSMC+NDO over
//! loopback TCP, in lockstep timing with the shipped limits. `run dip` is
//! refused there; `approach dip` moves every axis to the dip's start within
//! its approach speed, under the same safety as a trajectory (a `stop`
//! during it comes to rest and holds), ends enabled and holding at the
//! start, and `run dip` is accepted afterwards. Every cycle is recorded, so
//! speeds and positions are judged on the simulated trajectory itself; the
//! `stop` lands at a fixed instant of simulated time (the loop's command
//! point), so two runs are the same run.

#[path = "support/recorded.rs"]
mod recorded;
#[path = "support/socket_client.rs"]
mod socket_client;

use std::time::{Duration, Instant};

use hcm_gateway::config::{Config, Timing, AXES};
use hcm_gateway::daemon::approach::{Approach, ApproachLimits};
use hcm_gateway::daemon::mechanism::{MechanismController, ModelTrajectory};
use hcm_gateway::daemon::{Gateway, GatewayOptions, LoopRecord, Trajectory};
use hcm_gateway::operator::{OperatorServer, ServerSettings};
use hcm_gateway::safety::State;
use serde_json::{json, Value};
use sim_umac::{SimConfig, TimingMode};
use socket_client::Client;

/// A wall-clock backstop for "this never happened", far beyond any wait a
/// loaded machine makes: every wait here is for simulated seconds, which a
/// lockstep loop runs faster than real time even beside two CPU hogs.
const NEVER: Duration = Duration::from_secs(60);

/// Where along the first approach (a fraction of its planned duration) the
/// `stop` is applied.
const STOP_AT: f64 = 0.4;

async fn wait_for(c: &mut Client, what: &str, ok: impl Fn(&Value) -> bool) -> Value {
    let end = Instant::now() + NEVER;
    loop {
        let s = c.ok("status", json!({})).await;
        if ok(&s) {
            return s;
        }
        assert!(Instant::now() < end, "{what} never happened: {s}");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

fn positions(s: &Value) -> [f64; AXES] {
    std::array::from_fn(|a| s["position"][a].as_f64().unwrap())
}

/// Every record up to the loop's current cycle.
async fn records(gateway: &Gateway, c: &mut Client) -> Vec<LoopRecord> {
    recorded::records(gateway, c, NEVER).await
}

#[test]
fn approach_brings_the_machine_to_the_start_and_run_is_accepted() {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
        .block_on(approach());
}

async fn approach() {
    let mut sim_config = SimConfig::shipped();
    assert_eq!(sim_config.file.plant.initial_position, [0.0; AXES]);
    sim_config.file.server.listen = "127.0.0.1:0".parse().unwrap();
    sim_config.file.timing.mode = TimingMode::Lockstep;
    let sim = sim_umac::spawn(sim_config).unwrap();

    let dir = tempfile::tempdir().unwrap();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml");
    let mut config = Config::load(&path).unwrap();
    config.umac.address = sim.local_addr().to_string();
    config.umac.reconnect_backoff_initial_ms = 10;
    config.rt.mlockall = false;
    config.rt.timing = Timing::Lockstep;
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
    // The approach from the power-on position, as the loop will plan it
    // (from the measured position, within a count of zero).
    let limits = ApproachLimits::from_config(&config);
    let period = config.period().as_secs_f64();
    let planned = Approach::plan([0.0; AXES], start, &limits, period).duration();
    assert!(planned > 1.0, "a {planned} s approach");
    let controller = MechanismController::configured(&config).unwrap();
    let gateway = Gateway::start_with(
        &config,
        Box::new(controller),
        vec![Box::new(dip)],
        MechanismController::configured_factory(&config),
        GatewayOptions {
            record_capacity: Some(1 << 15),
            // Simulated time stands still until `approach` (idle and
            // enabled are quiescent): this is that far into it.
            lockstep_command_point: Some(Duration::from_secs_f64(STOP_AT * planned)),
            ..GatewayOptions::default()
        },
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

    wait_for(&mut c, "idle with the link up", |s| {
        s["state"] == "idle" && s["link_up"] == true
    })
    .await;
    let (code, msg) = c.err("approach", json!({ "trajectory": "dip" })).await;
    assert_eq!(code, -32000, "not before enable: {msg}");
    assert!(msg.contains("send `enable` first"), "{msg}");
    assert_eq!(c.ok("enable", json!({})).await["state"], "enabled");
    let here = positions(&c.ok("status", json!({})).await);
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
    let s = c.ok("status", json!({})).await;
    assert_eq!(s["approaching"], true, "{s}");
    assert_eq!(s["trajectory"], "dip", "{s}");
    let end = Instant::now() + NEVER;
    while !gateway.shared.waiting_for_command() {
        assert!(
            Instant::now() < end,
            "the loop never reached its command point"
        );
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    assert_eq!(c.ok("stop", json!({})).await["state"], "stopping");
    let s = wait_for(&mut c, "the end of the stop", |s| {
        s["state"] == "fault" || s["state"] == "enabled"
    })
    .await;
    assert_eq!(s["state"], "enabled", "{s}");
    assert_eq!(s["approaching"], false, "{s}");
    let stopped = positions(&s);
    let stop = records(&gateway, &mut c).await;
    let stop_at = stop
        .iter()
        .find(|r| r.state == State::Stopping)
        .expect("a stopping cycle");
    // Applied at the command point, as planned: part way along.
    let planned_at = Duration::from_secs_f64(STOP_AT * planned);
    assert!(
        stop_at.time >= planned_at && stop_at.time < planned_at + config.period(),
        "the stop applied at {:?}, the command point is {planned_at:?}",
        stop_at.time
    );
    assert!(
        (stopped[far] - here[far]).abs() > 0.2 * (start[far] - here[far]).abs()
            && (stopped[far] - start[far]).abs() > 0.2 * (start[far] - here[far]).abs(),
        "axis {} stopped part way: from {} to {}, at {}",
        far + 1,
        here[far],
        start[far],
        stopped[far]
    );
    println!(
        "approach of {planned:.3} s planned; stopped at {:?}: axis {} at {:.4} from {:.4} to {:.4}",
        stop_at.time,
        far + 1,
        stopped[far],
        here[far],
        start[far]
    );
    let (code, _) = c.err("run", json!({ "trajectory": "dip" })).await;
    assert_eq!(code, -32000, "still not at the start");

    // The whole approach, every cycle of it.
    let before = records(&gateway, &mut c).await.last().unwrap().cycle;
    assert_eq!(
        c.ok("approach", json!({ "trajectory": "dip" })).await["state"],
        "running"
    );
    let (code, _) = c.err("run", json!({ "trajectory": "dip" })).await;
    assert_eq!(code, -32000, "no run while approaching");
    let s = wait_for(&mut c, "the end of the approach", |s| {
        s["state"] == "fault" || (s["state"] == "enabled" && s["trajectory"].is_null())
    })
    .await;
    assert_eq!(s["state"], "enabled", "{s}");
    let whole = records(&gateway, &mut c).await;
    let moving: Vec<&LoopRecord> = whole
        .iter()
        .filter(|r| r.cycle > before && r.trajectory.is_some())
        .collect();
    assert!(moving.len() > 1000, "{} cycles", moving.len());
    assert!(
        moving.iter().all(|r| r.state == State::Running),
        "tracked to the end"
    );
    // The reference never exceeds an axis's approach speed: the difference
    // of two samples is the speed at some instant between them.
    for pair in moving.windows(2) {
        let dt = (pair[1].time - pair[0].time).as_secs_f64();
        assert_eq!(pair[1].time - pair[0].time, config.period());
        for (axis, a) in config.axes.iter().enumerate() {
            let speed = (pair[1].desired[axis] - pair[0].desired[axis]).abs() / dt;
            assert!(
                speed <= a.approach_speed() * (1.0 + 1e-9),
                "axis {}: {speed} > {} at {:?}",
                axis + 1,
                a.approach_speed(),
                pair[1].time
            );
        }
    }
    let last = moving.last().unwrap();
    let at = positions(&s);
    println!(
        "the rest of the approach: {} cycles; axis {} holds at {:.5} for {:.5}",
        moving.len(),
        far + 1,
        at[far],
        start[far]
    );
    for (axis, a) in config.axes.iter().enumerate() {
        assert!(
            (last.desired[axis] - start[axis]).abs() < 1e-9,
            "axis {}: the reference ends at {} for the start {}",
            axis + 1,
            last.desired[axis],
            start[axis]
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
    let s = c.ok("status", json!({})).await;
    assert_eq!(s["approaching"], false, "{s}");
    assert_eq!(c.ok("estop", json!({})).await["state"], "fault");
    // The dip ran from its start until the estop, and only the estop
    // ended it.
    let run = records(&gateway, &mut c).await;
    let estop = run
        .iter()
        .position(|r| r.state == State::Fault)
        .expect("the estop's cycle");
    assert!(run[..estop].iter().any(|r| r.trajectory.is_some()));
    assert!(
        run[..estop].iter().all(|r| r.state == State::Running),
        "the dip ran until the estop"
    );
    gateway.stop();
    sim.shutdown();
}
