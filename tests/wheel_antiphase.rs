//! The turnover wheels' anti-phase mode (φ1 − φ2, stiffly coupled by the tie
//! rod's torsion) under the 6-DOF ABSMC+NDO law, deterministic (docs/faults.md
//! finding 6, docs/control.md "The wheels' anti-phase mode"): the machine
//! holds the dip's start with a small twist between the wheels, offline at
//! 500 Hz and 1 kHz (also with missed exchanges: the output held for 2–3
//! periods, then a late sample; and with the ASCII exchange's one-period
//! output delay), and over the wire at 500 Hz (the whole gateway against
//! sim-umac in lockstep). The twist must die out and the voltages must stay
//! far from full scale. At 500 Hz the law's loop gain at the Nyquist
//! frequency on this mode is close to 1: the default 400 rad/s estimator
//! pushes it over (a period-2 limit cycle), 800 rad/s keeps it below;
//! ABSMC+NDO2, its observer passing the momentum balance's Nyquist content
//! on to the law, keeps it below with the default estimator.

#[path = "support/dip_run.rs"]
mod dip_run;

use std::time::Duration;

use hcm_gateway::config::Timing;
use hcm_gateway::control::{AxisControllers, ControllerSettings, EstimatorConfig, StateEstimator};
use hcm_gateway::harness::{take_records, SessionOptions, SimSession};
use hcm_model::{HcmConfig, Plant, PlantOptions, Scaling, Trajectory, Vector, AXES};

const PHI1: usize = 4;
const PHI2: usize = 5;

/// The paper's ABSMC+NDO (the daemon's default is ABSMC+NDO2).
fn absmc_ndo() -> ControllerSettings {
    ControllerSettings {
        kind: hcm_gateway::control::Law::AbsmcNdo,
        ..ControllerSettings::default()
    }
}

/// Largest |φ1 − φ2| (true, rad) in each 50 ms window, and the largest |u|.
struct Run {
    envelope: Vec<f64>,
    peak_voltage: f64,
}

/// Holds the dip's start from rest with a ±`twist` between the wheels at
/// `rate_hz`; every `miss_every` cycles (if any) the output is held for 2 or
/// 3 periods (alternately; one or two exchanges missed): the drive keeps the
/// last voltage and the next sample comes that much later.
fn hold_with_twist(rate_hz: f64, twist: f64, miss_every: Option<usize>, seconds: f64) -> Run {
    hold_with_twist_using(
        &absmc_ndo(),
        EstimatorConfig::default(),
        rate_hz,
        twist,
        miss_every,
        seconds,
        false,
    )
}

fn hold_with_twist_using(
    settings: &ControllerSettings,
    estimator: EstimatorConfig,
    rate_hz: f64,
    twist: f64,
    miss_every: Option<usize>,
    seconds: f64,
    output_delay: bool,
) -> Run {
    let mut config = HcmConfig::shipped();
    config.plant.control_rate_hz = rate_hz;
    let period = 1.0 / rate_hz;
    let trajectory = Trajectory::shipped_for(&config);
    let mut plant = Plant::new(&config, PlantOptions::from_config(&config));
    let scaling = Scaling::from_config(&config);
    let mut controllers = AxisControllers::from_settings(
        settings,
        plant.nominal_hcm().clone(),
        [
            plant.nominal_travel(0).clone(),
            plant.nominal_travel(1).clone(),
        ],
        config.drive.voltage_limit,
    )
    .expect("shipped gains");
    let mut estimator = StateEstimator::<AXES>::new(estimator);

    let mut desired = trajectory.eval(0.0);
    desired.qd = Vector::zeros();
    desired.qdd = Vector::zeros();
    desired.qddd = Vector::zeros();
    let mut start = plant.rest_state(&desired.q);
    start.q[PHI1] += twist / 2.0;
    start.q[PHI2] -= twist / 2.0;
    plant.set_state(start);

    let cycles = (seconds / period).round() as usize;
    let window = (0.05 / period).round() as usize;
    let (mut envelope, mut peak_voltage) = (Vec::new(), 0.0f64);
    let mut worst_in_window = 0.0f64;
    let (mut k, mut since_sample) = (0usize, 1usize);
    let (mut held, mut pending) = ([0.0; AXES], [0.0; AXES]);
    while k < cycles {
        let t = k as f64 * period;
        let truth = *plant.state();
        worst_in_window = worst_in_window.max((truth.q[PHI1] - truth.q[PHI2]).abs());
        // Held for 2 periods (one exchange missed), then 3 (two missed).
        let missed = miss_every.is_some_and(|n| k >= n && (1..=1 + (k / n) % 2).contains(&(k % n)));
        if !missed {
            let measured = hcm_gateway::simulate::sense(
                &scaling,
                &mut estimator,
                &truth,
                since_sample as f64 * period,
            );
            let (u, _, _) = controllers.step(&measured, &desired, since_sample as f64 * period);
            let computed = scaling.motor_volts_of_dac(&scaling.dac_counts_for_motor(&u));
            // The ASCII exchange writes the outputs with the next reading:
            // applied a period later than the controller is told.
            held = if output_delay { pending } else { computed };
            pending = computed;
            controllers.applied(&computed);
            peak_voltage = peak_voltage.max(held[PHI1].abs()).max(held[PHI2].abs());
            since_sample = 1;
        } else {
            since_sample += 1;
        }
        plant.advance(&held, t, period);
        k += 1;
        if k % window == 0 {
            envelope.push(worst_in_window);
            worst_in_window = 0.0;
        }
    }
    Run {
        envelope,
        peak_voltage,
    }
}

/// The twist's envelope decays to a tenth of the initial twist in the last
/// quarter of the run, and the wheels' voltages stay below half the limit.
fn assert_damped(run: &Run, twist: f64, what: &str) {
    let tail = &run.envelope[run.envelope.len() * 3 / 4..];
    let late = tail.iter().cloned().fold(0.0, f64::max);
    eprintln!(
        "{what}: envelope of |φ1 − φ2| per 50 ms (mrad): {:?}, peak |u| {:.1} V",
        run.envelope
            .iter()
            .map(|x| (x * 1e4).round() / 10.0)
            .collect::<Vec<_>>(),
        run.peak_voltage
    );
    assert!(
        late < 0.1 * twist,
        "{what}: the wheels' twist did not die out: {late:.2e} rad late against {twist:.1e} at the start"
    );
    assert!(
        run.peak_voltage < 24.0,
        "{what}: wheel voltage reached {:.1} V",
        run.peak_voltage
    );
}

/// At 500 Hz the default 400 rad/s estimator (ωT = 0.8) lets the twist
/// settle into a ≈ 1.2 mrad period-2 limit cycle at ≈ 41 V (before the
/// spring fix a 2–4 mrad one at the 48 V limit, with any bandwidth from 200
/// to 1200 rad/s). With 800 rad/s it dies out.
#[test]
fn the_wheels_twist_dies_out_at_500_hz_with_an_800_rad_s_estimator() {
    let twist = 2e-3;
    assert_damped(
        &hold_with_twist_using(
            &absmc_ndo(),
            EstimatorConfig { bandwidth: 800.0 },
            500.0,
            twist,
            None,
            1.0,
            false,
        ),
        twist,
        "500 Hz, estimator 800 rad/s",
    );
}

/// The shipped rate with the ASCII exchange's one-period output delay (what
/// `realtime` timing adds to lockstep): still damped. (At 500 Hz the same
/// delay makes the twist grow to tens of mrad at the 48 V limit with 400,
/// 550 or 800 rad/s: docs/control.md.)
#[test]
fn the_wheels_twist_dies_out_at_1_khz_with_the_ascii_output_delay() {
    let twist = 2e-3;
    assert_damped(
        &hold_with_twist_using(
            &absmc_ndo(),
            EstimatorConfig::default(),
            1000.0,
            twist,
            None,
            1.0,
            true,
        ),
        twist,
        "1 kHz, outputs one period late",
    );
}

/// The law's loop gain at the Nyquist frequency on the anti-phase mode,
/// broken at the wheels' voltages: the machine is held at the dip's start
/// (closed loop with a 1000 rad/s estimator), then a small anti-phase voltage
/// alternating every period, `±inj·(−1)^k`, is added to the held voltage and
/// a second controller with the estimator under test is fed the same
/// samples (and told the same applied voltage). Its output's alternating
/// anti-phase part over the injected one: a positive gain ≥ 1 means a
/// period-2 oscillation regenerates itself.
fn nyquist_gain(rate_hz: f64, estimator: EstimatorConfig) -> f64 {
    nyquist_gain_of(rate_hz, estimator, &absmc_ndo(), 0)
}

/// [`nyquist_gain`] for any law (`settings`), with the output reaching the
/// plant `delay` periods after the cycle that computed it (the realtime
/// ASCII exchange: 1); the controllers are told what they commanded, as the
/// daemon tells them.
fn nyquist_gain_of(
    rate_hz: f64,
    estimator: EstimatorConfig,
    settings: &ControllerSettings,
    delay: usize,
) -> f64 {
    let mut config = HcmConfig::shipped();
    config.plant.control_rate_hz = rate_hz;
    let period = 1.0 / rate_hz;
    let mut plant = Plant::new(&config, PlantOptions::from_config(&config));
    let scaling = Scaling::from_config(&config);
    let build = |plant: &Plant| {
        AxisControllers::from_settings(
            settings,
            plant.nominal_hcm().clone(),
            [
                plant.nominal_travel(0).clone(),
                plant.nominal_travel(1).clone(),
            ],
            config.drive.voltage_limit,
        )
        .expect("shipped gains")
    };
    let (mut holding, mut probed) = (build(&plant), build(&plant));
    let mut holding_estimator = StateEstimator::<AXES>::new(EstimatorConfig { bandwidth: 1000.0 });
    let mut probed_estimator = StateEstimator::<AXES>::new(estimator);
    let mut desired = Trajectory::shipped_for(&config).eval(0.0);
    desired.qd = Vector::zeros();
    desired.qdd = Vector::zeros();
    desired.qddd = Vector::zeros();
    plant.set_state(plant.rest_state(&desired.q));

    let (settle, probe, inj) = ((0.5 / period).round() as usize, 40, 0.3);
    let (mut hold, mut correlation) = ([0.0; AXES], 0.0);
    let mut commanded: Vec<[f64; AXES]> = Vec::with_capacity(settle + probe);
    for k in 0..settle + probe {
        let truth = *plant.state();
        let q: [f64; AXES] = truth.q.into();
        let i: [f64; AXES] = truth.i.into();
        let q = Vector::<AXES>::from(scaling.positions(&scaling.encoder_counts(&q)));
        let i = Vector::<AXES>::from(scaling.currents(&scaling.adc_counts(&i)));
        let (u_holding, _, _) =
            holding.step(&holding_estimator.update(&q, &i, period), &desired, period);
        let (u_probed, _, _) =
            probed.step(&probed_estimator.update(&q, &i, period), &desired, period);
        let mut applied = hold;
        if k < settle {
            hold = u_holding;
            applied = hold;
        } else {
            let alternating = if k % 2 == 0 { inj } else { -inj };
            applied[PHI1] += alternating;
            applied[PHI2] -= alternating;
            // The first half of the probe lets the response settle.
            if k >= settle + probe / 2 {
                correlation += alternating * (u_probed[PHI1] - u_probed[PHI2]) / 2.0;
            }
        }
        holding.applied(&applied);
        probed.applied(&applied);
        commanded.push(applied);
        let reaching = commanded[k.saturating_sub(delay)];
        plant.advance(&reaching, k as f64 * period, period);
    }
    correlation / ((probe / 2) as f64 * inj * inj)
}

/// The cause, measured: at 500 Hz the loop gain at the Nyquist frequency is
/// ≈ 1.03 with the default 400 rad/s (the limit cycle) and falls as the
/// bandwidth rises (≈ 0.92 at 800 rad/s); at 1 kHz it is ≈ 0.46 whatever
/// the bandwidth.
#[test]
fn the_nyquist_loop_gain_on_the_wheels_crosses_one_at_500_hz_with_the_default_estimator() {
    let fast_500 = nyquist_gain(500.0, EstimatorConfig { bandwidth: 800.0 });
    let default_500 = nyquist_gain(500.0, EstimatorConfig::default());
    let at_1k = nyquist_gain(1000.0, EstimatorConfig::default());
    eprintln!(
        "Nyquist loop gain on φ1 − φ2: 500 Hz 800 rad/s {fast_500:.3}, 500 Hz default 400 rad/s {default_500:.3}, 1 kHz default {at_1k:.3}"
    );
    assert!(fast_500 < 0.95, "500 Hz, 800 rad/s: gain {fast_500:.3}");
    assert!(
        default_500 > fast_500 + 0.05 && default_500 > 0.99,
        "500 Hz, 400 rad/s: gain {default_500:.3} (800 rad/s {fast_500:.3})"
    );
    assert!(at_1k < 0.6, "1 kHz: gain {at_1k:.3}");
}

/// ABSMC+NDO2 with the default 400 rad/s estimator at 500 Hz, the loop gain
/// at the Nyquist frequency on the anti-phase mode (docs/results.md, "Delay
/// compensation and the 500 Hz Nyquist gain"). The ramp filter is fed the
/// mean of the last two raw samples (docs/control.md, "ABSMC+NDO2"): a zero
/// at z = −1, so the observer no longer passes the estimator's Nyquist
/// content to the output (with one raw sample per update the gain was 1.064
/// in lockstep, above ABSMC+NDO's 1.031, and −1.041 under the realtime
/// delay with the prediction). With the command filter for `α̇2` (the
/// law's default since 2026-12-25) measured 0.361 in lockstep, 0.486 with
/// one period predicted, −0.557 not predicted; ABSMC+NDO 1.031 and
/// −1.269. Asserted: in lockstep and under the realtime ASCII exchange's
/// one period, predicted across by the law (`output_delay_periods = 1`),
/// a magnitude below 1 and below ABSMC+NDO's in the same condition. (Not
/// predicted, the Nyquist gain is below 1 too, but the loop fails at lower
/// frequencies: `tests/absmc_ndo2.rs`, the 500 Hz run.)
#[test]
fn absmc_ndo2_keeps_the_nyquist_loop_gain_below_one_at_500_hz() {
    let ndo2 = |predicted: usize, delay: usize| {
        let mut settings = ControllerSettings {
            kind: hcm_gateway::control::Law::AbsmcNdo2,
            ..ControllerSettings::default()
        };
        settings.absmc_ndo2.output_delay_periods =
            hcm_gateway::control::OutputDelay::Periods(predicted as f64);
        nyquist_gain_of(500.0, EstimatorConfig::default(), &settings, delay)
    };
    let (lockstep, delayed, uncompensated) = (ndo2(0, 0), ndo2(1, 1), ndo2(0, 1));
    let paper =
        |delay: usize| nyquist_gain_of(500.0, EstimatorConfig::default(), &absmc_ndo(), delay);
    let (paper_lockstep, paper_delayed) = (paper(0), paper(1));
    eprintln!(
        "Nyquist loop gain at 500 Hz, 400 rad/s: ABSMC+NDO2 no delay {lockstep:.3}, \
         one period predicted {delayed:.3}, one period not predicted {uncompensated:.3}; \
         ABSMC+NDO no delay {paper_lockstep:.3}, one period {paper_delayed:.3}"
    );
    assert!(
        lockstep.abs() < 1.0 && lockstep.abs() < paper_lockstep.abs(),
        "lockstep: gain {lockstep:.3} (ABSMC+NDO {paper_lockstep:.3})"
    );
    assert!(
        delayed.abs() < 1.0 && delayed.abs() < paper_delayed.abs(),
        "one period predicted: gain {delayed:.3} (ABSMC+NDO {paper_delayed:.3})"
    );
}

/// Largest measured |φ1 − φ2| (rad) and largest wheel |DAC| (V) per 50 ms of
/// the whole gateway at 500 Hz against sim-umac in lockstep (the shipped
/// configuration, `estimator.bandwidth` if given, and sim-umac's shipped
/// servo rate): sim-umac powers on
/// with the wheels twisted by `twist` about the dip's start (a wound-up rod,
/// held by the brakes), then `enable`, 0.8 s of holding the dip's start and
/// 0.2 s of the dip. Also the true twist at the end.
fn over_the_wire_at_500_hz(twist: f64, estimator_bandwidth: Option<f64>) -> (Vec<(f64, f64)>, f64) {
    let mut offset = [0.0; AXES];
    offset[PHI1] = twist / 2.0;
    offset[PHI2] = -twist / 2.0;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let session = SimSession::start(&SessionOptions {
            rate_hz: Some(500),
            timing: Timing::Lockstep,
            record: true,
            duration: Some(0.2),
            lead_in: Some(0.8),
            initial_offset: Some(offset),
            estimator_bandwidth,
            ..SessionOptions::default()
        })
        .expect("sim-umac and the gateway start");
        session.wait_idle(Duration::from_secs(10)).await.unwrap();
        session
            .call("enable", hcm_gateway::operator::Call::Enable)
            .await
            .unwrap();
        dip_run::run_dip(&session, Duration::from_secs(60)).await;
        let records = take_records(&session).await.unwrap();
        let truth = {
            let machine = session.machine().expect("in-process sim-umac");
            let machine = machine.lock().unwrap();
            let q = machine.plant().state().q;
            q[PHI1] - q[PHI2]
        };
        session.shutdown().await;
        let powered: Vec<_> = records.iter().filter(|r| r.trajectory.is_some()).collect();
        let windows = powered
            .chunks(25)
            .map(|w| {
                w.iter().fold((0.0f64, 0.0f64), |(twist, volts), r| {
                    (
                        twist.max((r.position[PHI1] - r.position[PHI2]).abs()),
                        volts.max(r.voltage[PHI1].abs()).max(r.voltage[PHI2].abs()),
                    )
                })
            })
            .collect();
        (windows, truth)
    })
}

/// Over the wire at 500 Hz (lockstep) with `estimator.bandwidth = 800` a
/// 2 mrad twist dies out and the wheels' DACs come back to what holding and
/// the dip need. With the shipped configuration's default (400 rad/s) the
/// same run holds a ≈ 3.7 mrad period-2 limit cycle at ≈ 7.9 V of DAC
/// (≈ 38 V at the motor): the run excites the mode, and the configured
/// bandwidth is the one the daemon's estimator runs.
#[test]
fn over_the_wire_at_500_hz_the_wheels_twist_dies_out_with_an_800_rad_s_estimator() {
    let twist = 2e-3;
    let show = |windows: &[(f64, f64)]| {
        windows
            .iter()
            .map(|(t, v)| format!("{:.2}/{:.1}", t * 1e3, v))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let (shipped, truth) = over_the_wire_at_500_hz(twist, Some(800.0));
    eprintln!("estimator 800 rad/s, |φ1 − φ2| mrad / wheel DAC V per 50 ms: {}; true twist at the end {:.2e} rad", show(&shipped), truth);
    let (old, old_truth) = over_the_wire_at_500_hz(twist, None);
    eprintln!(
        "shipped default (400 rad/s): {}; true twist at the end {:.2e} rad",
        show(&old),
        old_truth
    );

    // From 150 ms on: below a tenth of the initial twist and below 1.5 V.
    let late = |w: &[(f64, f64)]| {
        w[3..]
            .iter()
            .fold((0.0f64, 0.0f64), |a, b| (a.0.max(b.0), a.1.max(b.1)))
    };
    let (late_twist, late_volts) = late(&shipped);
    assert!(
        late_twist < 0.1 * twist && truth.abs() < 0.1 * twist,
        "the twist did not die out: {late_twist:.2e} rad after 150 ms, {truth:.2e} at the end"
    );
    assert!(
        late_volts < 1.5,
        "the wheels' DAC at {late_volts:.2} V after 150 ms"
    );
    let (old_twist, old_volts) = late(&old);
    assert!(
        old_twist > 0.5 * twist && old_volts > 5.0,
        "the default 400 rad/s no longer limit-cycles ({old_twist:.2e} rad, {old_volts:.2} V): update docs/control.md; this run may no longer excite the mode"
    );
}

#[test]
fn the_wheels_twist_dies_out_at_1_khz_with_missed_exchanges() {
    let twist = 2e-3;
    assert_damped(
        &hold_with_twist(1000.0, twist, Some(37), 1.0),
        twist,
        "1 kHz, a 2–3-period hold every 37 ms",
    );
}

#[test]
fn the_wheels_twist_dies_out_at_1_khz() {
    let twist = 2e-3;
    assert_damped(&hold_with_twist(1000.0, twist, None, 1.0), twist, "1 kHz");
}

/// The outcome the Nyquist gain predicts: ABSMC+NDO2 at 500 Hz with the
/// default 400 rad/s estimator, a 2 mrad twist at the dip's start, offline
/// without output delay (lockstep) — the twist dies out where ABSMC+NDO
/// holds a period-2 limit cycle of ≈ 1.2 mrad at ≈ 41 V. (With the ASCII
/// exchange's one-period delay, predicted, the same hold still runs away to
/// ≈ 59 mrad at the 48 V limit, as ABSMC+NDO's does: docs/control.md.)
#[test]
fn absmc_ndo2_holds_the_wheels_at_500_hz_with_the_default_estimator() {
    let settings = ControllerSettings {
        kind: hcm_gateway::control::Law::AbsmcNdo2,
        ..ControllerSettings::default()
    };
    let twist = 2e-3;
    let run = hold_with_twist_using(
        &settings,
        EstimatorConfig::default(),
        500.0,
        twist,
        None,
        1.0,
        false,
    );
    assert_damped(&run, twist, "500 Hz ABSMC+NDO2, estimator 400 rad/s");
}

/// ABSMC+NDO2 told the realtime ASCII exchange's one-period output delay
/// (`output_delay_periods = 1`) and run under it: the law computes each
/// voltage for the state its hold starts at (the nominal model driven by
/// the outputs already on their way, docs/control.md "State prediction
/// across the output delay"), and the twist dies out at 500 Hz with the
/// default estimator and at 1 kHz, also with missed exchanges. (Without
/// the prediction the same holds run away to ≈ 76 mrad at the 48 V limit
/// at 500 Hz and hold a ≈ 4.6 mrad limit cycle at 48 V at 1 kHz.)
#[test]
fn absmc_ndo2_predicting_the_ascii_output_delay_holds_the_wheels() {
    let mut settings = ControllerSettings {
        kind: hcm_gateway::control::Law::AbsmcNdo2,
        ..ControllerSettings::default()
    };
    settings.absmc_ndo2.output_delay_periods = hcm_gateway::control::OutputDelay::Periods(1.0);
    let twist = 2e-3;
    for (rate, miss_every) in [(500.0, None), (1000.0, None), (1000.0, Some(97))] {
        let run = hold_with_twist_using(
            &settings,
            EstimatorConfig::default(),
            rate,
            twist,
            miss_every,
            1.0,
            true,
        );
        assert_damped(
            &run,
            twist,
            &format!("{rate} Hz ABSMC+NDO2, one period late and predicted, misses {miss_every:?}"),
        );
    }
}
