//! The offline closed loop: the model's true plant (RK4 at
//! `plant.plant_rate_hz`), its sensors (encoder counts, ADC and DAC
//! quantisation) and desired trajectory, the state estimator, and the
//! backstepping controllers — the 6-DOF law on axes 1–6 and the same law
//! with `N = 1` on each travel axis (7, 8).
//!
//! One cycle at `t_k`: sample the true state through the sensors, estimate
//! velocities, evaluate the trajectory, step the controllers, quantise the
//! voltages through the DAC, and hold them on the plant until `t_{k+1}`
//! (no computation delay). Tracking errors are those of the true positions.

use std::io::Write;
use std::path::{Path, PathBuf};

use hcm_model::seeded::GaussianNoise;
use hcm_model::{
    D2Reading, DeviationPattern, HcmConfig, Plant, PlantOptions, PlantState, Scaling, Trajectory,
    Vector, AXES,
};
use serde::Serialize;

use crate::control::chattering::{self, Chattering};
use crate::control::gains::Law;
pub use crate::control::AxisControllers;
use crate::control::{
    ControllerSettings, EstimatorConfig, GainError, Measurement, Output, ResistiveTerm,
    StateEstimator, Switching,
};

/// Axis names in the model's order.
pub const AXIS_NAMES: [&str; AXES] = ["l1", "l2", "l3", "l4", "phi1", "phi2", "travel1", "travel2"];

/// Which of the paper's two simulation cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Case {
    /// Disturbances switched on at 12 s (BC vs ABSMC+NDO).
    One,
    /// Disturbances from 0 s (ABSMC vs ABSMC+NDO).
    Two,
}

impl Case {
    /// The case's number, 1 or 2.
    pub fn number(self) -> u8 {
        match self {
            Self::One => 1,
            Self::Two => 2,
        }
    }

    /// When the disturbances switch on (s).
    pub fn disturbance_on_at(self) -> f64 {
        match self {
            Self::One => 12.0,
            Self::Two => 0.0,
        }
    }

    /// The paper's comparison for this case: (baseline, proposed).
    pub fn paper_comparison(self) -> (Law, Law) {
        match self {
            Self::One => (Law::Bc, Law::AbsmcNdo),
            Self::Two => (Law::Absmc, Law::AbsmcNdo),
        }
    }
}

/// How one closed-loop run is set up.
#[derive(Debug, Clone, Copy)]
pub struct RunOptions {
    /// The paper's case.
    pub case: Case,
    /// The law on all eight axes (the paper's gains for it).
    pub law: Law,
    /// Simulated time (s); `None` for the trajectory's duration.
    pub duration: Option<f64>,
    /// Keep a record of every cycle (for `--out`).
    pub record: bool,
    /// The state estimator's options.
    pub estimator: EstimatorConfig,
    /// The voltage law's resistive term.
    pub resistive_term: ResistiveTerm,
    /// Initial switching gain `δ̂(0)` of the sliding laws (A/s; the paper
    /// does not give it).
    pub delta_initial: f64,
    /// The switching function of the sliding laws (the paper's `sgn` by default).
    pub switching: Switching,
    /// Every law's gains and the options of a daemon configuration's
    /// `[controller]` (`law` still picks the law); when given, the three
    /// fields above are not used.
    pub controller: Option<ControllerSettings>,
    /// How the true machine deviates from the nominal model (default: the
    /// adverse direction of every parameter, `DeviationPattern::Adverse`).
    pub deviation_pattern: DeviationPattern,
    /// Gaussian noise on the ADC's current samples, before quantisation.
    pub current_noise: Option<CurrentNoise>,
    /// How eq. (43)'s `d2` enters the true plant (V or A/s).
    pub d2_reading: D2Reading,
    /// Seconds to hold at the dip's start before the run, on the nominal,
    /// undisturbed plant from rest with no current (brakes just released),
    /// with the controllers and the estimator running — as `paper`'s run
    /// over the wire starts. The case's plant takes over, its clock at 0,
    /// when the dip starts; errors count from then. `None`: the run starts
    /// at rest with the holding currents and every estimate at zero.
    pub lead_in: Option<f64>,
    /// Periods from the sample to the start of its output's hold on the
    /// plant (the realtime link's delay, docs/control.md "State prediction
    /// across the output delay"): 0, offline and in lockstep, applies each
    /// output at once. The controller is told nothing of it; ABSMC+NDO2's
    /// `output_delay_periods` is its own (from `controller`).
    pub output_delay_periods: f64,
}

/// The outputs on their way to the plant under an output delay of
/// `(m + f)` periods: over a period the plant holds the output of `m + 1`
/// cycles before for its first `f·T` and that of `m` cycles before for the
/// rest (zero before the first).
struct DelayLine {
    whole: usize,
    fraction: f64,
    /// The last `whole + 2` outputs, newest first.
    outputs: Vec<[f64; AXES]>,
}

impl DelayLine {
    fn new(periods: f64) -> Self {
        let whole = periods.floor() as usize;
        Self {
            whole,
            fraction: periods - whole as f64,
            outputs: vec![[0.0; AXES]; whole + 2],
        }
    }

    /// Queues `output` (computed at `t`) and advances `plant` over the
    /// period from `t` with what the delay lets through.
    fn advance(&mut self, plant: &mut Plant, output: &[f64; AXES], t: f64, period: f64) {
        self.outputs.rotate_right(1);
        self.outputs[0] = *output;
        let (older, newer) = (self.outputs[self.whole + 1], self.outputs[self.whole]);
        if self.fraction > 0.0 {
            let split = self.fraction * period;
            plant.advance(&older, t, split);
            plant.advance(&newer, t + split, period - split);
        } else {
            plant.advance(&newer, t, period);
        }
    }
}

/// White Gaussian noise on every axis' measured current (the ADC's input),
/// reproducible from its seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurrentNoise {
    /// Standard deviation (A).
    pub sigma: f64,
    /// The generator's seed.
    pub seed: u64,
}

impl RunOptions {
    /// The whole trajectory, no record, the default estimator.
    pub fn new(case: Case, law: Law) -> Self {
        Self {
            case,
            law,
            duration: None,
            record: false,
            estimator: EstimatorConfig::default(),
            resistive_term: ResistiveTerm::default(),
            delta_initial: 0.0,
            switching: Switching::Sign,
            controller: None,
            deviation_pattern: DeviationPattern::Adverse,
            current_noise: None,
            d2_reading: D2Reading::Volts,
            lead_in: None,
            output_delay_periods: 0.0,
        }
    }
}

impl RunOptions {
    /// The paper's gains for the law with these options, as the daemon's
    /// `[controller]` section would hold them.
    pub fn controller_settings(&self) -> ControllerSettings {
        if let Some(settings) = self.controller {
            return ControllerSettings {
                kind: self.law,
                ..settings
            };
        }
        let mut settings = ControllerSettings {
            kind: self.law,
            resistive_term: self.resistive_term,
            ..ControllerSettings::default()
        };
        if let Some(sliding) = settings.sliding_mut(self.law) {
            sliding.delta_initial = self.delta_initial;
            sliding.switching = self.switching;
        }
        settings
    }
}

/// One controller cycle as logged to CSV.
#[derive(Debug, Clone, Copy)]
pub struct CycleRecord {
    /// Time (s).
    pub t: f64,
    /// Desired positions.
    pub desired: [f64; AXES],
    /// True positions.
    pub actual: [f64; AXES],
    /// True currents (A).
    pub current: [f64; AXES],
    /// Applied voltages after the DAC (V).
    pub voltage: [f64; AXES],
    /// True lumped mechanical disturbance seen by the nominal model (N, N·m).
    pub d1: [f64; AXES],
    /// Estimated `d̂1`.
    pub d1_hat: [f64; AXES],
    /// True lumped electrical disturbance (V).
    pub d2: [f64; AXES],
    /// Estimated `d̂2`.
    pub d2_hat: [f64; AXES],
    /// Adapted switching gain `δ̂`.
    pub delta_hat: [f64; AXES],
    /// Sliding variable `s` (A; zero for BC).
    pub s: [f64; AXES],
    /// Current error `z3 = i − α2` (A).
    pub z3: [f64; AXES],
}

/// Root mean square errors over a time window, per axis.
#[derive(Debug, Clone, Copy, Default)]
struct Accumulator {
    sum: [f64; AXES],
    count: usize,
}

impl Accumulator {
    fn add(&mut self, error: &[f64; AXES]) {
        for (s, e) in self.sum.iter_mut().zip(error) {
            *s += e * e;
        }
        self.count += 1;
    }

    fn rmse(&self) -> Option<[f64; AXES]> {
        (self.count > 0).then(|| self.sum.map(|s| (s / self.count as f64).sqrt()))
    }
}

/// The outcome of one closed-loop run.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// The case run.
    pub case: Case,
    /// The law run.
    pub law: Law,
    /// Simulated time (s).
    pub duration: f64,
    /// Control period (s).
    pub period: f64,
    /// RMSE per axis over the whole run (m or rad).
    pub rmse: [f64; AXES],
    /// RMSE before the disturbances switch on (case 1 only).
    pub rmse_before: Option<[f64; AXES]>,
    /// RMSE from the switch-on onwards (case 1 only).
    pub rmse_after: Option<[f64; AXES]>,
    /// Largest |error| per axis.
    pub max_error: [f64; AXES],
    /// The applied voltage of every cycle (after the DAC).
    pub voltages: Vec<[f64; AXES]>,
    /// Cycles in which some voltage was clamped.
    pub clamped_cycles: usize,
    /// Every cycle, when recorded.
    pub records: Vec<CycleRecord>,
}

/// A run could not be set up or written.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    /// The paper's gains were rejected (a defect) or the voltage limit is invalid.
    #[error("controller configuration: {0}")]
    Gains(#[from] GainError),
    /// The model's configuration could not be loaded.
    #[error(transparent)]
    Config(#[from] hcm_model::ConfigError),
    /// The daemon configuration given for its `[controller]` is invalid.
    #[error(transparent)]
    GatewayConfig(#[from] crate::config::ConfigError),
    /// The current noise's standard deviation is negative or not finite.
    #[error("current noise σ = {0} A: must be a finite number ≥ 0")]
    Noise(f64),
    /// The plant's output delay is negative, not finite or beyond
    /// [`crate::control::gains::MAX_OUTPUT_DELAY_PERIODS`].
    #[error("link delay {0} periods: must be a finite number from 0 to 4")]
    OutputDelay(f64),
    /// The lead-in hold is negative or not finite.
    #[error("lead-in {0} s: must be a finite number of seconds ≥ 0")]
    LeadIn(f64),
    /// The requested simulated time is not a positive number of periods.
    #[error("duration {0} s: must be a positive number of seconds, at least one control period")]
    Duration(f64),
    /// The figures could not be written.
    #[error("figures: {0}")]
    Plot(#[from] crate::plots::PlotError),
    /// The CSV could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
}

/// One diagnostic of the 6-DOF and the two travel controllers as eight axes.
pub(crate) fn gather(
    o6: &Output<6>,
    o1: &[Output<1>; 2],
    pick: impl Fn(&crate::control::Diagnostics<6>) -> Vector<6>,
    pick1: impl Fn(&crate::control::Diagnostics<1>) -> Vector<1>,
) -> [f64; AXES] {
    let six = pick(&o6.diagnostics);
    let mut out = [0.0; AXES];
    out[..6].copy_from_slice(six.as_slice());
    out[6] = pick1(&o1[0].diagnostics)[0];
    out[7] = pick1(&o1[1].diagnostics)[0];
    out
}

/// What the controller sees of the true plant state: the encoders' counts
/// and the ADC's currents, through the state estimator (`dt` since the last
/// sample).
pub fn sense(
    scaling: &Scaling,
    estimator: &mut StateEstimator<AXES>,
    truth: &PlantState,
    dt: f64,
) -> Measurement<AXES> {
    let q: [f64; AXES] = truth.q.into();
    let i: [f64; AXES] = truth.i.into();
    let q_measured = scaling.positions(&scaling.encoder_counts(&q));
    let i_measured = scaling.currents(&scaling.adc_counts(&i));
    estimator.update(
        &Vector::<AXES>::from(q_measured),
        &Vector::<AXES>::from(i_measured),
        dt,
    )
}

/// Runs one closed loop on the machine `config` along `trajectory`.
pub fn run(
    config: &HcmConfig,
    trajectory: &Trajectory,
    options: &RunOptions,
) -> Result<RunResult, SimulateError> {
    options.estimator.validate()?;
    let switch_on = options.case.disturbance_on_at();
    // The paper's lumped disturbances include the model error (w1, w2 in
    // eq. 4), and case 1 has "no disturbances" before the switch-on: the
    // plant is the nominal machine until then (`deviation_on_at`).
    let plant_options = PlantOptions {
        pattern: options.deviation_pattern,
        d2_reading: options.d2_reading,
        ..match options.case {
            Case::One => PlantOptions::case1(config),
            Case::Two => PlantOptions::case2(config),
        }
    };
    if let Some(noise) = options.current_noise {
        if !(noise.sigma.is_finite() && noise.sigma >= 0.0) {
            return Err(SimulateError::Noise(noise.sigma));
        }
    }
    let mut noise = options
        .current_noise
        .map(|n| GaussianNoise::new(n.sigma, n.seed));
    let mut plant = Plant::new(config, plant_options);
    let scaling = Scaling::from_config(config);
    let mut controllers = AxisControllers::from_settings(
        &options.controller_settings(),
        plant.nominal_hcm().clone(),
        [
            plant.nominal_travel(0).clone(),
            plant.nominal_travel(1).clone(),
        ],
        config.drive.voltage_limit,
    )?;
    let mut estimator = StateEstimator::<AXES>::new(options.estimator);

    let period = 1.0 / config.plant.control_rate_hz;
    let delay = options.output_delay_periods;
    crate::control::gains::check_output_delay("link delay", delay)
        .map_err(|_| SimulateError::OutputDelay(delay))?;
    let mut on_the_way = DelayLine::new(delay);
    // Offline the link is the replayed delay.
    controllers.set_link_output_delay(delay)?;
    let duration = options.duration.unwrap_or_else(|| trajectory.duration());
    if !(duration.is_finite() && duration >= period) {
        return Err(SimulateError::Duration(duration));
    }
    let cycles = (duration / period).round() as usize;
    let start = trajectory.eval(0.0);
    let rest = plant.rest_state(&start.q);
    plant.set_state(rest);
    if let Some(hold) = options.lead_in {
        if !(hold.is_finite() && hold >= 0.0) {
            return Err(SimulateError::LeadIn(hold));
        }
        let mut holding = Plant::new(
            config,
            PlantOptions {
                disturbance_on_at: f64::INFINITY,
                deviation_on_at: f64::INFINITY,
                ..plant_options
            },
        );
        holding.set_state(PlantState {
            q: start.q,
            ..PlantState::default()
        });
        let mut still = start;
        still.qd = Vector::zeros();
        still.qdd = Vector::zeros();
        still.qddd = Vector::zeros();
        for k in 0..(hold / period).round() as usize {
            let mut truth = *holding.state();
            if let Some(source) = &mut noise {
                for axis in 0..AXES {
                    truth.i[axis] += source.sample();
                }
            }
            let measured = sense(&scaling, &mut estimator, &truth, period);
            let (u, _, _) = controllers.step(&measured, &still, period);
            let applied = scaling.motor_volts_of_dac(&scaling.dac_counts_for_motor(&u));
            controllers.applied(&applied);
            on_the_way.advance(&mut holding, &applied, k as f64 * period, period);
        }
        plant.set_state(*holding.state());
    }

    let (mut whole, mut before, mut after) = (
        Accumulator::default(),
        Accumulator::default(),
        Accumulator::default(),
    );
    let mut max_error = [0.0f64; AXES];
    let mut voltages: Vec<[f64; AXES]> = Vec::with_capacity(cycles);
    let mut records = Vec::with_capacity(if options.record { cycles } else { 0 });
    let mut clamped_cycles = 0;

    for k in 0..cycles {
        let t = k as f64 * period;
        let truth = *plant.state();
        let q: [f64; AXES] = truth.q.into();
        let i: [f64; AXES] = truth.i.into();
        let measured = match &mut noise {
            Some(source) => {
                let mut noisy = truth;
                for axis in 0..AXES {
                    noisy.i[axis] += source.sample();
                }
                sense(&scaling, &mut estimator, &noisy, period)
            }
            None => sense(&scaling, &mut estimator, &truth, period),
        };
        let desired = trajectory.eval(t);

        let error: [f64; AXES] = std::array::from_fn(|a| q[a] - desired.q[a]);
        whole.add(&error);
        if options.case == Case::One {
            if t < switch_on {
                before.add(&error)
            } else {
                after.add(&error)
            }
        }
        for (m, e) in max_error.iter_mut().zip(&error) {
            *m = m.max(e.abs());
        }

        let (u, o6, o1) = controllers.step(&measured, &desired, period);
        let applied = scaling.motor_volts_of_dac(&scaling.dac_counts_for_motor(&u));
        controllers.applied(&applied);
        if o6
            .diagnostics
            .clamped
            .iter()
            .chain(o1.iter().flat_map(|o| o.diagnostics.clamped.iter()))
            .any(|c| *c)
        {
            clamped_cycles += 1;
        }
        voltages.push(applied);

        if options.record {
            let disturbances = plant.applied_disturbances();
            records.push(CycleRecord {
                t,
                desired: desired.q.into(),
                actual: q,
                current: i,
                voltage: applied,
                d1: disturbances.d1_lumped.into(),
                d1_hat: gather(&o6, &o1, |d| d.d1_hat, |d| d.d1_hat),
                d2: disturbances.d2_lumped.into(),
                d2_hat: gather(&o6, &o1, |d| d.d2_hat, |d| d.d2_hat),
                delta_hat: gather(&o6, &o1, |d| d.delta_hat, |d| d.delta_hat),
                s: gather(&o6, &o1, |d| d.s, |d| d.s),
                z3: gather(&o6, &o1, |d| d.z3, |d| d.z3),
            });
        }
        on_the_way.advance(&mut plant, &applied, t, period);
    }

    Ok(RunResult {
        case: options.case,
        law: options.law,
        duration,
        period,
        rmse: whole.rmse().unwrap_or([0.0; AXES]),
        rmse_before: before.rmse(),
        rmse_after: after.rmse(),
        max_error,
        voltages,
        clamped_cycles,
        records,
    })
}

impl RunResult {
    /// Chattering of each axis' voltage: total variation per second and the
    /// RMS above 50 Hz (post-processing, not part of the closed loop).
    pub fn chattering(&self) -> [Chattering; AXES] {
        std::array::from_fn(|a| {
            let signal: Vec<f64> = self.voltages.iter().map(|u| u[a]).collect();
            chattering::measure(&signal, self.period, CHATTERING_CUTOFF_HZ)
        })
    }
}

/// The cut-off above which voltage content counts as chattering (Hz).
pub const CHATTERING_CUTOFF_HZ: f64 = 50.0;

/// Writes every recorded cycle of `result` to `dir/case<N>-<law>.csv`.
pub fn write_csv(result: &RunResult, dir: &Path) -> Result<PathBuf, SimulateError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| SimulateError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let path = dir.join(format!(
        "case{}-{}.csv",
        result.case.number(),
        result.law.name()
    ));
    let file = std::fs::File::create(&path).map_err(io(&path))?;
    let mut out = std::io::BufWriter::new(file);
    let columns = [
        "q_desired",
        "q",
        "i",
        "u",
        "d1",
        "d1_hat",
        "d2",
        "d2_hat",
        "delta_hat",
        "s",
        "z3",
    ];
    let mut header = String::from("t");
    for column in columns {
        for axis in AXIS_NAMES {
            header.push_str(&format!(",{column}_{axis}"));
        }
    }
    writeln!(out, "{header}").map_err(io(&path))?;
    for r in &result.records {
        let mut line = format!("{:.4}", r.t);
        for values in [
            &r.desired,
            &r.actual,
            &r.current,
            &r.voltage,
            &r.d1,
            &r.d1_hat,
            &r.d2,
            &r.d2_hat,
            &r.delta_hat,
            &r.s,
            &r.z3,
        ] {
            for v in values {
                line.push_str(&format!(",{v:.9e}"));
            }
        }
        writeln!(out, "{line}").map_err(io(&path))?;
    }
    out.flush().map_err(io(&path))?;
    Ok(path)
}

/// A figure as the paper prints it: `mantissa`×10^`exponent` (Table 3
/// writes 27.1×10⁻⁵, not 2.71×10⁻⁴).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperFigure {
    pub mantissa: f64,
    pub exponent: i32,
}

impl PaperFigure {
    /// The figure's value: exactly the literal `mantissa`e`exponent`.
    pub fn value(self) -> f64 {
        format!("{}e{}", self.mantissa, self.exponent)
            .parse()
            .unwrap_or(f64::NAN)
    }
}

impl std::fmt::Display for PaperFigure {
    /// As printed: `27.1×10⁻⁵`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        const SUPERSCRIPT: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
        write!(f, "{}×10", self.mantissa)?;
        if self.exponent < 0 {
            f.write_str("⁻")?;
        }
        for digit in self.exponent.unsigned_abs().to_string().bytes() {
            write!(f, "{}", SUPERSCRIPT[usize::from(digit - b'0')])?;
        }
        Ok(())
    }
}

/// One row of the paper's Table 3 (case 2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperRow {
    /// The joint as the paper names it.
    pub joint: &'static str,
    /// Its axis (0-based).
    pub axis: usize,
    pub absmc: PaperFigure,
    pub absmc_ndo: PaperFigure,
}

impl PaperRow {
    /// The paper's RMSE for `law` (BC and ABSMC+NDO2 are not in Table 3).
    pub fn of(&self, law: Law) -> Option<PaperFigure> {
        match law {
            Law::Absmc => Some(self.absmc),
            Law::AbsmcNdo => Some(self.absmc_ndo),
            Law::Bc | Law::AbsmcNdo2 => None,
        }
    }
}

const fn figure(mantissa: f64, exponent: i32) -> PaperFigure {
    PaperFigure { mantissa, exponent }
}

/// The paper's Table 3 (case 2): ABSMC and ABSMC+NDO for the first slider,
/// the second slider and the active wheel (m, m, rad).
pub const PAPER_TABLE_3: [PaperRow; 3] = [
    PaperRow {
        joint: "First slider",
        axis: 0,
        absmc: figure(27.1, -5),
        absmc_ndo: figure(3.4, -5),
    },
    PaperRow {
        joint: "Second slider",
        axis: 1,
        absmc: figure(27.1, -5),
        absmc_ndo: figure(3.4, -5),
    },
    PaperRow {
        joint: "Active wheel",
        axis: 4,
        absmc: figure(7.8, -3),
        absmc_ndo: figure(6.1, -4),
    },
];

#[cfg(test)]
mod paper_table_tests {
    use super::*;

    #[test]
    fn paper_figures_read_and_print_as_the_paper_writes_them() {
        assert_eq!(figure(27.1, -5).value(), 27.1e-5);
        assert_eq!(figure(6.1, -4).value(), 6.1e-4);
        assert_eq!(figure(27.1, -5).to_string(), "27.1×10⁻⁵");
        assert_eq!(figure(7.8, -3).to_string(), "7.8×10⁻³");
        assert_eq!(figure(1.5, 12).to_string(), "1.5×10¹²");
        assert_eq!(PAPER_TABLE_3[2].of(Law::AbsmcNdo), Some(figure(6.1, -4)));
        assert_eq!(PAPER_TABLE_3[0].of(Law::Bc), None);
    }
}
