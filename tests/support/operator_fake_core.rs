//! A daemon core for socket tests: the real safety state machine and the
//! configured controllers and trajectories, with a scripted UMAC for
//! `pmac.command` and a telemetry channel fed by the test.

use std::time::Instant;

use hcm_gateway::config::AXES;
use hcm_gateway::config::{Config, ControllerSettings};
use hcm_gateway::operator::{Answer, Call, CallError, Core, FaultView, StatusView, TelemetryFrame};
use hcm_gateway::safety::{Event, Path, Safety, SafetyParams};

pub struct FakeCore {
    pub safety: Safety,
    pub controller: ControllerSettings,
    pub trajectories: Vec<String>,
    pub trajectory: Option<String>,
    start: Instant,
}

/// The shipped configuration with a `dip` trajectory and `socket` as path.
pub fn test_config(socket: &std::path::Path) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/hcm-gateway.toml");
    let mut config = Config::load(&path).unwrap();
    config.operator.socket_path = socket.to_path_buf();
    config.trajectories.insert("dip".into(), "dip.toml".into());
    config
}

impl FakeCore {
    /// A core whose link is up (state Idle).
    pub fn new(config: &Config) -> Self {
        let mut safety = Safety::new(SafetyParams::from_config(config));
        safety
            .handle(Event::LinkUp, std::time::Duration::ZERO)
            .unwrap();
        Self {
            safety,
            controller: config.controller,
            trajectories: config.trajectory_names().map(String::from).collect(),
            trajectory: None,
            start: Instant::now(),
        }
    }

    fn event(&mut self, event: Event) -> Result<Answer, CallError> {
        let state = self.safety.state();
        let next = self
            .safety
            .handle(event, self.start.elapsed())
            .map_err(|r| CallError::refused(state, &r))?;
        Ok(Answer::State(next))
    }
}

impl Core for FakeCore {
    fn call(&mut self, call: Call) -> Result<Answer, CallError> {
        let state = self.safety.state();
        match call {
            Call::Status => Ok(Answer::Status(Box::new(StatusView {
                state,
                link_up: self.safety.link_up(),
                fault: self.safety.fault().map(|cause| FaultView {
                    cause,
                    loop_held_off: None,
                    after_gains_change: None,
                }),
                controller: self.controller.kind,
                trajectory: self.trajectory.clone(),
                approaching: false,
                cycle: 0,
                missed_cycles: 0,
                link_losses: 0,
                stale_samples: 0,
                torn_samples: 0,
                link_error: None,
                link_warning: None,
                position: [0.0; AXES],
            }))),
            Call::Enable | Call::Disable | Call::Stop | Call::EStop | Call::Reset => {
                match call.safety_event() {
                    Some(event) => self.event(event),
                    None => Err(CallError::Unavailable),
                }
            }
            Call::Run { trajectory } | Call::Approach { trajectory } => {
                let Some(index) = self.trajectories.iter().position(|t| *t == trajectory) else {
                    return Err(CallError::UnknownTrajectory {
                        name: trajectory,
                        available: self.trajectories.clone(),
                    });
                };
                // The fake never advances the path: it runs until stopped.
                let next = self
                    .safety
                    .start(Path::Trajectory(index), f64::INFINITY, self.start.elapsed())
                    .map_err(|r| CallError::refused(state, &r))?;
                self.trajectory = Some(trajectory);
                Ok(Answer::State(next))
            }
            Call::ControllerSet { controller } => {
                self.safety
                    .may_change_controller()
                    .map_err(|r| CallError::refused(state, &r))?;
                self.controller.kind = controller;
                Ok(Answer::Controller(controller))
            }
            Call::GainsGet { controller } => {
                let kind = controller.unwrap_or(self.controller.kind);
                Ok(Answer::Gains(Box::new(self.controller.gains(kind))))
            }
            Call::GainsSet { gains } => {
                self.safety
                    .may_change_gains()
                    .map_err(|r| CallError::refused(state, &r))?;
                self.controller.set_gains(*gains);
                Ok(Answer::Gains(gains))
            }
            Call::Stats => Ok(Answer::Stats(Box::default())),
            Call::PmacCommand { command } => {
                self.safety
                    .may_passthrough()
                    .map_err(|r| CallError::refused(state, &r))?;
                match command.as_str() {
                    "I10" => Ok(Answer::PmacReply("3713992".into())),
                    "CID" => Ok(Answer::PmacReply("603382".into())),
                    _ => Err(CallError::Link(format!(
                        "ERR003: {command:?} is not a valid command"
                    ))),
                }
            }
        }
    }
}

/// A telemetry frame as the loop would publish it.
pub fn frame(cycle: u64) -> TelemetryFrame {
    TelemetryFrame {
        cycle,
        time_s: cycle as f64 * 1e-3,
        state: "idle".into(),
        ..TelemetryFrame::default()
    }
}
