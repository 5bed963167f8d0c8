//! A whole gateway cycle allocates nothing: the UMAC exchange against
//! sim-umac, the encoder unwrap, the paper's ABSMC+NDO with its estimator,
//! the safety check, the snapshot and telemetry, counted with a global
//! allocator while the machine is enabled and holding, in both cyclic modes.

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

use std::time::{Duration, Instant};

use hcm_gateway::config::{Config, CyclicMode};
use hcm_gateway::daemon::cycle::{ControllerSwap, GatewayCycle, LoopCommand, LoopState};
use hcm_gateway::daemon::paper::{ModelTrajectory, PaperController};
use hcm_gateway::link::LinkSupervisor;
use hcm_gateway::rt::{LoopConfig, LoopRunner, MonotonicPacer};
use hcm_gateway::safety::{Event, State};
use sim_umac::{SimConfig, TimingMode};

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
    sim_config.file.timing.mode = TimingMode::Realtime;
    // Above the load sharing the machine, as a UMAC (the loop here is this
    // test's thread, at normal priority).
    sim_config.file.timing.fifo_priority = Some(70);
    let sim = sim_umac::spawn(sim_config).unwrap();

    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml");
    let mut config = Config::load(&path).unwrap();
    config.umac.address = sim.local_addr().to_string();
    // The shipped 1 kHz (at 500 Hz the law holds the wheels in a period-2
    // limit cycle that a stall of this thread turned into an encoder_jump
    // while holding); this test counts allocations, so late replies and
    // overruns of a normal-priority thread are given room.
    config.umac.exchange_deadline_us = 900;
    config.umac.missed_cycle_limit = 50;
    config.safety.overrun_streak_limit = 50;
    config.rt.rate_hz = 1000;
    config.umac.cyclic_mode = mode;
    config.trajectories.clear();

    let hcm = hcm_model::HcmConfig::shipped();
    let controller = PaperController::new(&config.controller, &hcm, config.estimator()).unwrap();
    let (supervisor, port) =
        LinkSupervisor::spawn(config.umac.clone(), config.axes.clone()).unwrap();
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
    let (mut runner, mut ends) = LoopRunner::new(
        LoopConfig::new(config.period()),
        cycle,
        MonotonicPacer::new(),
        LoopState::default(),
    );

    // Until the supervisor hands the link over.
    let end = Instant::now() + Duration::from_secs(5);
    while runner.cycle().safety().state() != State::Idle {
        runner.step();
        assert!(Instant::now() < end, "no link");
    }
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

    let n = counting_alloc::allocations_in(|| {
        for k in 0..300 {
            if k == 150 {
                // The loop held off for 12 ms: the next cycle comes after
                // skipped periods (estimator and observer over 13 ms).
                std::thread::sleep(Duration::from_millis(12));
            }
            runner.step();
        }
    });
    assert_eq!(n, 0, "300 gateway cycles ({mode:?}) allocated {n} times");
    assert!(runner.stats().skipped_periods > 0, "no stall was seen");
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
