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
