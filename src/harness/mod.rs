//! An in-process rig: sim-umac on a free loopback port and the daemon's own
//! gateway (`daemon::Gateway`, the code path of `run`: link supervisor,
//! real-time loop, safety, operator core) connected to it, with the shipped
//! configuration, mechanism and dip embedded so nothing on disk is needed.
//! `demo`, `paper`, the benchmarks and the end-to-end tests start it; in
//! lockstep timing the gateway steps sim-umac's servo clock, so a run is
//! deterministic.

mod trajectories;

use std::net::SocketAddr;
use std::path::Path;
use std::time::{Duration, Instant};

use crate::config::{Config, ControllerKind, CyclicMode, Timing, AXES};
use crate::daemon::mechanism::{MechanismController, ModelTrajectory};
use crate::daemon::{Gateway, GatewayOptions, LoopController, LoopRecord, Recorder, Trajectory};
use crate::operator::{Answer, Call, CallError, CoreHandle, StatusView};
use crate::rt::TimingSummary;

pub use trajectories::{LeadIn, Truncated};

/// The shipped gateway configuration, embedded so a session needs no files.
pub const EMBEDDED_CONFIG: &str = include_str!("../../config/hcm-gateway.toml");
const EMBEDDED_CONFIG_ORIGIN: &str = "config/hcm-gateway.toml (embedded)";

/// Why a session could not start or a call on it failed.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("embedded configuration: {0}")]
    Config(#[from] crate::config::ConfigError),
    #[error("sim-umac: {0}")]
    Sim(String),
    #[error("controller: {0}")]
    Controller(String),
    #[error("cannot start the gateway: {0}")]
    Start(#[from] std::io::Error),
    #[error("the operator core refused {call}: {source}")]
    Call {
        call: &'static str,
        source: CallError,
    },
    #[error("{0}")]
    Timeout(String),
    #[error("the run's duration must be a positive number of seconds, got {0}")]
    Duration(f64),
}

/// How a [`SimSession`] is set up.
#[derive(Debug, Clone)]
pub struct SessionOptions {
    pub rate_hz: Option<u32>,
    pub cyclic_mode: Option<CyclicMode>,
    /// `umac.exchange_deadline_us` (default: the configuration's).
    pub exchange_deadline_us: Option<u64>,
    /// `safety.overrun_streak_limit` (default: the configuration's).
    pub overrun_streak_limit: Option<u32>,
    /// Pin the loop thread to this CPU.
    pub core: Option<usize>,
    /// Only the first seconds of the dip.
    pub duration: Option<f64>,
    pub controller: ControllerKind,
    /// Realtime (the demo), or lockstep: sim-umac's servo clock stepped by
    /// the gateway, one control period per cycle, as fast as the link goes.
    pub timing: Timing,
    /// sim-umac's servo rate (default: its configuration's, 2.2587 kHz);
    /// `paper` sets the control rate, one servo cycle per control period.
    pub servo_hz: Option<f64>,
    /// Record every cycle (`SimSession::recorder`).
    pub record: bool,
    /// Seconds the run holds at the dip's start before the dip (lockstep
    /// lets no time pass while merely enabled, so a settling hold must be
    /// part of the run).
    pub lead_in: Option<f64>,
    /// Multiplies every axis' following-error limit (`paper`: BC in case 1
    /// is meant to lose the trajectory, not to trip the safety machine).
    pub following_error_scale: Option<f64>,
    /// Lockstep only: the loop held off once (`rt::LoopStall`, loop time).
    pub stall: Option<crate::rt::LoopStall>,
    /// Added to the dip's start as sim-umac's power-on position, per axis
    /// (m or rad): e.g. a tie rod wound up between the wheels, held by the
    /// brakes until `enable`.
    pub initial_offset: Option<[f64; AXES]>,
    /// `[estimator] bandwidth` (rad/s; default: the configuration's).
    pub estimator_bandwidth: Option<f64>,
    /// The same machine behind a DAC of this full scale (V; default: the
    /// shipped 10 V), for the daemon and sim-umac alike ([`rescale_dac`]).
    pub dac_full_scale_volts: Option<f64>,
    /// ABSMC+NDO2's `output_delay_periods` (default: the configuration's).
    pub output_delay_periods: Option<f64>,
}

impl Default for SessionOptions {
    fn default() -> Self {
        Self {
            rate_hz: None,
            cyclic_mode: None,
            exchange_deadline_us: None,
            overrun_streak_limit: None,
            core: None,
            duration: None,
            controller: ControllerKind::AbsmcNdo,
            timing: Timing::Realtime,
            servo_hz: None,
            record: false,
            lead_in: None,
            following_error_scale: None,
            stall: None,
            initial_offset: None,
            estimator_bandwidth: None,
            dac_full_scale_volts: None,
            output_delay_periods: None,
        }
    }
}

/// sim-umac in this process plus the daemon's gateway connected to it.
pub struct SimSession {
    pub config: Config,
    pub gateway: Gateway,
    pub sim_addr: SocketAddr,
    /// Seconds of the trajectory that will be run.
    pub trajectory_duration: f64,
    sim: Option<sim_umac::SimHandle>,
}

/// The embedded gateway configuration.
pub fn embedded_config() -> Result<Config, SessionError> {
    Ok(Config::parse(
        EMBEDDED_CONFIG,
        Path::new(EMBEDDED_CONFIG_ORIGIN),
    )?)
}

/// The same machine behind a DAC whose full scale is `volts`: the amplifier
/// gain changes so that full scale still gives the same motor volts, and
/// the daemon's settings in DAC volts (voltage clamps, stall voltages) scale
/// with the full scale.
pub fn rescale_dac(config: &mut Config, hcm: &mut hcm_model::HcmConfig, volts: f64) {
    let ratio = volts / hcm.drive.dac_full_scale_volts;
    hcm.drive.dac_full_scale_volts = volts;
    hcm.drive.amplifier_gain /= ratio;
    for axis in &mut config.axes {
        axis.voltage_clamp *= ratio;
    }
    let stall = &mut config.safety.stall_voltage;
    for v in [&mut stall.slider, &mut stall.wheel, &mut stall.travel] {
        *v *= ratio;
    }
}

impl SimSession {
    /// Starts sim-umac on a free loopback port (in the options' timing) and
    /// the gateway with the paper's controller and the shipped dip.
    pub fn start(options: &SessionOptions) -> Result<Self, SessionError> {
        let mut config = embedded_config()?;
        if let Some(rate) = options.rate_hz {
            config.rt.rate_hz = rate;
        }
        if let Some(mode) = options.cyclic_mode {
            config.umac.cyclic_mode = mode;
        }
        if let Some(deadline) = options.exchange_deadline_us {
            config.umac.exchange_deadline_us = deadline;
        }
        if let Some(limit) = options.overrun_streak_limit {
            config.safety.overrun_streak_limit = limit;
        }
        if options.core.is_some() {
            config.rt.core = options.core;
        }
        config.controller.kind = options.controller;
        if let Some(periods) = options.output_delay_periods {
            config.controller.absmc_ndo2.output_delay_periods =
                crate::control::OutputDelay::Periods(periods);
        }
        if options.estimator_bandwidth.is_some() {
            config.estimator.bandwidth = options.estimator_bandwidth;
        }
        if let Some(scale) = options.following_error_scale {
            for axis in &mut config.axes {
                axis.following_error_limit *= scale;
            }
        }
        // Without privileges these only warn; skip the warnings on a desktop.
        config.rt.mlockall = false;
        let mut hcm = hcm_model::HcmConfig::shipped();
        if let Some(volts) = options.dac_full_scale_volts {
            rescale_dac(&mut config, &mut hcm, volts);
            config.set_mechanism(hcm.clone());
        }
        let dip: Box<dyn Trajectory> =
            Box::new(ModelTrajectory(hcm_model::Trajectory::shipped_for(&hcm)));
        let mut sim_config = sim_umac::SimConfig::shipped();
        sim_config.hcm = hcm.clone();
        // The machine stands at the start of the dip when powered on.
        sim_config.file.plant.initial_position = dip.sample(0.0).position;
        if let Some(offset) = options.initial_offset {
            for (q, dq) in sim_config
                .file
                .plant
                .initial_position
                .iter_mut()
                .zip(offset)
            {
                *q += dq;
            }
        }
        sim_config.file.server.listen = SocketAddr::from(([127, 0, 0, 1], 0));
        config.rt.timing = options.timing;
        sim_config.file.timing.mode = match options.timing {
            Timing::Realtime => sim_umac::TimingMode::Realtime,
            Timing::Lockstep => sim_umac::TimingMode::Lockstep,
        };
        if let Some(hz) = options.servo_hz {
            sim_config.file.timing.servo_hz = Some(hz);
        }
        // The embedded UMAC is commissioned for the gateway: its real-time
        // interrupt (PLC 0, dpram mode's block mover) every servo cycle, as
        // docs/operator.md asks of a UMAC run in dpram mode.
        sim_config.file.timing.i8 = Some(0);
        // The embedded UMAC's threads just below the loop's priority where
        // SCHED_FIFO is permitted: a real UMAC is not starved by the host.
        sim_config.file.timing.fifo_priority = Some(config.rt.priority.saturating_sub(10).max(1));
        let sim = sim_umac::spawn(sim_config).map_err(|e| SessionError::Sim(e.to_string()))?;
        let sim_addr = sim.local_addr();
        config.umac.address = sim_addr.to_string();
        config.umac.reconnect_backoff_initial_ms = 20;
        config.validate(Path::new(EMBEDDED_CONFIG_ORIGIN))?;

        let full = dip.duration();
        let dip: Box<dyn Trajectory> = match options.duration {
            Some(d) if !(d > 0.0 && d.is_finite()) => return Err(SessionError::Duration(d)),
            Some(d) => Box::new(Truncated {
                inner: dip,
                duration: d,
            }),
            None => dip,
        };
        let lead_in = options.lead_in.filter(|h| *h > 0.0 && h.is_finite());
        let dip: Box<dyn Trajectory> = match lead_in {
            Some(hold) => Box::new(LeadIn { inner: dip, hold }),
            None => dip,
        };
        let trajectory_duration =
            options.duration.map_or(full, |d| d.min(full)) + lead_in.unwrap_or(0.0);
        // The embedded configuration names exactly one trajectory, the dip.
        let mut trajectories = vec![dip];
        trajectories.truncate(config.trajectories.len());
        // As `run` builds them: the configured law and gains, and a factory
        // for `controller.set` / `gains.set`.
        let controller: Box<dyn LoopController> = Box::new(
            MechanismController::configured(&config)
                .map_err(|e| SessionError::Controller(e.to_string()))?,
        );
        let factory = MechanismController::configured_factory(&config);
        let gateway_options = GatewayOptions {
            // 16 s of cycles at 1 kHz: the recorder drains every 2 ms.
            record_capacity: options.record.then_some(1 << 14),
            lockstep_stall: options.stall,
            ..GatewayOptions::default()
        };
        let gateway =
            Gateway::start_with(&config, controller, trajectories, factory, gateway_options)?;
        Ok(Self {
            config,
            gateway,
            sim_addr,
            trajectory_duration,
            sim: Some(sim),
        })
    }

    pub fn core(&self) -> &CoreHandle {
        &self.gateway.core
    }

    /// Every cycle's record (when started with `record`).
    pub fn recorder(&self) -> Option<&Recorder> {
        self.gateway.recorder.as_ref()
    }

    /// The simulated machine behind sim-umac (hold its lock briefly: the
    /// server needs it for every request).
    pub fn machine(&self) -> Option<std::sync::Arc<std::sync::Mutex<sim_umac::machine::Machine>>> {
        self.sim.as_ref().map(|s| s.machine())
    }

    /// Calls the operator core, with the refusal as an error.
    pub async fn call(&self, name: &'static str, call: Call) -> Result<Answer, SessionError> {
        self.gateway
            .core
            .call(call)
            .await
            .map_err(|source| SessionError::Call { call: name, source })
    }

    /// `status`, typed.
    pub async fn status(&self) -> Result<StatusView, SessionError> {
        self.gateway
            .core
            .status()
            .await
            .map_err(|source| SessionError::Call {
                call: "status",
                source,
            })
    }

    /// Starts the session's dip (`run dip`).
    pub async fn run_dip(&self) -> Result<Answer, SessionError> {
        self.call(
            "run",
            Call::Run {
                trajectory: "dip".into(),
            },
        )
        .await
    }

    /// Waits until the link is up and the loop idle.
    pub async fn wait_idle(&self, timeout: Duration) -> Result<(), SessionError> {
        let end = Instant::now() + timeout;
        loop {
            let s = self.status().await?;
            if s.state == crate::safety::State::Idle && s.link_up {
                return Ok(());
            }
            if Instant::now() > end {
                return Err(SessionError::Timeout(format!(
                    "the gateway did not come up idle with the link up within {timeout:?}: {}",
                    s.line()
                )));
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    /// The loop's timing statistics.
    pub async fn timing(&self) -> Result<TimingSummary, SessionError> {
        self.gateway
            .core
            .stats()
            .await
            .map_err(|source| SessionError::Call {
                call: "stats",
                source,
            })
    }

    /// Disables the drives and stops the gateway and the simulator.
    pub async fn shutdown(mut self) {
        let _ = self.gateway.core.call(Call::Disable).await;
        self.gateway.stop();
        if let Some(sim) = self.sim.take() {
            sim.shutdown();
        }
    }
}

/// Every record up to the loop's current cycle.
pub async fn take_records(session: &SimSession) -> Result<Vec<LoopRecord>, SessionError> {
    let Some(recorder) = session.recorder() else {
        return Ok(Vec::new());
    };
    let cycle = session.status().await?.cycle;
    if !recorder.wait_for_cycle(cycle, Duration::from_secs(5)) {
        return Err(SessionError::Timeout(format!(
            "the cycle record did not reach cycle {cycle} within 5 s"
        )));
    }
    Ok(recorder.take())
}
