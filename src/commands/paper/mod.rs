//! `hcm-gateway paper`: the paper's cases 1 and 2 for BC, ABSMC and
//! ABSMC+NDO, and this project's ABSMC+NDO2 as a fourth row, run through
//! the real protocol, printed as Table 3 beside the paper's numbers and
//! beside the offline `simulate` of the same case.
//!
//! Each run starts sim-umac inside the process on a free loopback port in
//! lockstep timing (one servo cycle per control period) and the daemon's own
//! gateway (`daemon::Gateway`: link supervisor, real-time loop in
//! `rt.timing = "lockstep"`, safety, operator core) with the law under test,
//! records every loop cycle (`daemon::record`), enables, holds, and runs the
//! dip. The simulated machine is made the case's through its handle just
//! before the dip starts (`Machine::restart_plant`: the case's disturbance
//! and deviation switch-on times, its clock from zero), and the plant records
//! its true state and disturbances every servo cycle, which the loop's
//! records are aligned to by their encoder positions. The RMSE is that of
//! the gateway's measured positions; the figures (paper Figs. 3–7) draw the
//! loop's tracking errors, voltages and observer estimates over the plant's
//! true disturbances.

mod report;
mod wire;

use std::path::PathBuf;

use clap::Args;
use hcm_model::{D2Reading, HcmConfig};

use super::simulate::{CaseArg, D2Arg, LawArg};
use crate::config::CyclicMode;
use crate::control::gains::Law;
use crate::harness::{embedded_config, SessionError};
use crate::plots::{self, FigureOptions, Trace};
use crate::simulate::{self, Case, CurrentNoise, RunOptions};

pub use report::{PaperReport, PaperRun};

/// Options of `paper`.
#[derive(Debug, Args)]
pub struct PaperArgs {
    /// Directory for the figures.
    #[arg(long, default_value = "out/paper")]
    pub out: PathBuf,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Only these cases (default: 1 and 2).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub case: Vec<CaseArg>,
    /// Only these controllers (default: bc, absmc, absmc-ndo and absmc-ndo2).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub controller: Vec<LawArg>,
    /// Run only the first SECONDS of the dip (tests; default: the whole dip).
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Do not write the figures.
    #[arg(long)]
    pub no_figures: bool,
    /// The cyclic exchange (default: the shipped configuration's).
    #[arg(long, value_enum)]
    pub cyclic_mode: Option<ModeArg>,
    /// Eq. (43)'s d2 on both plants (sim-umac's and the offline one): a
    /// voltage or a current rate (L·d2 volts).
    #[arg(long, value_enum, default_value_t = D2Arg::Volts)]
    pub d2_reading: D2Arg,
    /// White Gaussian noise of this σ (A) on every ADC current sample, on
    /// both plants (each drawing its own stream from --noise-seed).
    #[arg(long, value_name = "AMPS")]
    pub current_noise: Option<f64>,
    /// The current noise's seed.
    #[arg(long, value_name = "SEED", default_value_t = 1)]
    pub noise_seed: u64,
    /// Runs at once (each its own sim-umac and gateway in lockstep; default:
    /// the machine's cores).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
}

impl PaperArgs {
    /// Every case and law (the defaults), figures into `out`, ASCII.
    pub fn new(out: PathBuf) -> Self {
        Self {
            out,
            json: false,
            case: Vec::new(),
            controller: Vec::new(),
            duration: None,
            no_figures: false,
            cyclic_mode: None,
            d2_reading: D2Arg::Volts,
            current_noise: None,
            noise_seed: 1,
            jobs: None,
        }
    }
}

/// What the true plant is made of besides the case, on both sides.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantVariant {
    /// Eq. (43)'s `d2` reading.
    pub d2_reading: D2Reading,
    /// ADC current noise.
    pub current_noise: Option<CurrentNoise>,
}

/// `umac.cyclic_mode` on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// One GETRESPONSE per cycle.
    Ascii,
    /// SETMEM/GETMEM of DPRAM blocks moved by a PLC.
    Dpram,
}

impl From<ModeArg> for CyclicMode {
    fn from(m: ModeArg) -> Self {
        match m {
            ModeArg::Ascii => CyclicMode::Ascii,
            ModeArg::Dpram => CyclicMode::Dpram,
        }
    }
}

/// Why `paper` could not finish.
#[derive(Debug, thiserror::Error)]
pub enum PaperError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error("offline simulation: {0}")]
    Simulate(#[from] simulate::SimulateError),
    #[error("case {case} {law}: {reason}")]
    Run {
        case: u8,
        law: &'static str,
        reason: String,
    },
    #[error("--duration must be a positive number of seconds, got {0}")]
    Duration(f64),
    #[error("figures: {0}")]
    Plot(#[from] plots::PlotError),
    #[error("cannot start the runtime: {0}")]
    Runtime(std::io::Error),
    #[error("--current-noise {0} A: must be a finite number from 0 to 1 A")]
    Noise(f64),
}

/// One unit of `paper`'s work queue: run `n` of the requested (case, law)
/// pairs over the wire, or its offline twin.
#[derive(Debug, Clone, Copy)]
enum Job {
    Wire(usize),
    Offline(usize),
}

impl Job {
    /// The (case, law) pair it belongs to.
    fn run(self) -> usize {
        match self {
            Job::Wire(n) | Job::Offline(n) => n,
        }
    }
}

/// What a [`Job`] produced.
enum JobResult {
    Wire(Box<PaperRun>),
    Offline(Box<Offline>),
}

/// The offline run `paper` compares the wire's with.
struct Offline {
    rmse: [f64; hcm_model::AXES],
    rmse_before: Option<[f64; hcm_model::AXES]>,
    rmse_after: Option<[f64; hcm_model::AXES]>,
    wall_s: f64,
}

/// `simulate` of `case` and `law` started as the wire's run starts: the
/// same settling hold ([`wire::LEAD_IN_S`]) on the nominal, undisturbed
/// plant from rest, then the case's plant for the dip.
fn offline_run(
    hcm: &HcmConfig,
    trajectory: &hcm_model::Trajectory,
    case: Case,
    law: Law,
    duration: f64,
    variant: &PlantVariant,
) -> Result<Offline, PaperError> {
    let started = std::time::Instant::now();
    let result = simulate::run(
        hcm,
        trajectory,
        &RunOptions {
            duration: Some(duration),
            d2_reading: variant.d2_reading,
            current_noise: variant.current_noise,
            lead_in: Some(wire::LEAD_IN_S),
            ..RunOptions::new(case, law)
        },
    )?;
    Ok(Offline {
        rmse: result.rmse,
        rmse_before: result.rmse_before,
        rmse_after: result.rmse_after,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// Runs the command.
pub fn execute(args: &PaperArgs) -> Result<PaperReport, PaperError> {
    if let Some(d) = args.duration {
        if !(d > 0.0 && d.is_finite()) {
            return Err(PaperError::Duration(d));
        }
    }
    let cases: Vec<Case> = if args.case.is_empty() {
        vec![Case::One, Case::Two]
    } else {
        args.case.iter().copied().map(Case::from).collect()
    };
    let laws: Vec<Law> = if args.controller.is_empty() {
        let mut laws = Law::PAPER.to_vec();
        laws.push(Law::AbsmcNdo2);
        laws
    } else {
        args.controller.iter().copied().map(Law::from).collect()
    };
    let hcm = HcmConfig::shipped();
    let trajectory = hcm_model::Trajectory::shipped_for(&hcm);
    let duration = args
        .duration
        .map_or(trajectory.duration(), |d| d.min(trajectory.duration()));
    let variant = PlantVariant {
        d2_reading: args.d2_reading.into(),
        current_noise: args.current_noise.map(|sigma| CurrentNoise {
            sigma,
            seed: args.noise_seed,
        }),
    };
    if let Some(noise) = variant.current_noise {
        if !(noise.sigma.is_finite() && (0.0..=1.0).contains(&noise.sigma)) {
            return Err(PaperError::Noise(noise.sigma));
        }
    }
    let runs_wanted: Vec<(Case, Law)> = cases
        .iter()
        .flat_map(|&case| laws.iter().map(move |&law| (case, law)))
        .collect();
    // The queue: every wire run, then every offline twin. A wire run takes
    // 4-8 times its twin's time, so the twins, queued last, fill in while
    // the other worker finishes its last wire run (longest first keeps the
    // cores busy to the end).
    let jobs: Vec<Job> = (0..runs_wanted.len())
        .map(Job::Wire)
        .chain((0..runs_wanted.len()).map(Job::Offline))
        .collect();
    let mode = args.cyclic_mode.map(CyclicMode::from);
    // Each run is its own sim-umac and gateway in lockstep (deterministic
    // whatever runs beside it): the runs share the cores, one worker each.
    let workers = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .min(runs_wanted.len())
        .max(1);
    let next = std::sync::atomic::AtomicUsize::new(0);
    // A run is a ping-pong between its loop thread and its sim-umac: on one
    // core each hand-over is a local switch, not a cross-CPU wake-up
    // (measured: docs/results.md, "`paper`'s wall time"). Threads the
    // worker starts inherit its core. With more workers than cores, none
    // is pinned.
    let cores = core_affinity::get_core_ids().unwrap_or_default();
    let pinned = |worker: usize| (workers <= cores.len()).then(|| cores[worker]);
    type Done = Vec<(Job, JobResult)>;
    let results: Vec<Result<Done, PaperError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|worker| {
                let core = pinned(worker);
                let (next, jobs, runs_wanted, args, hcm, variant, trajectory) =
                    (&next, &jobs, &runs_wanted, &args, &hcm, &variant, &trajectory);
                scope.spawn(move || -> Result<Done, PaperError> {
                    if let Some(core) = core {
                        core_affinity::set_for_current(core);
                    }
                    let runtime = tokio::runtime::Builder::new_multi_thread()
                        .worker_threads(1)
                        .enable_all()
                        .build()
                        .map_err(PaperError::Runtime)?;
                    let mut done = Vec::new();
                    loop {
                        let index = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(&job) = jobs.get(index) else {
                            return Ok(done);
                        };
                        let (case, law) = runs_wanted[job.run()];
                        let result = match job {
                            Job::Wire(_) => {
                                let wire = runtime.block_on(wire::run_over_the_wire(
                                    case,
                                    law,
                                    args.duration,
                                    mode,
                                    hcm,
                                    variant,
                                ))?;
                                eprintln!(
                                    "paper: case {} {:<10} over the wire: l1 {:.3e} m, {} cycles, {:.1} s",
                                    case.number(),
                                    law.display_name(),
                                    wire.wire[0],
                                    wire.cycles,
                                    wire.wall_s,
                                );
                                JobResult::Wire(Box::new(wire))
                            }
                            Job::Offline(_) => {
                                let offline =
                                    offline_run(hcm, trajectory, case, law, duration, variant)?;
                                eprintln!(
                                    "paper: case {} {:<10} offline:       l1 {:.3e} m, {:.1} s",
                                    case.number(),
                                    law.display_name(),
                                    offline.rmse[0],
                                    offline.wall_s,
                                );
                                JobResult::Offline(Box::new(offline))
                            }
                        };
                        done.push((job, result));
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    let mut wires: Vec<Option<PaperRun>> = runs_wanted.iter().map(|_| None).collect();
    let mut offlines: Vec<Option<Offline>> = runs_wanted.iter().map(|_| None).collect();
    for result in results {
        for (job, done) in result? {
            match done {
                JobResult::Wire(run) => wires[job.run()] = Some(*run),
                JobResult::Offline(offline) => offlines[job.run()] = Some(*offline),
            }
        }
    }
    // Every job ran (a worker that failed returned its error above).
    let runs: Vec<PaperRun> = wires
        .into_iter()
        .zip(offlines)
        .filter_map(|(wire, offline)| {
            let (wire, offline) = (wire?, offline?);
            Some(PaperRun {
                offline: offline.rmse,
                offline_split: offline.rmse_before.zip(offline.rmse_after),
                offline_wall_s: offline.wall_s,
                ..wire
            })
        })
        .collect();
    let mut files = Vec::new();
    if !args.no_figures {
        let started = std::time::Instant::now();
        // One thread per case: the figures of a case are independent of the
        // other's.
        let written: Vec<Result<Vec<plots::Written>, plots::PlotError>> =
            std::thread::scope(|scope| {
                let handles: Vec<_> = cases
                    .iter()
                    .map(|&case| {
                        let runs = &runs;
                        let out = &args.out;
                        scope.spawn(move || {
                            let traces: Vec<Trace> = runs
                                .iter()
                                .filter(|r| r.case == case)
                                .map(|r| r.trace.clone())
                                .collect();
                            let mut options = FigureOptions::for_case(case);
                            options.title = format!(
                                "Case {}, over the wire (sim-umac lockstep)",
                                case.number()
                            );
                            plots::write_all(&traces, &options, out)
                        })
                    })
                    .collect();
                handles
                    .into_iter()
                    .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                    .collect()
            });
        for w in written {
            for w in w? {
                files.push(w.png);
                files.push(w.svg);
            }
        }
        eprintln!(
            "paper: {} figure files in {:.1} s",
            files.len(),
            started.elapsed().as_secs_f64()
        );
    }
    let shipped = embedded_config()?;
    let mode = args
        .cyclic_mode
        .map_or(shipped.umac.cyclic_mode, CyclicMode::from);
    Ok(PaperReport {
        rate_hz: shipped.rt.rate_hz,
        cyclic_mode: mode.name(),
        duration,
        runs,
        files,
    })
}
