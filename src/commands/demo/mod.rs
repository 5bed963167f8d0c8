//! `hcm-gateway demo`: the whole gateway against a sim-umac started inside
//! the process (`harness::SimSession` in realtime timing: the daemon's own
//! link, loop, safety and operator core, with the shipped configuration,
//! mechanism and dip embedded, so nothing needs to be installed or
//! configured). The demo enables, runs one electrocoating dip with the
//! configured law, shows progress on stderr, then prints the tracking RMSE,
//! peak voltages, loop timing and faults, and writes the run's trace and
//! figures to the output directory.

mod output;
mod summary;
mod trace;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use clap::Args;

use super::paper::ModeArg;
use super::simulate::LawArg;
use crate::config::{CyclicMode, Timing};
use crate::control::Law;
use crate::daemon::record::{missing_cycles, trajectory_run};
use crate::daemon::LoopRecord;
use crate::harness::{take_records, SessionError, SessionOptions, SimSession};
use crate::operator::Call;
use crate::safety::State;
use hcm_model::AXIS_NAMES;

pub use summary::{per_axis, DemoSummary};
pub use trace::DemoTrace;

/// Options of `demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Directory for the trace and the plots.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Run only the first SECONDS of the dip (tests; default: the whole dip).
    #[arg(long, hide = true, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Control rate in Hz (default: the shipped configuration's).
    #[arg(long, hide = true)]
    pub rate: Option<u32>,
    /// Lockstep timing (tests): sim-umac's servo clock stepped by the
    /// gateway one control period per cycle, as fast as the link goes, so
    /// every run is the same run, whatever else the host is doing.
    #[arg(long, hide = true)]
    pub lockstep: bool,
    /// Run this law instead of the shipped configuration's ABSMC+NDO2
    /// (e.g. absmc-ndo, the paper's).
    #[arg(long, value_enum)]
    pub controller: Option<LawArg>,
    /// ABSMC+NDO2's prediction horizon beyond the hold, in periods
    /// (default: the configuration's; the realtime ASCII exchange sends
    /// the output with the next request, one period later).
    #[arg(long, hide = true, value_name = "PERIODS")]
    pub output_delay_periods: Option<f64>,
    /// The cyclic exchange. Default: dpram in realtime (the simulator
    /// shares this host's two CPUs with the loop; its ASCII exchange's p99
    /// sits at the deadline, docs/performance.md "The demo"), the shipped
    /// configuration's in lockstep.
    #[arg(long, value_enum)]
    pub cyclic_mode: Option<ModeArg>,
}

/// Why the demo could not run to its end.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error("cannot start the demo's runtime: {0}")]
    Runtime(#[from] std::io::Error),
    #[error("--duration must be a positive number of seconds, got {0}")]
    Duration(f64),
    #[error("writing {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("plots: {0}")]
    Plot(String),
}

/// Overruns in a row the realtime demo tolerates before its
/// `overrun_streak` fault: a desktop or VM holds the loop off in bursts of
/// several ms (docs/performance.md), the shipped 5 is for a dedicated host.
/// What such a burst does to the machine is still judged by the
/// following-error and encoder checks. Stated in the summary
/// (`overrun_streak_limit`); a lockstep demo keeps the configured limit.
pub const DEMO_OVERRUN_STREAK_LIMIT: u32 = 25;

/// Runs the demo to its end.
pub fn execute(args: &DemoArgs) -> Result<DemoSummary, DemoError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    runtime.block_on(run_demo(args))
}

async fn run_demo(args: &DemoArgs) -> Result<DemoSummary, DemoError> {
    if let Some(d) = args.duration.filter(|d| !(*d > 0.0 && d.is_finite())) {
        return Err(DemoError::Duration(d));
    }
    let mut config = crate::harness::embedded_config()?;
    let rate_hz = args.rate.unwrap_or(config.rt.rate_hz);
    config.rt.rate_hz = rate_hz;
    let realtime = !args.lockstep;
    let options = SessionOptions {
        rate_hz: Some(rate_hz),
        duration: args.duration,
        record: true,
        timing: if realtime {
            Timing::Realtime
        } else {
            Timing::Lockstep
        },
        // The simulator shares this machine's CPUs with a realtime loop:
        // the reply may take 90 % of the period (the shipped 600 µs is for
        // a real UMAC).
        exchange_deadline_us: realtime.then(|| config.period().as_micros() as u64 * 9 / 10),
        overrun_streak_limit: realtime.then(|| {
            config
                .safety
                .overrun_streak_limit
                .max(DEMO_OVERRUN_STREAK_LIMIT)
        }),
        ..SessionOptions::default()
    };
    let options = SessionOptions {
        controller: args.controller.map_or(config.controller.kind, Law::from),
        output_delay_periods: args.output_delay_periods,
        cyclic_mode: match args.cyclic_mode {
            Some(mode) => Some(CyclicMode::from(mode)),
            None => realtime.then_some(CyclicMode::Dpram),
        },
        ..options
    };
    let session = SimSession::start(&options)?;
    eprintln!(
        "demo: sim-umac listening on {}, gateway at {} Hz ({} mode, {} timing)",
        session.sim_addr,
        session.config.rt.rate_hz,
        session.config.umac.cyclic_mode.name(),
        session.config.rt.timing.name()
    );
    let dip_s = session.trajectory_duration;
    let config = session.config.clone();
    let result = drive(&session).await;
    let timing = session.timing().await;
    session.shutdown().await;
    let (records, faults, final_state) = result?;
    let run = trajectory_run(&records, 0, dip_s);
    let missing_samples = missing_cycles(run);
    let trace = DemoTrace::from_records(run);
    let timing = timing?;
    let law = config.controller.kind.display_name();
    let files = output::write_outputs(&args.out, &trace, &config)?;
    Ok(DemoSummary {
        controller: law.into(),
        rate_hz: config.rt.rate_hz,
        cyclic_mode: config.umac.cyclic_mode.name().into(),
        rt_timing: config.rt.timing.name().into(),
        overrun_streak_limit: config.safety.overrun_streak_limit,
        trajectory_s: trace.time.last().copied().unwrap_or(0.0),
        samples: trace.time.len(),
        missing_samples,
        rmse: per_axis(trace.rmse()),
        peak_voltage: per_axis(trace.peak_voltage()),
        timing,
        final_state: final_state.name().into(),
        faults,
        files,
    })
}

/// Enable, run the dip, report progress from the telemetry (a line per
/// second of the run's loop time, simulated time in lockstep), and return
/// every cycle's record.
async fn drive(session: &SimSession) -> Result<(Vec<LoopRecord>, Vec<String>, State), DemoError> {
    session.wait_idle(Duration::from_secs(10)).await?;
    session.call("enable", Call::Enable).await?;
    let mut telemetry = session.gateway.telemetry.clone();
    telemetry.borrow_and_update();
    session.run_dip().await?;
    let mut started_running = false;
    let mut faults = Vec::new();
    let mut t0 = None;
    let mut next_progress = 1.0;
    let limit = Duration::from_secs_f64(session.trajectory_duration + 10.0);
    let started = Instant::now();
    let final_state = loop {
        let changed = tokio::time::timeout(Duration::from_millis(200), telemetry.changed()).await;
        if let Ok(Err(_)) = changed {
            return Err(SessionError::Timeout("the telemetry pump stopped".into()).into());
        }
        let frame = telemetry.borrow_and_update().clone();
        if frame.state == "running" || frame.state == "stopping" {
            t0.get_or_insert(frame.time_s);
        }
        let t = t0.map_or(0.0, |s| frame.time_s - s);
        if t >= next_progress {
            next_progress = t.floor() + 1.0;
            let worst = frame
                .position
                .iter()
                .zip(&frame.desired)
                .enumerate()
                .map(|(i, (p, d))| (i, (p - d).abs()))
                .fold((0, 0.0f64), |a, b| if b.1 > a.1 { b } else { a });
            eprintln!(
                "  t = {t:5.1} s  {:<8}  worst |error| now: {} {:.3e}",
                frame.state, AXIS_NAMES[worst.0], worst.1
            );
        }
        let s = session.status().await?;
        if let Some(fault) = &s.fault {
            let line = format!("{}: {fault}", fault.code());
            if !faults.contains(&line) {
                eprintln!("  fault: {line}");
                faults.push(line);
            }
        }
        started_running |= s.trajectory.is_some();
        if (started_running && s.trajectory.is_none() && s.state != State::Running)
            || s.state == State::Fault
        {
            break s.state;
        }
        if started.elapsed() > limit {
            return Err(SessionError::Timeout(format!(
                "the dip did not finish within {limit:?} (state {})",
                s.state
            ))
            .into());
        }
    };
    Ok((take_records(session).await?, faults, final_state))
}
