//! The daemon in lockstep timing against sim-umac: each cycle steps the
//! simulated servo clock so that plant time advances exactly one control
//! period per cycle on average; two identical runs end in bit-identical
//! plant states (in both cyclic modes); a controller that cannot be stepped (sim-umac on its wall
//! clock, like a real UMAC) is refused at link set-up, naming `rt.timing`.

#[path = "support/dip_run.rs"]
mod dip_run;

use std::time::Duration;

use hcm_gateway::config::{CyclicMode, Timing};
use hcm_gateway::harness::{embedded_config, SessionOptions, SimSession};
use hcm_gateway::link::{establish_paced, Connection, LinkError, Pacing, ServoSteps};
use hcm_gateway::operator::Call;
use sim_umac::{SimConfig, TimingMode};

/// Seconds of the dip each run covers.
const RUN_S: f64 = 1.0;

fn sim_query(addr: std::net::SocketAddr, command: &str) -> String {
    let mut conn = Connection::connect(addr, Duration::from_secs(2)).expect("connect");
    conn.command(&format!("I3=2 I6=1 {command}"), Duration::from_secs(2))
        .unwrap_or_else(|e| panic!("{command}: {e}"))
}

/// What one lockstep run ends with: sim-umac's true state of every axis
/// (shortest exact f64 text), its servo cycles, the loop's cycle count and
/// the gateway's measured positions.
#[derive(Debug, PartialEq)]
struct RunEnd {
    truth: Vec<String>,
    servo_cycles: u64,
    loop_cycles: u64,
    position: Vec<u64>,
}

fn lockstep_run(mode: CyclicMode) -> (RunEnd, Duration) {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let session = SimSession::start(&SessionOptions {
            timing: Timing::Lockstep,
            cyclic_mode: Some(mode),
            duration: Some(RUN_S),
            ..SessionOptions::default()
        })
        .expect("session");
        session.wait_idle(Duration::from_secs(10)).await.unwrap();
        // An operator pause: simulated time must not run on meanwhile.
        tokio::time::sleep(Duration::from_millis(50)).await;
        session.call("enable", Call::Enable).await.unwrap();
        tokio::time::sleep(Duration::from_millis(30)).await;
        let (status, wall) = dip_run::run_dip(&session, Duration::from_secs(60)).await;
        // Held afterwards: the clock stands still while nothing is asked.
        tokio::time::sleep(Duration::from_millis(50)).await;
        let after = session.status().await.unwrap();
        assert_eq!(after.cycle, status.cycle, "cycles ran while holding");

        let addr = session.sim_addr;
        let truth = (1..=8)
            .flat_map(|k| {
                sim_query(addr, &format!("SIM STATE {k}"))
                    .lines()
                    .map(str::to_string)
                    .collect::<Vec<_>>()
            })
            .collect();
        let servo_cycles = sim_query(addr, "SIM CYCLES").trim().parse().unwrap();
        let position = status.position.iter().map(|p| p.to_bits()).collect();
        let loop_cycles = status.cycle + 1;
        session.shutdown().await;
        (
            RunEnd {
                truth,
                servo_cycles,
                loop_cycles,
                position,
            },
            wall,
        )
    })
}

#[test]
fn lockstep_runs_step_one_control_period_per_cycle_and_repeat_bit_for_bit() {
    steps_one_control_period_per_cycle_and_repeats_bit_for_bit(CyclicMode::Ascii);
}

#[test]
fn lockstep_runs_repeat_bit_for_bit_in_dpram_mode() {
    steps_one_control_period_per_cycle_and_repeats_bit_for_bit(CyclicMode::Dpram);
}

fn steps_one_control_period_per_cycle_and_repeats_bit_for_bit(mode: CyclicMode) {
    let (first, wall) = lockstep_run(mode);
    let (second, _) = lockstep_run(mode);
    assert_eq!(
        first, second,
        "{mode:?}: two identical lockstep runs differ"
    );

    // Every loop cycle exchanged once and stepped the servo clock by the
    // rounded running total of control periods.
    let period = embedded_config().unwrap().period();
    let mut steps = ServoSteps::new(3_713_992, period).unwrap();
    for _ in 0..first.loop_cycles {
        steps.next_count();
    }
    assert_eq!(first.servo_cycles, steps.stepped());
    let plant_s = first.servo_cycles as f64 * 3_713_992.0 / 8_388_608.0 / 1000.0;
    let loop_s = first.loop_cycles as f64 * period.as_secs_f64();
    assert!(
        (plant_s - loop_s).abs() <= 0.5 * 3_713_992.0 / 8_388_608.0 / 1000.0 + 1e-12,
        "plant time {plant_s} s vs loop time {loop_s} s"
    );
    // Link-up, enable and run each take one cycle; the run is RUN_S long.
    let run_cycles = (RUN_S / period.as_secs_f64()).round() as u64;
    assert!(
        first.loop_cycles >= run_cycles && first.loop_cycles <= run_cycles + 5,
        "{} loop cycles for a {RUN_S} s run",
        first.loop_cycles
    );
    println!(
        "lockstep {mode:?}: {} cycles ({loop_s:.3} s simulated) in {wall:?} wall, {:.2}× real time",
        first.loop_cycles,
        RUN_S / wall.as_secs_f64()
    );
}

#[test]
fn lockstep_is_refused_against_a_controller_on_its_own_clock() {
    let mut sim_config = SimConfig::shipped();
    sim_config.file.server.listen = "127.0.0.1:0".parse().unwrap();
    sim_config.file.timing.mode = TimingMode::Realtime;
    let sim = sim_umac::spawn(sim_config).unwrap();
    let mut config = embedded_config().unwrap();
    config.umac.address = sim.local_addr().to_string();
    let pacing = Pacing::Lockstep {
        period: config.period(),
    };
    let e = establish_paced(&config.umac, &config.axes, pacing).unwrap_err();
    assert!(matches!(e, LinkError::Lockstep { .. }), "{e:?}");
    let message = e.to_string();
    assert!(
        message.contains("rt.timing") && message.contains("ERR001"),
        "{message}"
    );
    // The same controller is fine for realtime pacing.
    assert!(establish_paced(
        &config.umac,
        &config.axes,
        Pacing::Realtime {
            period: config.period()
        }
    )
    .is_ok());
    sim.shutdown();
}
