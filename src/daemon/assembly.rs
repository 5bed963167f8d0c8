//! Wires a running gateway together: the link supervisor, the real-time
//! loop thread running the gateway cycle, the operator core, and the pump
//! that turns the loop's telemetry samples into subscriber frames; on request
//! the recorder of every cycle. With
//! `rt.timing = "lockstep"` the loop runs on a `LockstepPacer` (no sleeps,
//! each exchange steps sim-umac's servo clock by one control period).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::watch;

use super::core::{ControllerFactory, LoopCore};
use super::cycle::{ControllerSwap, GatewayCycle, LoopController, LoopState, Sample, Trajectory};
use super::record::Recorder;
use crate::config::{Config, Timing};
use crate::link::{LinkSupervisor, Pacing};
use crate::operator::{spawn_core, CoreHandle, TelemetryFrame};
use crate::rt::{
    LockstepClock, LockstepPacer, LoopConfig, LoopEnds, LoopRunner, LoopShared, LoopStall,
    LoopThread, MonotonicPacer, Pacer, RtSettings,
};

/// A running gateway (without its operator socket, which the caller binds).
pub struct Gateway {
    pub core: CoreHandle,
    pub telemetry: watch::Receiver<TelemetryFrame>,
    pub shared: Arc<LoopShared>,
    /// Every cycle's record, when asked for (`GatewayOptions::record_capacity`).
    pub recorder: Option<Recorder>,
    loop_thread: Option<LoopThread<GatewayCycle>>,
    supervisor: Option<LinkSupervisor>,
    pump_stop: Arc<AtomicBool>,
    pump: Option<std::thread::JoinHandle<()>>,
}

/// What a gateway is started with beyond its configuration.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GatewayOptions {
    /// Record every cycle (`Gateway::recorder`) through a ring of this many
    /// records (the recorder drains it every 2 ms).
    pub record_capacity: Option<usize>,
    /// Lockstep timing only: hold the loop thread off once (a platform
    /// stall reproduced in simulated time; ignored in realtime timing).
    pub lockstep_stall: Option<LoopStall>,
    /// Lockstep timing only: the loop waits at the first deadline at or
    /// after this loop time until a command arrives and applies it there
    /// (`LoopShared::waiting_for_command`), so an operator command lands at
    /// the same simulated instant in every run.
    pub lockstep_command_point: Option<Duration>,
}

/// Converts a loop sample into what subscribers receive.
pub fn frame_of(sample: &Sample) -> TelemetryFrame {
    TelemetryFrame {
        cycle: sample.cycle,
        time_s: sample.time.as_secs_f64(),
        state: sample.state.name().to_string(),
        position: sample.position,
        desired: sample.desired,
        voltage: sample.voltage,
        limit_plus: flags(sample.limit_plus),
        limit_minus: flags(sample.limit_minus),
        amp_fault: flags(sample.amp_fault),
        amp_enabled: flags(sample.amp_enabled),
        trajectory_time_s: sample.progress.map(|(time, _)| time),
        trajectory_duration_s: sample.progress.map(|(_, duration)| duration),
    }
}

/// One flag per axis.
fn flags(set: crate::safety::AxisSet) -> [bool; crate::config::AXES] {
    std::array::from_fn(|axis| set.contains(axis))
}

/// Builds the loop runner on `pacer` and starts its thread.
fn spawn_loop<P: Pacer + 'static>(
    config: &Config,
    cycle: GatewayCycle,
    pacer: P,
    settings: RtSettings,
    command_point: Option<Duration>,
) -> std::io::Result<(LoopThread<GatewayCycle>, LoopEnds<GatewayCycle>)> {
    let (runner, ends) = LoopRunner::new(
        LoopConfig::new(config.period()),
        cycle,
        pacer,
        LoopState::default(),
    );
    let runner = runner.with_command_point(command_point);
    Ok((runner.spawn("hcm-rt", settings)?, ends))
}

impl Gateway {
    /// Starts the supervisor, the loop thread (with the configured core,
    /// priority and memory locking) and the operator core. `trajectories`
    /// are in the order of the configuration's (sorted) names; `factory`
    /// builds the controller again when an operator changes law or gains.
    pub fn start(
        config: &Config,
        controller: Box<dyn LoopController>,
        trajectories: Vec<Box<dyn Trajectory>>,
        factory: ControllerFactory,
    ) -> std::io::Result<Self> {
        Self::start_with(
            config,
            controller,
            trajectories,
            factory,
            GatewayOptions::default(),
        )
    }

    /// [`Gateway::start`] with `options`.
    pub fn start_with(
        config: &Config,
        controller: Box<dyn LoopController>,
        trajectories: Vec<Box<dyn Trajectory>>,
        factory: ControllerFactory,
        options: GatewayOptions,
    ) -> std::io::Result<Self> {
        if trajectories.len() != config.trajectories.len() {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "{} trajectories given for the {} configured",
                    trajectories.len(),
                    config.trajectories.len()
                ),
            ));
        }
        let pacing = match config.rt.timing {
            Timing::Realtime => Pacing::Realtime {
                period: config.period(),
            },
            Timing::Lockstep => Pacing::Lockstep {
                period: config.period(),
            },
        };
        let (supervisor, port) =
            LinkSupervisor::spawn_paced(config.umac.clone(), config.axes.clone(), pacing)?;
        let (ack_tx, ack_rx) = rtrb::RingBuffer::new(64);
        let (swap_tx, swap_rx) = rtrb::RingBuffer::new(1);
        let (retired_tx, retired_rx) = rtrb::RingBuffer::new(2);
        let swap = ControllerSwap {
            swaps: swap_rx,
            retired: retired_tx,
        };
        let mut cycle = GatewayCycle::new(config, port, controller, trajectories, ack_tx, swap);
        let recorder = match options.record_capacity {
            Some(capacity) => {
                let (recorder, sink) = Recorder::new(capacity)?;
                cycle.set_recorder(sink);
                Some(recorder)
            }
            None => None,
        };
        let mut settings = RtSettings {
            core: config.rt.core,
            priority: Some(config.rt.priority),
            mlockall: config.rt.mlockall,
        };
        let (loop_thread, ends) = match config.rt.timing {
            Timing::Realtime => spawn_loop(config, cycle, MonotonicPacer::new(), settings, None)?,
            Timing::Lockstep => {
                // Not real time: the loop blocks on sim-umac's replies and
                // must not starve it of a CPU.
                settings.priority = None;
                let pacer =
                    LockstepPacer::new(LockstepClock::new()).with_stall(options.lockstep_stall);
                spawn_loop(
                    config,
                    cycle,
                    pacer,
                    settings,
                    options.lockstep_command_point,
                )?
            }
        };
        let shared = ends.shared.clone();
        let mut core = LoopCore::new(config, ends.commands, ack_rx, ends.snapshot);
        core.set_controller_factory(factory, swap_tx, retired_rx);
        core.set_link_stats(supervisor.shared_stats());
        let core = spawn_core(core)?;

        let (tx, rx) = watch::channel(TelemetryFrame::default());
        let pump_stop = Arc::new(AtomicBool::new(false));
        let mut samples = ends.telemetry;
        let stop = pump_stop.clone();
        let pump = std::thread::Builder::new()
            .name("telemetry".into())
            .spawn(move || {
                while !stop.load(Ordering::Acquire) {
                    let mut latest = None;
                    while let Ok(s) = samples.pop() {
                        latest = Some(s);
                    }
                    if let Some(s) = latest {
                        let _ = tx.send(frame_of(&s));
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
            })?;
        Ok(Self {
            core,
            telemetry: rx,
            shared,
            recorder,
            loop_thread: Some(loop_thread),
            supervisor: Some(supervisor),
            pump_stop,
            pump: Some(pump),
        })
    }

    /// Stops the loop (after outputs were zeroed by the caller's estop or
    /// disable), the supervisor and the pump.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        if let Some(t) = self.loop_thread.take() {
            let _ = t.stop();
        }
        if let Some(s) = self.supervisor.take() {
            s.stop();
        }
        self.pump_stop.store(true, Ordering::Release);
        if let Some(p) = self.pump.take() {
            let _ = p.join();
        }
    }
}

impl Drop for Gateway {
    fn drop(&mut self) {
        self.shutdown();
    }
}
