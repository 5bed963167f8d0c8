//! The true plant: energy conservation when unforced and frictionless,
//! holding at rest, the disturbance report, switch-on time, hard stops and
//! amplifier saturation.

use hcm_model::{
    D2Reading, HcmConfig, HcmDynamics, JointDynamics, Plant, PlantOptions, PlantState, Vector, AXES,
};

/// Options for an undisturbed, unclamped, unstopped plant.
fn quiet(deviation: f64) -> PlantOptions {
    PlantOptions {
        deviation,
        disturbance_on_at: f64::INFINITY,
        hard_stops: false,
        saturate_voltage: false,
        ..PlantOptions::from_config(&HcmConfig::shipped())
    }
}

/// The mechanism's total mechanical energy (HCM plus travel axes), J.
fn mechanical_energy(plant: &Plant, config: &HcmConfig) -> f64 {
    let x = plant.state();
    let model = plant.true_hcm();
    let q = x.hcm_q();
    let mut e = model.kinetic_energy(&q, &x.hcm_qd()) + model.potential_energy(&q);
    for side in 0..2 {
        let m = hcm_model::TravelAxis::from_config(config, side).effective_mass();
        e += 0.5 * m * x.qd[6 + side] * x.qd[6 + side];
    }
    e
}

/// Runs the unforced, frictionless plant for 10 s at the configured RK4 step
/// and returns the largest energy drift relative to the energy available
/// for motion (E(0) minus the potential's minimum: all sides aligned at full
/// depth, payload hanging down).
fn energy_drift(config: &HcmConfig, x0: PlantState) -> f64 {
    let mut plant = Plant::new(config, quiet(0.0));
    plant.set_state(x0);
    let model = HcmDynamics::from_config(config);
    let s0 = config.home_half_spread();
    let lowest = Vector::<6>::from_column_slice(&[s0, -s0, s0, -s0, 0.0, 0.0]);
    let available = mechanical_energy(&plant, config) - model.potential_energy(&lowest);
    assert!(
        available > 1.0,
        "the test must start with energy to conserve"
    );
    let e0 = mechanical_energy(&plant, config);
    let period = 1.0 / config.plant.control_rate_hz;
    let mut worst: f64 = 0.0;
    let mut moved: f64 = 0.0;
    for k in 0..10_000 {
        plant.advance(&[0.0; AXES], k as f64 * period, period);
        worst = worst.max((mechanical_energy(&plant, config) - e0).abs());
        moved = moved.max((plant.state().q[0] - x0.q[0]).abs());
        assert!(
            plant.state().i.abs().max() == 0.0,
            "unforced means no current"
        );
    }
    assert!(
        moved > 0.05,
        "the mechanism must really swing (moved {moved} m)"
    );
    eprintln!("energy drift {:e} of {available:.3} J", worst / available);
    worst / available
}

/// A state exciting every mode: sides offset, wheels twisted, all moving.
fn asymmetric_state() -> PlantState {
    PlantState {
        q: Vector::<AXES>::from_column_slice(&[0.02, -0.01, 0.015, -0.012, 0.3, 0.25, 0.0, 0.1]),
        qd: Vector::<AXES>::from_column_slice(&[0.1, -0.05, 0.08, -0.06, 1.0, 0.8, 0.2, -0.1]),
        ..PlantState::default()
    }
}

/// The shipped parameters made unforced (no back-EMF, so u = 0 keeps i ≡ 0).
fn unforced(mut config: HcmConfig) -> HcmConfig {
    config.motors.slider.ke = 0.0;
    config.motors.wheel.ke = 0.0;
    config.motors.travel.ke = 0.0;
    config
}

#[test]
fn energy_is_conserved_with_resolved_tie_modes() {
    // Tie springs 100× softer than shipped (tie modes ≈ 6 and 11 Hz instead
    // of ≈ 59 and 112 Hz): RK4's own damping per step, (ωh)⁶/72 of a mode's
    // energy, is then negligible and the test checks M, C and G, not RK4.
    let mut config = unforced(HcmConfig::shipped());
    config.added.tie_stiffness /= 100.0;
    config.added.tie_torsional_stiffness /= 100.0;
    let drift = energy_drift(&config, asymmetric_state());
    assert!(drift < 1e-6, "relative energy drift {drift:e} over 10 s");
}

#[test]
fn strongly_excited_stiff_ties_lose_only_rk4_numerical_damping() {
    // The shipped stiff ties, strongly excited by the asymmetric start (most
    // of the energy sits in the tie springs), integrated at 10 kHz: this
    // checks M, C and G, not the shipped step. RK4 keeps a fraction
    // 1 − (ωh)⁶/72 of a mode's energy per step: for the 112 Hz torsion mode
    // that is ≈ 1.6e-4 over 10 s at 10 kHz, so a drift of a few 1e-5 is
    // the integrator, not the model. This is why the 1e-6 tests above either
    // soften the ties or start the sides aligned. What the shipped, coarser
    // step does to the tie modes is the next test's.
    let mut config = unforced(HcmConfig::shipped());
    config.plant.plant_rate_hz = 10_000.0;
    let drift = energy_drift(&config, asymmetric_state());
    assert!(drift < 1e-4, "relative energy drift {drift:e} over 10 s");
}

#[test]
fn the_shipped_step_damps_the_torsion_tie_mode_far_below_any_structure() {
    // At the shipped RK4 step the stiffest mode, the ties' torsion at
    // ≈ 112 Hz, has ωh ≈ 0.35 (2 kHz): RK4 removes (ωh)⁶/72 of its energy a
    // step, an equivalent damping ratio ζ = (ωh)⁵/144 ≈ 4e-5. A welded steel
    // frame damps at ζ ≥ 2e-3, so the integrator's share must stay below
    // 1e-4: the mode is then as undamped as the model says it is. (At a
    // 1 kHz step ζ would be 1.2e-3 and this fails.) The wheels start
    // twisted against each other, at rest, with the sides aligned: the
    // twist's spring energy is nearly all in that mode.
    let config = unforced(HcmConfig::shipped());
    let mut plant = Plant::new(&config, quiet(0.0));
    let model = HcmDynamics::from_config(&config);
    let untwisted = [0.02, -0.01, 0.02, -0.01, 0.3, 0.3];
    let mut twisted = untwisted;
    twisted[4] += 1e-3;
    twisted[5] -= 1e-3;
    let q6 = |q: &[f64; 6]| Vector::<6>::from_column_slice(q);
    let tie_energy =
        model.potential_energy(&q6(&twisted)) - model.potential_energy(&q6(&untwisted));
    assert!(
        tie_energy > 1e-3,
        "the twist must load the tie ({tie_energy} J)"
    );
    let mut q = Vector::<AXES>::zeros();
    q.fixed_rows_mut::<6>(0).copy_from(&q6(&twisted));
    plant.set_state(PlantState {
        q,
        ..PlantState::default()
    });
    let e0 = mechanical_energy(&plant, &config);
    // Sampled at the RK4 step: the twist's sign changes give the frequency.
    let step = 1.0 / config.plant.plant_rate_hz;
    let seconds = 1.0;
    let steps = (seconds / step).round() as usize;
    let twist = |p: &Plant| p.state().q[4] - p.state().q[5];
    let mut crossings = 0;
    let mut last = twist(&plant);
    for k in 0..steps {
        plant.advance(&[0.0; AXES], k as f64 * step, step);
        let now = twist(&plant);
        if now.signum() != last.signum() {
            crossings += 1;
        }
        last = now;
    }
    let hz = f64::from(crossings) / 2.0 / seconds;
    assert!(
        (80.0..150.0).contains(&hz),
        "the twist oscillates in the torsion mode ({hz} Hz)"
    );
    let lost = (e0 - mechanical_energy(&plant, &config)).max(0.0);
    let retained = 1.0 - lost / tie_energy;
    let omega = 2.0 * std::f64::consts::PI * hz;
    let zeta = -retained.ln() / (2.0 * omega * seconds);
    eprintln!(
        "torsion mode {hz} Hz: {retained:.4} of its energy kept over {seconds} s, ζ ≈ {zeta:.2e}"
    );
    assert!(zeta < 1e-4, "numerical damping ζ {zeta:e} at {hz} Hz");
}

#[test]
fn energy_is_conserved_with_shipped_ties_when_sides_move_together() {
    // Shipped stiff ties; the sides start aligned, so the tie modes are only
    // excited through the asymmetric masses (m_l4 = 25 kg).
    let config = unforced(HcmConfig::shipped());
    let x = PlantState {
        q: Vector::<AXES>::from_column_slice(&[0.02, -0.01, 0.02, -0.01, 0.3, 0.3, 0.0, 0.0]),
        qd: Vector::<AXES>::from_column_slice(&[0.1, -0.05, 0.1, -0.05, 1.0, 1.0, 0.2, 0.2]),
        ..PlantState::default()
    };
    let drift = energy_drift(&config, x);
    assert!(drift < 1e-6, "relative energy drift {drift:e} over 10 s");
}

#[test]
fn rest_state_holds_the_true_machine_still() {
    let config = HcmConfig::shipped();
    let mut plant = Plant::new(&config, quiet(config.plant.deviation));
    let q = Vector::<AXES>::from_column_slice(&[-0.05, 0.05, -0.05, 0.05, 1.0, 1.0, 0.3, 0.3]);
    let x0 = plant.rest_state(&q);
    plant.set_state(x0);
    // Voltages that keep the holding currents: u = R_true·i.
    let r = plant.true_hcm().motors().resistance;
    let u: [f64; AXES] = std::array::from_fn(|k| if k < 6 { r[k] * x0.i[k] } else { 0.0 });
    for k in 0..1000 {
        plant.advance(&u, k as f64 * 1e-3, 1e-3);
    }
    let drift = (plant.state().q - q).abs().max();
    assert!(drift < 1e-7, "held state drifted by {drift}");
    assert!(
        x0.i.abs().max() > 0.1,
        "holding needs current against gravity"
    );
}

#[test]
fn lumped_disturbances_equal_external_ones_without_deviation() {
    let config = HcmConfig::shipped();
    let mut plant = Plant::new(
        &config,
        PlantOptions {
            deviation: 0.0,
            ..PlantOptions::case2(&config)
        },
    );
    let q = Vector::<AXES>::from_column_slice(&[-0.05, 0.05, -0.05, 0.05, 1.0, 1.0, 0.3, 0.3]);
    let mut x = plant.rest_state(&q);
    x.qd[0] = 0.05;
    x.qd[4] = 0.5;
    x.qd[6] = 0.1;
    plant.set_state(x);
    plant.advance(&[1.0, -1.0, 0.5, -0.5, 2.0, 2.0, 3.0, 3.0], 0.3, 1e-3);
    let d = plant.applied_disturbances();
    assert_eq!(d.t, 0.301);
    let d1_error = (d.d1_lumped - d.d1_external).abs().max();
    let d2_error = (d.d2_lumped - d.d2_external).abs().max();
    assert!(
        d1_error < 1e-6,
        "d1 lumped {} vs external {}",
        d.d1_lumped,
        d.d1_external
    );
    assert!(
        d2_error < 1e-9,
        "d2 lumped {} vs external {}",
        d.d2_lumped,
        d.d2_external
    );
    // The voltage disturbance of eq. (43) at t = 0.301 s.
    let expected = 2.0 * (std::f64::consts::PI * 0.301 + std::f64::consts::FRAC_PI_2).sin();
    assert!((d.d2_external[3] - expected).abs() < 1e-12);
    // Fluid resistance reaches the sliders but not the wheels.
    assert!(d.d1_external[0].abs() > 10.0);
}

/// Read in A/s, eq. (43)'s d2 is the true inductance times the current
/// rate on every motor; in volts (the default) the same on all of them.
#[test]
fn the_a_per_s_reading_of_d2_is_the_inductance_times_the_rate() {
    let config = HcmConfig::shipped();
    let t = 0.301;
    let rate = 2.0 * (std::f64::consts::PI * t + std::f64::consts::FRAC_PI_2).sin();
    let report = |reading: D2Reading| {
        let mut plant = Plant::new(
            &config,
            PlantOptions {
                d2_reading: reading,
                ..PlantOptions::case2(&config)
            },
        );
        let q = Vector::<AXES>::from_column_slice(&[-0.05, 0.05, -0.05, 0.05, 1.0, 1.0, 0.3, 0.3]);
        plant.set_state(plant.rest_state(&q));
        plant.advance(&[0.0; AXES], t - 1e-3, 1e-3);
        let inductance: Vec<f64> = (0..6)
            .map(|k| plant.true_hcm().motors().inductance[k])
            .chain((0..2).map(|side| plant.true_travel(side).motors().inductance[0]))
            .collect();
        (plant.applied_disturbances(), inductance)
    };
    let (volts, _) = report(D2Reading::Volts);
    let (amps, inductance) = report(D2Reading::AmpsPerSecond);
    for (k, l) in inductance.iter().enumerate() {
        assert!((volts.d2_external[k] - rate).abs() < 1e-12, "axis {k}");
        let expected = l * rate;
        assert!(
            (amps.d2_external[k] - expected).abs() < 1e-15,
            "axis {k}: {} vs {expected}",
            amps.d2_external[k]
        );
        assert!(amps.d2_external[k].abs() < 0.01 * rate.abs());
    }
}

#[test]
fn deviation_shows_up_in_the_lumped_disturbance() {
    let config = HcmConfig::shipped();
    let mut plant = Plant::new(&config, quiet(0.1));
    let q = Vector::<AXES>::from_column_slice(&[0.0; AXES]);
    plant.set_state(plant.rest_state(&q));
    plant.advance(&[0.0; AXES], 0.0, 1e-3);
    let d = plant.applied_disturbances();
    assert_eq!(d.d1_external, Vector::<AXES>::zeros());
    // 10 % heavier payload and platforms: about 10 % of the ≈ 93 N holding force.
    assert!(d.d1_lumped[0].abs() > 3.0, "lumped d1 {}", d.d1_lumped);
}

#[test]
fn disturbances_switch_on_at_the_configured_time() {
    let config = HcmConfig::shipped();
    let mut plant = Plant::new(&config, PlantOptions::case1(&config));
    plant.set_state(plant.rest_state(&Vector::<AXES>::zeros()));
    plant.advance(&[0.0; AXES], 11.0, 1e-3);
    assert_eq!(
        plant.applied_disturbances().d2_external,
        Vector::<AXES>::zeros()
    );
    plant.advance(&[0.0; AXES], 12.0, 1e-3);
    assert!(plant.applied_disturbances().d2_external[0].abs() > 1.0);
}

#[test]
fn hard_stop_holds_an_axis_driven_into_it() {
    let config = HcmConfig::shipped();
    let mut plant = Plant::new(
        &config,
        PlantOptions {
            disturbance_on_at: f64::INFINITY,
            ..PlantOptions::from_config(&config)
        },
    );
    let mut start = Vector::<AXES>::zeros();
    start[6] = 0.9;
    plant.set_state(plant.rest_state(&start));
    let mut u = [0.0; AXES];
    u[6] = 10.0; // travel1 towards its upper stop at 1.0 + 0.02 m: stalls at ≈ 15 A, 4.9 kN
    for k in 0..4000 {
        plant.advance(&u, k as f64 * 1e-3, 1e-3);
    }
    let stop = config.limits.upper[6] + config.limits.hard_stop_overtravel[6];
    let q = plant.state().q[6];
    assert!(
        q > stop - 1e-3 && q < stop + 0.01,
        "travel1 at {q}, stop at {stop}"
    );
    assert!(
        plant.state().qd[6].abs() < 1e-3,
        "it rests against the stop"
    );
}

/// How an axis meets its stop: the gap (m or rad), the speed (m/s or
/// rad/s) and the voltage pushing it on.
type Approach = (f64, f64, f64);

/// Deepest penetration of the first of `axes` into its upper hard stop and
/// its speed at the end, the axes starting `gap` short of their stops at
/// `speed` and driven into them at `push` volts (the other motors hold
/// against gravity), integrated at RK4 steps of `step`. The left and right
/// axes of a pair move together: the ties (1e7 N/m, 3e4 N·m/rad) would
/// hold one side against the other.
fn contact(
    config: &HcmConfig,
    axes: &[usize],
    (gap, speed, push): Approach,
    step: f64,
) -> (f64, f64) {
    let mut config = config.clone();
    config.plant.plant_rate_hz = 1.0 / step;
    let mut plant = Plant::new(
        &config,
        PlantOptions {
            disturbance_on_at: f64::INFINITY,
            ..PlantOptions::from_config(&config)
        },
    );
    let stop = |k: usize| config.limits.upper[k] + config.limits.hard_stop_overtravel[k];
    let mut q = Vector::<AXES>::zeros();
    for &k in axes {
        q[k] = stop(k) - gap;
    }
    let mut x = plant.rest_state(&q);
    for &k in axes {
        x.qd[k] = speed;
    }
    plant.set_state(x);
    let r = plant.true_hcm().motors().resistance;
    let mut u: [f64; AXES] = std::array::from_fn(|k| if k < 6 { r[k] * x.i[k] } else { 0.0 });
    for &k in axes {
        u[k] += push;
    }
    let first = axes[0];
    let mut deepest: f64 = 0.0;
    // 0.2 s in 1 ms holds, as the loop applies them.
    for k in 0..200 {
        plant.advance(&u, k as f64 * 1e-3, 1e-3);
        deepest = deepest.max(plant.state().q[first] - stop(first));
    }
    (deepest, plant.state().qd[first])
}

#[test]
fn hard_stop_contact_at_the_shipped_step_matches_a_fine_step() {
    // The stops are stiff springs (1e6 N/m on a slider and a travel axis,
    // 1e4 N·m/rad on a wheel) switched on at contact: a coarse step could
    // misplace the impact. Sliders, wheels and a travel axis each hit their
    // stops at a commissioning speed, driven on into them; the penetration
    // and the speed at the end at the shipped step agree with a 20× finer one.
    let config = HcmConfig::shipped();
    let shipped = 1.0 / config.plant.plant_rate_hz;
    let cases: [(&[usize], Approach); 3] = [
        (&[0, 2], (1e-3, 0.1, 24.0)),
        (&[4, 5], (1e-2, 1.0, 24.0)),
        (&[6], (1e-3, 0.2, 24.0)),
    ];
    for (axes, approach) in cases {
        let speed = approach.1;
        let (deep, after) = contact(&config, axes, approach, shipped);
        let (fine_deep, fine_after) = contact(&config, axes, approach, shipped / 20.0);
        eprintln!(
            "axes {axes:?}: penetration {deep:.4e} (fine {fine_deep:.4e}), speed at the end {after:.4e} (fine {fine_after:.4e})"
        );
        assert!(fine_deep > 0.0, "axes {axes:?} must reach their stops");
        assert!(
            (deep / fine_deep - 1.0).abs() < 0.02,
            "axes {axes:?}: penetration {deep:e} against {fine_deep:e} at the fine step"
        );
        assert!(
            (after - fine_after).abs() < 0.02 * speed,
            "axes {axes:?}: speed at the end {after:e} against {fine_after:e} at the fine step"
        );
    }
}

#[test]
fn amplifier_clamps_the_voltage() {
    let config = HcmConfig::shipped();
    let mut plant = Plant::new(&config, PlantOptions::from_config(&config));
    plant.advance(&[500.0, -500.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.0, 1e-3);
    let u = plant.applied_disturbances().u_applied;
    assert_eq!(u[0], config.drive.voltage_limit);
    assert_eq!(u[1], -config.drive.voltage_limit);
}

#[test]
fn bad_advance_arguments_leave_the_plant_usable() {
    let config = HcmConfig::shipped();
    let mut plant = Plant::new(&config, PlantOptions::from_config(&config));
    plant.set_state(plant.rest_state(&Vector::<AXES>::zeros()));
    let before = *plant.state();
    plant.advance(&[1.0; AXES], 0.0, -1e-3);
    plant.advance(&[1.0; AXES], 0.0, f64::NAN);
    plant.advance(&[1.0; AXES], f64::INFINITY, 1e-3);
    assert_eq!(
        *plant.state(),
        before,
        "non-positive or non-finite times are no-ops"
    );
    plant.advance(&[f64::NAN; AXES], 0.0, 1e-3);
    assert!(plant.state().q.iter().all(|v| v.is_finite()));
    assert_eq!(
        plant.applied_disturbances().u_applied,
        Vector::<AXES>::zeros()
    );
}

#[test]
fn electromechanical_power_balances_with_si_consistent_motors() {
    // With KE = Kt (SI: V·s/rad = N·m/A) the motor converts power without
    // loss: d/dt (mechanical energy + ½ L i²) = u·i − R i². Integrating the
    // right-hand side alongside checks the signs of the torque and back-EMF
    // coupling and the armature equation of every axis.
    let mut config = HcmConfig::shipped();
    for motor in [
        &mut config.motors.slider,
        &mut config.motors.wheel,
        &mut config.motors.travel,
    ] {
        motor.ke = motor.kt;
    }
    let mut plant = Plant::new(&config, quiet(0.0));
    let q0 = Vector::<AXES>::from_column_slice(&[0.02, -0.01, 0.015, -0.012, 0.3, 0.25, 0.0, 0.1]);
    plant.set_state(plant.rest_state(&q0));
    let u = [3.0, -2.0, 2.5, -3.0, 1.0, 1.5, 2.0, -2.0];
    let energy = |plant: &Plant| {
        let x = plant.state();
        let motors = plant.true_hcm().motors();
        let mut e = mechanical_energy(plant, &config);
        for k in 0..AXES {
            let l = if k < 6 {
                motors.inductance[k]
            } else {
                config.motors.travel.inductance
            };
            e += 0.5 * l * x.i[k] * x.i[k];
        }
        e
    };
    let resistance = |k: usize| {
        if k < 6 {
            plant_resistance(&config, k)
        } else {
            config.motors.travel.resistance
        }
    };
    let net_power = |x: &PlantState| -> f64 {
        (0..AXES)
            .map(|k| u[k] * x.i[k] - resistance(k) * x.i[k] * x.i[k])
            .sum()
    };
    let e0 = energy(&plant);
    // Steps of 10 µs (one RK4 step each) so that the test's own trapezoid
    // quadrature of the power, O((h/τ)²) with τ = L/R ≈ 1.75 ms, is far
    // below the bound (at 100 µs steps the error is 1.6e-4 of the energy
    // exchanged, at 10 µs 1.6e-6: it falls as h², so it is the quadrature).
    let step = 1e-5;
    let mut supplied = 0.0;
    let mut throughput = 0.0;
    let mut worst: f64 = 0.0;
    for k in 0..50_000 {
        let p0 = net_power(plant.state());
        plant.advance(&u, k as f64 * step, step);
        let p1 = net_power(plant.state());
        supplied += 0.5 * (p0 + p1) * step;
        throughput += 0.5 * (p0.abs() + p1.abs()) * step;
        worst = worst.max((energy(&plant) - e0 - supplied).abs());
    }
    assert!(
        throughput > 1.0,
        "the test must move energy ({throughput} J)"
    );
    assert!(
        worst < 1e-5 * throughput,
        "energy balance error {worst:e} J of {throughput} J exchanged"
    );
}

fn plant_resistance(config: &HcmConfig, k: usize) -> f64 {
    if k < 4 {
        config.motors.slider.resistance
    } else {
        config.motors.wheel.resistance
    }
}

#[test]
fn case_1_is_the_nominal_machine_until_the_switch_on() {
    let config = HcmConfig::shipped();
    let mut plant = Plant::new(&config, PlantOptions::case1(&config));
    let q = Vector::<AXES>::from_column_slice(&[-0.05, 0.05, -0.05, 0.05, 1.0, 1.0, 0.3, 0.3]);
    plant.set_state(plant.rest_state(&q));
    let u = [1.0, -1.0, 0.5, -0.5, 2.0, 2.0, 3.0, 3.0];
    plant.advance(&u, 11.0, 1e-3);
    let before = plant.applied_disturbances();
    assert!(
        before.d1_lumped.abs().max() < 1e-6,
        "no model error before 12 s: {}",
        before.d1_lumped
    );
    assert!(before.d2_lumped.abs().max() < 1e-9);
    plant.advance(&u, 12.0, 1e-3);
    let after = plant.applied_disturbances();
    assert!(
        (after.d1_lumped - after.d1_external).abs().max() > 1.0,
        "deviation acts after 12 s"
    );
}
