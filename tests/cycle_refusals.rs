//! The gateway cycle's refusals name their own cause: a trajectory index
//! the table does not have, and a controller swap with no controller
//! waiting in the swap ring, whatever the machine's state.

use std::time::{Duration, Instant};

use hcm_gateway::config::{Config, AXES};
use hcm_gateway::daemon::cycle::{
    Ack, ControllerSwap, GatewayCycle, LoopCommand, LoopController, Measured, Reference,
};
use hcm_gateway::link::LinkSupervisor;
use hcm_gateway::rt::{Cycle, CycleContext};
use hcm_gateway::safety::{Refusal, State};

/// A controller that outputs nothing.
struct Still;

impl LoopController for Still {
    fn step(&mut self, _: &Measured, _: &Reference, _: f64, _: f64) -> [f64; AXES] {
        [0.0; AXES]
    }
    fn applied(&mut self, _: &[f64; AXES]) {}
    fn reset(&mut self) {}
}

/// A cycle whose supervisor has no UMAC to reach (it stays Disconnected),
/// with no trajectories and an empty swap ring.
fn disconnected_cycle() -> (GatewayCycle, rtrb::Consumer<Ack>, LinkSupervisor) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml");
    let mut config = Config::load(&path).unwrap();
    // Port 1 on loopback: nothing listens, every connect is refused.
    config.umac.address = "127.0.0.1:1".into();
    let (supervisor, port) =
        LinkSupervisor::spawn(config.umac.clone(), config.axes.clone(), config.period()).unwrap();
    let (ack_tx, acks) = rtrb::RingBuffer::new(4);
    let (_swap_tx, swap_rx) = rtrb::RingBuffer::new(1);
    let (retired_tx, _retired_rx) = rtrb::RingBuffer::new(1);
    let cycle = GatewayCycle::new(
        &config,
        port,
        Box::new(Still),
        Vec::new(),
        ack_tx,
        ControllerSwap {
            swaps: swap_rx,
            retired: retired_tx,
        },
    );
    (cycle, acks, supervisor)
}

fn context() -> CycleContext {
    CycleContext {
        cycle: 0,
        deadline: Duration::ZERO,
        now: Duration::ZERO,
        period: Duration::from_millis(1),
        overrun_streak: 0,
        woke: Instant::now(),
        lockstep: false,
    }
}

/// One cycle carrying `command`, as the runner runs it; its answer.
fn answer(cycle: &mut GatewayCycle, acks: &mut rtrb::Consumer<Ack>, command: LoopCommand) -> Ack {
    let ctx = context();
    cycle.command(command, &ctx);
    assert!(acks.is_empty(), "answered in the write step, not before");
    cycle.exchange(&ctx);
    cycle.compute(&ctx);
    acks.pop()
        .expect("a refused command is answered in its cycle")
}

#[test]
fn an_unknown_trajectory_is_refused_as_unknown_for_run_and_approach() {
    let (mut cycle, mut acks, supervisor) = disconnected_cycle();
    assert_eq!(cycle.safety().state(), State::Disconnected);
    let run = answer(
        &mut cycle,
        &mut acks,
        LoopCommand::Run {
            id: 1,
            trajectory: 3,
        },
    );
    assert_eq!(run.result, Err(Refusal::UnknownTrajectory { index: 3 }));
    let approach = answer(
        &mut cycle,
        &mut acks,
        LoopCommand::Approach {
            id: 2,
            trajectory: 0,
        },
    );
    assert_eq!(
        approach.result,
        Err(Refusal::UnknownTrajectory { index: 0 })
    );
    assert_eq!(
        Refusal::UnknownTrajectory { index: 3 }.to_string(),
        "no trajectory 3 in the configured table (it has fewer)"
    );
    supervisor.stop();
}

#[test]
fn a_swap_with_an_empty_ring_says_no_controller_is_waiting() {
    let (mut cycle, mut acks, supervisor) = disconnected_cycle();
    for (id, gains_only) in [(1, false), (2, true)] {
        let ack = answer(
            &mut cycle,
            &mut acks,
            LoopCommand::SwapController { id, gains_only },
        );
        assert_eq!(
            ack.result,
            Err(Refusal::NoControllerWaiting),
            "{gains_only}"
        );
    }
    assert!(Refusal::NoControllerWaiting
        .to_string()
        .contains("no new controller is waiting"));
    supervisor.stop();
}
