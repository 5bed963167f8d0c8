//! A whole gateway cycle allocates nothing: the UMAC exchange against
//! sim-umac, the encoder unwrap, the paper's ABSMC+NDO with its estimator,
//! the safety check, the snapshot and telemetry, counted with a global
//! allocator while the machine is enabled and holding, in both cyclic modes.
//! In lockstep timing with the shipped limits: what is counted does not
//! depend on the wall clock, and the loop's stall (`LoopStall`, simulated
//! time) comes at the same cycle in every run.

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

use std::time::{Duration, Instant};

use hcm_gateway::config::{Config, CyclicMode, Timing};
use hcm_gateway::daemon::cycle::{ControllerSwap, GatewayCycle, LoopCommand, LoopState};
use hcm_gateway::daemon::mechanism::{MechanismController, ModelTrajectory};
use hcm_gateway::link::{LinkSupervisor, Pacing};
use hcm_gateway::rt::{LockstepClock, LockstepPacer, LoopConfig, LoopRunner, LoopStall};
use hcm_gateway::safety::{Event, State};
use sim_umac::{SimConfig, TimingMode};

/// When the loop is held off: half-way through the 300 counted cycles,
/// which start after the link-up (2 cycles) and the enable (50).
const STALL_AT: Duration = Duration::from_millis(52 + 150);

#[test]
fn a_gateway_cycle_with_the_paper_controller_allocates_nothing() {
    gateway_cycles_allocate_nothing(CyclicMode::Ascii);
}

#[test]
fn a_gateway_cycle_in_dpram_mode_allocates_nothing() {
    gateway_cycles_allocate_nothing(CyclicMode::Dpram);
}

fn gateway_cycles_allocate_nothing(mode: CyclicMode) {
    let mut sim_config = SimConfig::shipped();
    sim_config.file.server.listen = "127.0.0.1:0".parse().unwrap();
    sim_config.file.timing.mode = TimingMode::Lockstep;
    let sim = sim_umac::spawn(sim_config).unwrap();

    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml");
    let mut config = Config::load(&path).unwrap();
    config.umac.address = sim.local_addr().to_string();
    config.rt.timing = Timing::Lockstep;
    config.umac.cyclic_mode = mode;
    config.trajectories.clear();

    let hcm = hcm_model::HcmConfig::shipped();
    let controller = MechanismController::configured(&config).unwrap();
    let pacing = Pacing::Lockstep {
        period: config.period(),
    };
    let (supervisor, port) =
        LinkSupervisor::spawn_paced(config.umac.clone(), config.axes.clone(), pacing).unwrap();
    // The link is set up before the first cycle, so the cycles below come
    // at the same loop times in every run.
    let end = Instant::now() + Duration::from_secs(60);
    while !port.has_link() {
        assert!(Instant::now() < end, "no link");
        std::thread::sleep(Duration::from_millis(2));
    }
    let (ack_tx, mut acks) = rtrb::RingBuffer::new(16);
    let (_swap_tx, swap_rx) = rtrb::RingBuffer::new(1);
    let (retired_tx, _retired_rx) = rtrb::RingBuffer::new(1);
    let cycle = GatewayCycle::new(
        &config,
        port,
        Box::new(controller),
        vec![Box::new(ModelTrajectory(hcm_model::Trajectory::shipped_for(&hcm))) as _],
        ack_tx,
        ControllerSwap {
            swaps: swap_rx,
            retired: retired_tx,
        },
    );
    // The loop held off for 12 ms half-way through the counted cycles:
    // the next cycle comes after skipped periods (estimator and observer
    // over 13 ms).
    let stall = LoopStall {
        at: STALL_AT,
        length: Duration::from_millis(12),
    };
    let clock = LockstepClock::new();
    let (mut runner, mut ends) = LoopRunner::new(
        LoopConfig::new(config.period()),
        cycle,
        LockstepPacer::new(clock.clone()).with_stall(Some(stall)),
        LoopState::default(),
    );

    // The link handed over in the first cycle, read in the next.
    for _ in 0..2 {
        runner.step();
    }
    assert_eq!(runner.cycle().safety().state(), State::Idle);
    ends.commands
        .push(LoopCommand::Event {
            id: 1,
            event: Event::Enable,
        })
        .unwrap();
    for _ in 0..50 {
        runner.step();
    }
    let ack = acks.pop().unwrap();
    assert_eq!(ack.result, Ok(State::Enabled));

    let counted = clock.now();
    assert!(
        counted < STALL_AT && STALL_AT < counted + Duration::from_millis(200),
        "the stall at {STALL_AT:?} must come during the cycles counted from {counted:?}"
    );
    let n = counting_alloc::allocations_in(|| {
        for _ in 0..300 {
            runner.step();
        }
    });
    assert_eq!(n, 0, "300 gateway cycles ({mode:?}) allocated {n} times");
    assert_eq!(runner.stats().skipped_periods, 12, "the stall's periods");
    counting_alloc::assert_counter_works();
    let snap = ends.snapshot.read();
    assert_eq!(
        snap.state.state,
        Some(State::Enabled),
        "{:?}",
        snap.state.fault
    );
    assert!(snap.timing.exchange.count > 0);

    // The approach to the dip's start: planned and followed without
    // allocating either.
    ends.commands
        .push(LoopCommand::Approach {
            id: 2,
            trajectory: 0,
        })
        .unwrap();
    let n = counting_alloc::allocations_in(|| {
        for _ in 0..300 {
            runner.step();
        }
    });
    assert_eq!(n, 0, "300 approach cycles allocated {n} times");
    assert_eq!(acks.pop().unwrap().result, Ok(State::Running));
    let snap = ends.snapshot.read();
    assert!(snap.state.approaching, "{:?}", snap.state);
    while ends.telemetry.pop().is_ok() {}
    supervisor.stop();
    sim.shutdown();
}
