//! The turnover wheels' anti-phase mode (φ1 − φ2, stiffly coupled by the tie
//! rod's torsion, ≈ 80 Hz) under the 6-DOF ABSMC+NDO law, offline and
//! deterministic (docs/faults.md finding 6, docs/control.md "The wheels'
//! anti-phase mode"): the machine holds the dip's start from rest with a
//! small twist between the wheels, at 500 Hz, and at 1 kHz with missed
//! exchanges (the output held for 2–3 periods, then a late sample). The twist
//! must die out and the voltages must stay far from full scale.

use hcm_gateway::control::{AxisControllers, ControllerSettings, EstimatorConfig, StateEstimator};
use hcm_model::{HcmConfig, Plant, PlantOptions, Sensors, Trajectory, Vector, AXES};

const PHI1: usize = 4;
const PHI2: usize = 5;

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
        &ControllerSettings::default(),
        EstimatorConfig::default(),
        rate_hz,
        twist,
        miss_every,
        seconds,
    )
}

fn hold_with_twist_using(
    settings: &ControllerSettings,
    estimator: EstimatorConfig,
    rate_hz: f64,
    twist: f64,
    miss_every: Option<usize>,
    seconds: f64,
) -> Run {
    let mut config = HcmConfig::shipped();
    config.plant.control_rate_hz = rate_hz;
    let period = 1.0 / rate_hz;
    let trajectory = Trajectory::shipped_for(&config);
    let mut plant = Plant::new(&config, PlantOptions::from_config(&config));
    let sensors = Sensors::from_config(&config);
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
    let mut held = [0.0; AXES];
    while k < cycles {
        let t = k as f64 * period;
        let truth = *plant.state();
        worst_in_window = worst_in_window.max((truth.q[PHI1] - truth.q[PHI2]).abs());
        // Held for 2 periods (one exchange missed), then 3 (two missed).
        let missed = miss_every.is_some_and(|n| k >= n && (1..=1 + (k / n) % 2).contains(&(k % n)));
        if !missed {
            let q: [f64; AXES] = truth.q.into();
            let i: [f64; AXES] = truth.i.into();
            let q_measured = sensors.positions_from_counts(&sensors.encoder_counts(&q));
            let i_measured = sensors.currents_from_adc(&sensors.adc_counts(&i));
            let measured = estimator.update(
                &Vector::<AXES>::from(q_measured),
                &Vector::<AXES>::from(i_measured),
                since_sample as f64 * period,
            );
            let (u, _, _) = controllers.step(&measured, &desired, since_sample as f64 * period);
            held = sensors.voltages_from_dac(&sensors.dac_counts(&u));
            controllers.applied(&held);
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

/// At 500 Hz the estimator's default 400 rad/s (ωT = 0.8) lags the 80 Hz
/// torsion mode too much: the twist then settles into a ≈ 1.2 mrad limit
/// cycle at ≈ 40 V (before the fix it grew to a 2–4 mrad one at the 48 V
/// limit, with any bandwidth from 200 to 1200 rad/s). With 800 rad/s it dies
/// out; before the fix it did not (3.4 mrad, 48 V).
#[test]
fn the_wheels_twist_dies_out_at_500_hz_with_an_800_rad_s_estimator() {
    let twist = 2e-3;
    assert_damped(
        &hold_with_twist_using(
            &ControllerSettings::default(),
            EstimatorConfig { bandwidth: 800.0 },
            500.0,
            twist,
            None,
            1.0,
        ),
        twist,
        "500 Hz, estimator 800 rad/s",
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
