//! Properties of the 6-DOF Lagrangian model at random states: M symmetric
//! positive definite, Ṁ − 2C skew-symmetric, C and G consistent with the
//! energies they come from; and the travel axes.

mod common;

use common::{random_q, random_qd, SplitMix64};
use hcm_model::{HcmConfig, HcmDynamics, JointDynamics, Matrix, TravelAxis, Vector};

const STATES: usize = 1000;

fn model() -> (HcmConfig, HcmDynamics) {
    let config = HcmConfig::shipped();
    let model = HcmDynamics::from_config(&config);
    (config, model)
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    let (config, model) = model();
    let mut rng = SplitMix64::new(1);
    for _ in 0..STATES {
        let q = random_q(&mut rng, &config);
        let m = model.mass_matrix(&q);
        let asymmetry = (m - m.transpose()).abs().max();
        assert!(
            asymmetry <= 1e-12 * m.abs().max(),
            "M not symmetric at {q}: {asymmetry}"
        );
        let eigen = m.symmetric_eigen();
        let smallest = eigen.eigenvalues.min();
        assert!(
            smallest > 1e-3,
            "M not positive definite at {q}: smallest eigenvalue {smallest}"
        );
        assert!(m.cholesky().is_some());
    }
}

#[test]
fn mdot_minus_two_c_is_skew_symmetric() {
    let (config, model) = model();
    let mut rng = SplitMix64::new(2);
    let eps = 1e-6;
    for _ in 0..STATES {
        let q = random_q(&mut rng, &config);
        let qd = random_qd(&mut rng);
        // Ṁ = dM/dt along q̇, by a central difference (test only).
        let m_dot =
            (model.mass_matrix(&(q + qd * eps)) - model.mass_matrix(&(q - qd * eps))) / (2.0 * eps);
        let n = m_dot - model.coriolis_matrix(&q, &qd) * 2.0;
        let symmetric_part = (n + n.transpose()).abs().max();
        let scale = m_dot.abs().max().max(1e-3);
        assert!(
            symmetric_part <= 1e-6 * scale,
            "Ṁ − 2C not skew at q = {q}, q̇ = {qd}: |N + Nᵀ| = {symmetric_part}, |Ṁ| = {scale}"
        );
    }
}

/// ∂T/∂q by central differences (test only).
fn kinetic_gradient(model: &HcmDynamics, q: &Vector<6>, qd: &Vector<6>) -> Vector<6> {
    let eps = 1e-6;
    Vector::<6>::from_fn(|k, _| {
        let mut e = Vector::<6>::zeros();
        e[k] = eps;
        (model.kinetic_energy(&(q + e), qd) - model.kinetic_energy(&(q - e), qd)) / (2.0 * eps)
    })
}

#[test]
fn coriolis_term_matches_lagrange_equations() {
    // Lagrange: d/dt(∂T/∂q̇) − ∂T/∂q = M q̈ + Ṁ q̇ − ∂T/∂q, so C q̇ = Ṁ q̇ − ∂T/∂q.
    let (config, model) = model();
    let mut rng = SplitMix64::new(3);
    let eps = 1e-6;
    for _ in 0..300 {
        let q = random_q(&mut rng, &config);
        let qd = random_qd(&mut rng);
        let m_dot =
            (model.mass_matrix(&(q + qd * eps)) - model.mass_matrix(&(q - qd * eps))) / (2.0 * eps);
        let expected = m_dot * qd - kinetic_gradient(&model, &q, &qd);
        let actual = model.coriolis_matrix(&q, &qd) * qd;
        let error = (actual - expected).abs().max();
        let scale = expected.abs().max().max(1e-2);
        assert!(
            error <= 1e-5 * scale,
            "C q̇ = {actual} but Lagrange gives {expected}"
        );
    }
}

#[test]
fn gravity_is_the_gradient_of_the_potential() {
    let (config, model) = model();
    let mut rng = SplitMix64::new(4);
    let eps = 1e-7;
    for _ in 0..300 {
        // Spread the sides apart so the tie springs are loaded too.
        let q = random_q(&mut rng, &config);
        let expected = Vector::<6>::from_fn(|k, _| {
            let mut e = Vector::<6>::zeros();
            e[k] = eps;
            (model.potential_energy(&(q + e)) - model.potential_energy(&(q - e))) / (2.0 * eps)
        });
        let actual = model.gravity(&q);
        let error = (actual - expected).abs().max();
        assert!(
            error <= 1e-5 * expected.abs().max().max(1.0),
            "G = {actual} but ∂V/∂q = {expected}"
        );
    }
}

#[test]
fn motors_follow_table_2_in_joint_space() {
    let (_, model) = model();
    let motors = model.motors();
    let n_slider = 200.0 * std::f64::consts::PI;
    assert!((motors.torque_gain[0] - n_slider * 0.562).abs() < 1e-9);
    assert!((motors.torque_gain[4] - 20.0 * 0.959).abs() < 1e-12);
    assert!((motors.back_emf[3] - n_slider * 0.0937).abs() < 1e-9);
    assert!((motors.back_emf[5] - 20.0 * 0.16).abs() < 1e-12);
    assert_eq!(motors.inductance[1], 2.87e-3);
    assert_eq!(motors.resistance[5], 0.655);
}

#[test]
fn travel_axis_is_a_constant_mass_with_reflected_rotor() {
    let config = HcmConfig::shipped();
    let left = TravelAxis::from_config(&config, 0);
    let right = TravelAxis::from_config(&config, 1);
    let m = &config.mechanism;
    let motor = &config.motors.travel;
    let expected_left = config.added.travel_carriage_mass
        + m.m_l1
        + m.m_l2
        + m.m1
        + m.m_a
        + m.m_b
        + m.m_p / 2.0
        + motor.n * motor.n * motor.rotor_inertia;
    assert!((left.effective_mass() - expected_left).abs() < 1e-9);
    assert!(
        right.effective_mass() > left.effective_mass(),
        "m_l4 = 25 kg makes the right side heavier"
    );
    let q = Vector::<1>::new(0.3);
    let qd = Vector::<1>::new(0.1);
    assert_eq!(left.mass_matrix(&q), Matrix::<1>::new(expected_left));
    assert_eq!(left.coriolis_matrix(&q, &qd), Matrix::<1>::zeros());
    assert_eq!(left.gravity(&q), Vector::<1>::zeros());
    assert!((left.motors().torque_gain[0] - motor.n * motor.kt).abs() < 1e-12);
}

/// Kinetic energy of the bodies computed from scratch: positions of every
/// body in the plane of its side, velocities by central differences along
/// q̇ (test only), uniform links as `m/6 (v1² + v1·v2 + v2²)`, and the
/// constant rotational terms (rotors, wheel discs, payload about its axis).
fn bodies_kinetic_energy(config: &HcmConfig, q: &Vector<6>, qd: &Vector<6>) -> f64 {
    let m = &config.mechanism;
    let s0 = config.home_half_spread();
    // Positions (x, z) of: slider a, slider b, apex, per side; payload centre.
    let positions = |q: &Vector<6>| {
        let side = |la: f64, lb: f64| {
            let s = s0 + (lb - la) / 2.0;
            let d = (m.L1 * m.L1 - s * s).sqrt();
            [[la - s0, 0.0], [lb + s0, 0.0], [(la + lb) / 2.0, -d]]
        };
        let left = side(q[0], q[1]);
        let right = side(q[2], q[3]);
        let beta = (q[4] + q[5]) / 2.0;
        let payload = [
            (left[2][0] + right[2][0]) / 2.0 + m.r_l3 * beta.sin(),
            (left[2][1] + right[2][1]) / 2.0 - m.r_l3 * beta.cos(),
        ];
        (left, right, payload)
    };
    let h = 1e-6;
    let (lp, rp, pp) = positions(&(q + qd * h));
    let (lm, rm, pm) = positions(&(q - qd * h));
    let vel = |a: [f64; 2], b: [f64; 2]| [(a[0] - b[0]) / (2.0 * h), (a[1] - b[1]) / (2.0 * h)];
    let dot = |a: [f64; 2], b: [f64; 2]| a[0] * b[0] + a[1] * b[1];
    let mut t = 0.0;
    for (side, (p, n)) in [(lp, lm), (rp, rm)].into_iter().enumerate() {
        let va = vel(p[0], n[0]);
        let vb = vel(p[1], n[1]);
        let vc = vel(p[2], n[2]);
        let carriages = if side == 0 {
            [m.m_l1, m.m_l2]
        } else {
            [m.m_l3, m.m_l4]
        };
        let platform = if side == 0 { m.m1 } else { m.m2 };
        t += 0.5 * carriages[0] * dot(va, va) + 0.5 * carriages[1] * dot(vb, vb);
        t += 0.5 * platform * dot(vc, vc);
        t += m.m_a / 6.0 * (dot(va, va) + dot(va, vc) + dot(vc, vc));
        t += m.m_b / 6.0 * (dot(vb, vb) + dot(vb, vc) + dot(vc, vc));
    }
    let vp = vel(pp, pm);
    t += 0.5 * m.m_p * dot(vp, vp);
    let beta_dot = (qd[4] + qd[5]) / 2.0;
    t += 0.5 * m.m_p * (m.b * m.b + m.c * m.c) / 12.0 * beta_dot * beta_dot;
    let slider = &config.motors.slider;
    let wheel = &config.motors.wheel;
    for k in 0..4 {
        t += 0.5 * slider.n * slider.n * slider.rotor_inertia * qd[k] * qd[k];
    }
    for k in 4..6 {
        let disc = 0.5 * config.added.active_wheel_mass * m.r2 * m.r2;
        t += 0.5 * (wheel.n * wheel.n * wheel.rotor_inertia + disc) * qd[k] * qd[k];
    }
    t
}

#[test]
fn mass_matrix_matches_the_bodies_kinetic_energy() {
    let (config, model) = model();
    let mut rng = SplitMix64::new(5);
    for _ in 0..300 {
        let q = random_q(&mut rng, &config);
        let qd = random_qd(&mut rng);
        let expected = bodies_kinetic_energy(&config, &q, &qd);
        let actual = model.kinetic_energy(&q, &qd);
        assert!(
            (actual - expected).abs() < 1e-7 * expected,
            "½q̇ᵀMq̇ = {actual}, bodies give {expected} at q = {q}"
        );
    }
}

#[test]
fn terms_equal_the_three_separate_evaluations() {
    let (config, model) = model();
    let mut rng = SplitMix64::new(6);
    for _ in 0..100 {
        let q = random_q(&mut rng, &config);
        let qd = random_qd(&mut rng);
        let (m, c, g) = model.terms(&q, &qd);
        assert_eq!(m, model.mass_matrix(&q));
        assert_eq!(c, model.coriolis_matrix(&q, &qd));
        assert_eq!(g, model.gravity(&q));
    }
    // The trait's default for a model that does not override it.
    let axis = TravelAxis::from_config(&config, 0);
    let (m, c, g) = axis.terms(&Vector::<1>::new(0.1), &Vector::<1>::new(0.2));
    assert_eq!(
        (m[(0, 0)], c[(0, 0)], g[0]),
        (axis.effective_mass(), 0.0, 0.0)
    );
}

#[test]
fn mass_and_bias_equal_m_and_c_qdot_plus_g() {
    let (config, model) = model();
    let mut rng = SplitMix64::new(7);
    for _ in 0..200 {
        let q = random_q(&mut rng, &config);
        let qd = random_qd(&mut rng);
        let (m, c, g) = model.terms(&q, &qd);
        let (m2, bias) = model.mass_and_bias(&q, &qd);
        assert_eq!(m, m2);
        let expected = c * qd + g;
        assert!((bias - expected).abs().max() <= 1e-12 * expected.abs().max().max(1.0));
    }
}
