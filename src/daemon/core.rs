//! The daemon core behind the operator socket: turns operator calls into
//! loop commands (through an SPSC ring), waits for the loop's answer, and
//! reads state and timing from the loop's published snapshot. Controller
//! selection and gains are kept here, guarded by the loop's state and
//! bounded around the configured gains (`safety.gain_limits`).

use std::time::{Duration, Instant};

use super::cycle::{Ack, LoopCommand, LoopController, LoopState, RAW_COMMAND};
use crate::config::{Config, ControllerKind, ControllerSettings, GainLimits, JOINTS};
use crate::control::ControllerGains;
use crate::operator::{Answer, Call, CallError, Core, FaultView, HoldOffView, StatusView};
use crate::rt::LoopSnapshot;
use crate::safety::{Event, Refusal, State};

/// How long a command may wait for the loop's answer.
const ACK_TIMEOUT: Duration = Duration::from_secs(2);

/// Builds a controller for a controller configuration (law and gains),
/// off the real-time thread.
pub type ControllerFactory =
    Box<dyn Fn(&ControllerSettings) -> Result<Box<dyn LoopController>, String> + Send>;

/// The factory and the rings that hand its controllers to the loop.
struct Swapper {
    factory: ControllerFactory,
    swaps: rtrb::Producer<Box<dyn LoopController>>,
    retired: rtrb::Consumer<Box<dyn LoopController>>,
}

/// The operator-facing core of a running loop.
pub struct LoopCore {
    commands: rtrb::Producer<LoopCommand>,
    acks: rtrb::Consumer<Ack>,
    snapshot: triple_buffer::Output<LoopSnapshot<LoopState>>,
    trajectories: Vec<String>,
    controller: ControllerSettings,
    /// The gains the daemon was configured with: run-time changes stay
    /// within `gain_limits` of them.
    configured: ControllerSettings,
    gain_limits: GainLimits,
    next_id: u64,
    swapper: Option<Swapper>,
    link_stats: Option<std::sync::Arc<crate::link::LinkStats>>,
    /// What `pmac.command` may not send.
    guard: crate::link::guard::Guard,
}

impl LoopCore {
    pub fn new(
        config: &Config,
        commands: rtrb::Producer<LoopCommand>,
        acks: rtrb::Consumer<Ack>,
        snapshot: triple_buffer::Output<LoopSnapshot<LoopState>>,
    ) -> Self {
        Self {
            commands,
            acks,
            snapshot,
            trajectories: config.trajectory_names().map(String::from).collect(),
            controller: config.controller,
            configured: config.controller,
            gain_limits: config.safety.gain_limits,
            next_id: 1,
            swapper: None,
            link_stats: None,
            guard: crate::link::guard::Guard::new(config),
        }
    }

    /// Lets `status` say why the link is down (the supervisor's last error).
    pub fn set_link_stats(&mut self, stats: std::sync::Arc<crate::link::LinkStats>) {
        self.link_stats = Some(stats);
    }

    /// Lets `controller.set` and `gains.set` rebuild the loop's controller.
    pub fn set_controller_factory(
        &mut self,
        factory: ControllerFactory,
        swaps: rtrb::Producer<Box<dyn LoopController>>,
        retired: rtrb::Consumer<Box<dyn LoopController>>,
    ) {
        self.swapper = Some(Swapper {
            factory,
            swaps,
            retired,
        });
    }

    /// Builds the controller for `next` and hands it to the loop; on
    /// success `next` becomes the active configuration.
    fn apply(&mut self, next: ControllerSettings, gains_only: bool) -> Result<(), CallError> {
        let Some(s) = self.swapper.as_mut() else {
            self.controller = next;
            return Ok(());
        };
        while s.retired.pop().is_ok() {}
        let built = (s.factory)(&next).map_err(CallError::InvalidParams)?;
        s.swaps.push(built).map_err(|_| CallError::Unavailable)?;
        let ack = self.send_ack(|id| LoopCommand::SwapController { id, gains_only })?;
        if let Some(s) = self.swapper.as_mut() {
            while s.retired.pop().is_ok() {}
        }
        match ack.result {
            Ok(_) => {
                self.controller = next;
                Ok(())
            }
            Err(r) => Err(CallError::refused(ack.before, &r)),
        }
    }

    fn latest(&mut self) -> LoopSnapshot<LoopState> {
        self.snapshot.read().clone()
    }

    fn state(&mut self) -> State {
        self.latest().state.state.unwrap_or(State::Disconnected)
    }

    fn refused(&mut self, refusal: Refusal) -> CallError {
        let state = self.state();
        CallError::refused(state, &refusal)
    }

    /// Sends a command and waits for its answer, and for the snapshot of
    /// the cycle that carried it out (so a `status` after the reply sees it).
    fn send(&mut self, make: impl FnOnce(u64) -> LoopCommand) -> Result<Answer, CallError> {
        let ack = self.send_ack(make)?;
        match ack.result {
            Ok(state) => Ok(Answer::State(state)),
            Err(r) => Err(CallError::refused(ack.before, &r)),
        }
    }

    fn send_ack(&mut self, make: impl FnOnce(u64) -> LoopCommand) -> Result<Ack, CallError> {
        let id = self.next_id;
        self.next_id += 1;
        self.commands
            .push(make(id))
            .map_err(|_| CallError::Unavailable)?;
        let end = Instant::now() + ACK_TIMEOUT;
        loop {
            while let Ok(ack) = self.acks.pop() {
                if ack.id == id {
                    while self.latest().cycle < ack.cycle && Instant::now() < end {
                        std::thread::sleep(Duration::from_micros(200));
                    }
                    return Ok(ack);
                }
            }
            if Instant::now() > end {
                return Err(CallError::Unavailable);
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// The loop's index of a configured trajectory.
    fn trajectory_index(&self, name: String) -> Result<usize, CallError> {
        match self.trajectories.iter().position(|t| *t == name) {
            Some(index) => Ok(index),
            None => Err(CallError::UnknownTrajectory {
                name,
                available: self.trajectories.clone(),
            }),
        }
    }

    /// Refuses gains for `law` outside the bounds around the configured
    /// ones, naming every value out of bounds.
    fn check_gains(
        &self,
        law: ControllerKind,
        gains: &ControllerGains<JOINTS>,
    ) -> Result<(), CallError> {
        self.gain_limits
            .check(&self.configured.gains(law), gains)
            .map_err(|e| CallError::InvalidParams(format!("invalid gains for {law}: {e}")))
    }

    fn event(&mut self, event: Event) -> Result<Answer, CallError> {
        self.send(|id| LoopCommand::Event { id, event })
    }
}

impl Core for LoopCore {
    fn call(&mut self, call: Call) -> Result<Answer, CallError> {
        match call {
            Call::Status => {
                let snap = self.latest();
                let s = snap.state;
                Ok(Answer::Status(Box::new(StatusView {
                    state: s.state.unwrap_or(State::Disconnected),
                    link_up: s.link_up,
                    fault: s.fault.map(|cause| FaultView {
                        cause,
                        loop_held_off: s.fault_hold_off.map(|h| HoldOffView {
                            length: h.length,
                            before_fault: h.before_fault,
                        }),
                        after_gains_change: s.fault_after_gains_change,
                    }),
                    controller: self.controller.kind,
                    trajectory: s.trajectory.and_then(|i| self.trajectories.get(i).cloned()),
                    approaching: s.approaching,
                    cycle: snap.cycle,
                    missed_cycles: s.missed_cycles,
                    link_losses: s.link_losses,
                    stale_samples: s.stale_samples,
                    torn_samples: s.torn_samples,
                    link_error: if s.link_up {
                        None
                    } else {
                        self.link_stats.as_ref().and_then(|l| l.last_error())
                    },
                    link_warning: if s.link_up {
                        self.link_stats.as_ref().and_then(|l| l.warning())
                    } else {
                        None
                    },
                    position: s.position,
                })))
            }
            Call::Enable | Call::Disable | Call::Stop | Call::EStop | Call::Reset => {
                match call.safety_event() {
                    Some(event) => self.event(event),
                    None => Err(CallError::Unavailable),
                }
            }
            Call::Run { trajectory } => {
                let index = self.trajectory_index(trajectory)?;
                self.send(|id| LoopCommand::Run {
                    id,
                    trajectory: index,
                })
            }
            Call::Approach { trajectory } => {
                let index = self.trajectory_index(trajectory)?;
                self.send(|id| LoopCommand::Approach {
                    id,
                    trajectory: index,
                })
            }
            Call::ControllerSet { controller } => {
                match self.state() {
                    State::Disconnected | State::Idle => {}
                    State::Enabled => return Err(self.refused(Refusal::AmplifiersOn)),
                    _ => return Err(self.refused(Refusal::InMotion)),
                }
                self.check_gains(controller, &self.controller.gains(controller))?;
                let mut next = self.controller;
                next.kind = controller;
                self.apply(next, false)?;
                Ok(Answer::Controller(controller))
            }
            Call::GainsGet { controller } => {
                let kind = controller.unwrap_or(self.controller.kind);
                Ok(Answer::Gains(Box::new(self.controller.gains(kind))))
            }
            Call::GainsSet { gains } => {
                if matches!(self.state(), State::Running | State::Stopping) {
                    return Err(self.refused(Refusal::InMotion));
                }
                self.check_gains(gains.law(), &gains)?;
                let mut next = self.controller;
                next.set_gains(*gains);
                if gains.law() == self.controller.kind {
                    self.apply(next, true)?;
                } else {
                    // Another law's gains: used when that law is selected.
                    self.controller = next;
                }
                Ok(Answer::Gains(gains))
            }
            Call::Stats => Ok(Answer::Stats(Box::new(self.latest().timing))),
            Call::PmacCommand { command } => {
                self.guard
                    .check(&command)
                    .map_err(|r| CallError::PassthroughRefused {
                        rule: r.rule.code(),
                        offset: r.offset,
                        message: r.to_string(),
                    })?;
                if command.len() > RAW_COMMAND {
                    return Err(CallError::InvalidParams(format!(
                        "pmac.command: {} bytes, at most {RAW_COMMAND}",
                        command.len()
                    )));
                }
                let mut bytes = [0u8; RAW_COMMAND];
                let len = command.len();
                bytes[..len].copy_from_slice(&command.as_bytes()[..len]);
                let ack = self.send_ack(|id| LoopCommand::Pmac { id, len, bytes })?;
                if let Err(r) = ack.result {
                    return Err(CallError::refused(ack.before, &r));
                }
                match ack.pmac {
                    Some(reply) if reply.ok => Ok(Answer::PmacReply(reply.text().to_string())),
                    Some(reply) => Err(CallError::Link(format!("{command:?}: {}", reply.text()))),
                    None => Err(CallError::Link(format!(
                        "{command:?}: no reply; the link was dropped and is being re-established"
                    ))),
                }
            }
        }
    }
}
