//! `hcm-gateway simulate`: runs the paper's case 1 or 2 offline and prints
//! the RMSE per joint in the form of the paper's Table 3 (or one JSON
//! object), optionally writing every controller cycle to CSV and the
//! paper's figures (PNG and SVG) beside it.

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use hcm_model::{D2Reading, DeviationPattern, HcmConfig, Trajectory};
use serde_json::{json, Map, Value};

use crate::control::gains::Law;
use crate::control::{EstimatorConfig, ResistiveTerm, Switching};
use crate::plots::{self, FigureOptions, Trace};
use crate::simulate::{
    self, Case, CurrentNoise, PaperRow, RunOptions, RunResult, SimulateError, AXIS_NAMES,
    PAPER_TABLE_3,
};

/// The paper's cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CaseArg {
    /// Disturbances switched on at 12 s: BC vs ABSMC+NDO.
    #[value(name = "1")]
    One,
    /// Disturbances from 0 s: ABSMC vs ABSMC+NDO (Table 3).
    #[value(name = "2")]
    Two,
}

/// The controllers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LawArg {
    /// Backstepping, gains eq. (46).
    Bc,
    /// Adaptive backstepping sliding mode, gains eq. (47).
    Absmc,
    /// ABSMC with the disturbance observer, gains eq. (48).
    AbsmcNdo,
    /// ABSMC with the second-order, delay-compensated observer, eq. (48)'s
    /// gains and bandwidths (not the paper's).
    #[value(name = "absmc-ndo2")]
    AbsmcNdo2,
}

impl From<CaseArg> for Case {
    fn from(arg: CaseArg) -> Self {
        match arg {
            CaseArg::One => Case::One,
            CaseArg::Two => Case::Two,
        }
    }
}

impl From<LawArg> for Law {
    fn from(arg: LawArg) -> Self {
        match arg {
            LawArg::Bc => Law::Bc,
            LawArg::Absmc => Law::Absmc,
            LawArg::AbsmcNdo => Law::AbsmcNdo,
            LawArg::AbsmcNdo2 => Law::AbsmcNdo2,
        }
    }
}

/// Options of `simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The paper's simulation case.
    #[arg(long, value_enum)]
    pub case: CaseArg,
    /// Run only this controller (default: the paper's comparison for the
    /// case, i.e. bc and absmc-ndo for case 1, absmc and absmc-ndo for case 2).
    #[arg(long, value_enum)]
    pub controller: Option<LawArg>,
    /// Write a CSV of every controller cycle per run, and the figures of the
    /// runs (PNG and SVG, see docs/results.md), into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Machine parameters (default: the shipped config/hcm.toml).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Desired trajectory (default: the shipped config/trajectory-dip.toml).
    #[arg(long, value_name = "FILE")]
    pub trajectory: Option<PathBuf>,
    /// Simulated time in seconds (default: the trajectory's duration).
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Velocity estimator bandwidth (rad/s; default: the daemon's default,
    /// 400 rad/s).
    #[arg(long, value_name = "RAD_PER_S")]
    pub estimator_bandwidth: Option<f64>,
    /// The voltage law's resistive term: `damped` R(i − s) keeps the motor's
    /// electrical pole; `paper` R·i is eq. (36) as printed.
    #[arg(long, value_enum, default_value_t = ResistiveArg::Damped)]
    pub resistive_term: ResistiveArg,
    /// Initial switching gain δ̂(0) of ABSMC and ABSMC+NDO (A/s; the paper
    /// does not give it).
    #[arg(long, value_name = "AMPS_PER_S", default_value_t = 0.0)]
    pub delta_initial: f64,
    /// Replace sgn(s) by the boundary layer sat(s/WIDTH), WIDTH in A.
    #[arg(long, value_name = "AMPS")]
    pub boundary_layer: Option<f64>,
    /// Deviate the true machine's parameters by ±deviation each, drawn from
    /// this seed (default: every parameter in its adverse direction).
    #[arg(long, value_name = "SEED")]
    pub deviation_seed: Option<u64>,
    /// Add white Gaussian noise of this standard deviation to the ADC's
    /// current samples (A, e.g. 0.01), seeded by --noise-seed.
    #[arg(long, value_name = "AMPS")]
    pub current_noise: Option<f64>,
    /// Hold each output on the plant this many periods after its sample,
    /// as the realtime link does (0 to 4; default 0: at once, as lockstep
    /// does). ABSMC+NDO2 predicts across its configured
    /// `output_delay_periods` (--gateway-config), not across this.
    #[arg(long, value_name = "PERIODS", default_value_t = 0.0)]
    pub link_delay: f64,
    /// The current noise's seed.
    #[arg(long, value_name = "SEED", default_value_t = 1)]
    pub noise_seed: u64,
    /// Eq. (43)'s d2 on the true plant: a voltage (`volts`) or a current
    /// rate (`amps-per-second`, i.e. L·d2 volts).
    #[arg(long, value_enum, default_value_t = D2Arg::Volts)]
    pub d2_reading: D2Arg,
    /// Hold at the dip's start for SECONDS first, on the nominal undisturbed
    /// plant from rest with no current, controllers running (as `paper`
    /// starts its runs over the wire: 1 s); errors count from the dip.
    #[arg(long, value_name = "SECONDS")]
    pub lead_in: Option<f64>,
    /// Take every law's gains and the control options from this daemon
    /// configuration's [controller], the estimator from its [estimator]
    /// (and the machine from its [model], unless --config is given), as
    /// `hcm-gateway run` would.
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with_all = ["resistive_term", "delta_initial", "boundary_layer", "estimator_bandwidth"]
    )]
    pub gateway_config: Option<PathBuf>,
}

/// Eq. (43)'s d2 reading on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum D2Arg {
    /// d2 in volts beside u.
    Volts,
    /// d2 in A/s in the current's rate.
    AmpsPerSecond,
}

impl From<D2Arg> for D2Reading {
    fn from(arg: D2Arg) -> Self {
        match arg {
            D2Arg::Volts => D2Reading::Volts,
            D2Arg::AmpsPerSecond => D2Reading::AmpsPerSecond,
        }
    }
}

/// The voltage law's resistive term.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ResistiveArg {
    /// R·(i − s): keeps the motor's electrical damping.
    Damped,
    /// R·i as in eq. (36).
    Paper,
}

/// Runs the command; returns what to print.
pub fn execute(args: &SimulateArgs) -> Result<String, SimulateError> {
    let gateway = match &args.gateway_config {
        Some(path) => Some(crate::config::Config::load(path)?),
        None => None,
    };
    let config = match (&args.config, &gateway) {
        (Some(path), _) => HcmConfig::from_file(path)?,
        (None, Some(gateway)) => gateway.mechanism().clone(),
        (None, None) => HcmConfig::shipped(),
    };
    let trajectory = match &args.trajectory {
        Some(path) => Trajectory::from_file(path, &config)?,
        None => Trajectory::shipped_for(&config),
    };
    let case = Case::from(args.case);
    let laws: Vec<Law> = match args.controller {
        Some(law) => vec![Law::from(law)],
        None => {
            let (baseline, proposed) = case.paper_comparison();
            vec![baseline, proposed]
        }
    };
    let mut results = Vec::new();
    for law in laws {
        let options = RunOptions {
            duration: args.duration,
            record: args.out.is_some(),
            estimator: match (&gateway, args.estimator_bandwidth) {
                (Some(g), _) => g.estimator(),
                (None, Some(bandwidth)) => EstimatorConfig { bandwidth },
                (None, None) => EstimatorConfig::default(),
            },
            resistive_term: match args.resistive_term {
                ResistiveArg::Damped => ResistiveTerm::Damped,
                ResistiveArg::Paper => ResistiveTerm::Paper,
            },
            delta_initial: args.delta_initial,
            switching: match args.boundary_layer {
                Some(width) => Switching::Saturation { width },
                None => Switching::Sign,
            },
            controller: gateway.as_ref().map(|g| g.controller),
            deviation_pattern: args
                .deviation_seed
                .map_or(DeviationPattern::Adverse, DeviationPattern::Seeded),
            current_noise: args.current_noise.map(|sigma| CurrentNoise {
                sigma,
                seed: args.noise_seed,
            }),
            output_delay_periods: args.link_delay,
            d2_reading: args.d2_reading.into(),
            lead_in: args.lead_in,
            ..RunOptions::new(case, law)
        };
        let result = simulate::run(&config, &trajectory, &options)?;
        if let Some(dir) = &args.out {
            let path = simulate::write_csv(&result, dir)?;
            tracing::info!(path = %path.display(), "wrote cycle log");
        }
        results.push(result);
    }
    if let Some(dir) = &args.out {
        write_figures(&results, dir)?;
    }
    Ok(if args.json {
        json_report(&results).to_string()
    } else {
        table_report(&results)
    })
}

/// The paper's figures and the overview of all runs, beside the CSVs;
/// named `case<N>-…` for the comparison, `case<N>-<law>-…` for one law.
fn write_figures(results: &[RunResult], dir: &Path) -> Result<(), SimulateError> {
    let Some(first) = results.first() else {
        return Ok(());
    };
    let runs: Vec<Trace> = results.iter().map(Trace::from_run).collect();
    let mut options = FigureOptions::for_case(first.case);
    if let [only] = results {
        options.file_prefix = format!("case{}-{}", only.case.number(), only.law.name());
    }
    plots::write_all(&runs, &options, dir)?;
    Ok(())
}

fn per_axis(values: &[f64; 8]) -> Value {
    let map: Map<String, Value> = AXIS_NAMES
        .iter()
        .zip(values)
        .map(|(n, v)| (n.to_string(), json!(v)))
        .collect();
    Value::Object(map)
}

fn run_json(result: &RunResult) -> Map<String, Value> {
    let mut object = Map::new();
    object.insert("case".into(), json!(result.case.number()));
    object.insert("controller".into(), json!(result.law.name()));
    object.insert("duration_s".into(), json!(result.duration));
    object.insert("period_s".into(), json!(result.period));
    object.insert("rmse".into(), per_axis(&result.rmse));
    if let Some(before) = &result.rmse_before {
        object.insert("rmse_before_switch_on".into(), per_axis(before));
    }
    if let Some(after) = &result.rmse_after {
        object.insert("rmse_after_switch_on".into(), per_axis(after));
    }
    object.insert("max_error".into(), per_axis(&result.max_error));
    let chattering: Map<String, Value> = AXIS_NAMES
        .iter()
        .zip(&result.chattering())
        .map(|(n, c)| {
            (
                n.to_string(),
                json!({
                    "total_variation_v_per_s": c.total_variation_per_second,
                    "rms_above_50hz_v": c.rms_above_cutoff,
                }),
            )
        })
        .collect();
    object.insert("chattering".into(), Value::Object(chattering));
    object.insert("clamped_cycles".into(), json!(result.clamped_cycles));
    if result.case == Case::Two && result.law != Law::Bc {
        let paper: Map<String, Value> = PAPER_TABLE_3
            .iter()
            .filter_map(|row| {
                let figure = row.of(result.law)?;
                Some((AXIS_NAMES[row.axis].to_string(), json!(figure.value())))
            })
            .collect();
        object.insert("paper_rmse".into(), Value::Object(paper));
    }
    object
}

/// One JSON object: the last run (the proposed controller) at the top level,
/// the paper's baseline, when it ran, under `baseline`.
fn json_report(results: &[RunResult]) -> Value {
    let (last, earlier) = results.split_last().expect("at least one run");
    let mut object = run_json(last);
    if let Some(baseline) = earlier.first() {
        object.insert("baseline".into(), Value::Object(run_json(baseline)));
    }
    Value::Object(object)
}

fn table_report(results: &[RunResult]) -> String {
    let mut out = String::new();
    let first = &results[0];
    let case = first.case;
    out.push_str(&format!(
        "Case {}: disturbances from {} s; {:.1} s at {:.0} Hz; true plant deviated per config/hcm.toml\n\n",
        case.number(),
        case.disturbance_on_at(),
        first.duration,
        1.0 / first.period
    ));
    let unit = |axis: usize| if (4..6).contains(&axis) { "rad" } else { "m" };
    let paper = |law: Law, row: &PaperRow| match row.of(law) {
        Some(figure) if case == Case::Two => format!("{:.2e}", figure.value()),
        _ => "-".into(),
    };

    out.push_str(&format!("{:<25}", "RMSE (Table 3 form)"));
    for r in results {
        out.push_str(&format!("  {:>11} {:>9}", r.law.display_name(), "(paper)"));
    }
    out.push('\n');
    for row in &PAPER_TABLE_3 {
        let label = format!(
            "{} ({}, {})",
            row.joint,
            AXIS_NAMES[row.axis],
            unit(row.axis)
        );
        out.push_str(&format!("{label:<25}"));
        for r in results {
            out.push_str(&format!(
                "  {:>11.3e} {:>9}",
                r.rmse[row.axis],
                paper(r.law, row)
            ));
        }
        out.push('\n');
    }

    out.push_str("\nAll axes, RMSE");
    let split = case == Case::One;
    for r in results {
        if split {
            out.push_str(&format!(
                " {:>12} {:>12}",
                format!("{} <12s", r.law.display_name()),
                format!("{} >=12s", r.law.display_name())
            ));
        } else {
            out.push_str(&format!(" {:>12}", r.law.display_name()));
        }
    }
    if results.len() == 2 {
        out.push_str(&format!(" {:>10}", "ratio"));
    }
    out.push('\n');
    for (axis, name) in AXIS_NAMES.iter().enumerate() {
        out.push_str(&format!("{:<14}", format!("{name} ({})", unit(axis))));
        for r in results {
            match (split, r.rmse_before, r.rmse_after) {
                (true, Some(b), Some(a)) => {
                    out.push_str(&format!(" {:>12.3e} {:>12.3e}", b[axis], a[axis]))
                }
                _ => out.push_str(&format!(" {:>12.3e}", r.rmse[axis])),
            }
        }
        if let [base, proposed] = results {
            let (num, den) = match (split, base.rmse_after, proposed.rmse_after) {
                (true, Some(a), Some(b)) => (a[axis], b[axis]),
                _ => (base.rmse[axis], proposed.rmse[axis]),
            };
            out.push_str(&format!(" {:>10.2}", num / den));
        }
        out.push('\n');
    }
    if results.len() == 2 {
        out.push_str(if split {
            "(ratio: baseline / proposed after the switch-on)\n"
        } else {
            "(ratio: baseline / proposed)\n"
        });
    }

    out.push_str("\nChattering of u: total variation (V/s) / RMS above 50 Hz (V)\n");
    let chattering: Vec<_> = results.iter().map(RunResult::chattering).collect();
    for (axis, name) in AXIS_NAMES.iter().enumerate() {
        out.push_str(&format!("{name:<8}"));
        for (r, c) in results.iter().zip(&chattering) {
            let c = &c[axis];
            out.push_str(&format!(
                "  {:>10}: {:>9.1} / {:<9.3e}",
                r.law.display_name(),
                c.total_variation_per_second,
                c.rms_above_cutoff
            ));
        }
        out.push('\n');
    }
    for r in results {
        if r.clamped_cycles > 0 {
            out.push_str(&format!(
                "{}: voltage clamped in {} cycles\n",
                r.law.display_name(),
                r.clamped_cycles
            ));
        }
    }
    out
}
