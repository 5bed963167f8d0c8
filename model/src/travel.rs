//! A travelling-mechanism axis (drives 7 and 8): one rail carriage per side,
//! driven through a reducer and a wheel of radius `r1`, as a 1-DOF
//! electrically driven axis implementing [`JointDynamics<1>`].
//!
//! The joint is the carriage position along the rail (m). The carriage
//! carries its own frame plus the whole of its side of the lifting-turnover
//! mechanism and half the payload; the rotor's inertia reflects as `n²·Jm`.
//! The rail is horizontal: no gravity term, no Coriolis term.

use crate::config::HcmConfig;
use crate::dynamics::{JointDynamics, Matrix, MotorSet, Vector};

/// One travel axis.
#[derive(Debug, Clone, PartialEq)]
pub struct TravelAxis {
    /// Effective mass at the joint, reflected rotor included (kg).
    effective_mass: f64,
    motors: MotorSet<1>,
}

impl TravelAxis {
    /// The travel axis of `side` (0 = left, drive 7; 1 = right, drive 8).
    pub fn from_config(config: &HcmConfig, side: usize) -> Self {
        let m = &config.mechanism;
        let carriages = if side == 0 {
            m.m_l1 + m.m_l2
        } else {
            m.m_l3 + m.m_l4
        };
        let platform = if side == 0 { m.m1 } else { m.m2 };
        let carried =
            config.added.travel_carriage_mass + carriages + platform + m.m_a + m.m_b + m.m_p / 2.0;
        let motor = &config.motors.travel;
        let reflected = motor.n * motor.n * motor.rotor_inertia;
        Self {
            effective_mass: carried + reflected,
            motors: MotorSet {
                torque_gain: Vector::<1>::new(motor.n * motor.kt),
                inductance: Vector::<1>::new(motor.inductance),
                resistance: Vector::<1>::new(motor.resistance),
                back_emf: Vector::<1>::new(motor.n * motor.ke),
            },
        }
    }

    /// The effective mass at the joint (kg).
    pub fn effective_mass(&self) -> f64 {
        self.effective_mass
    }
}

impl JointDynamics<1> for TravelAxis {
    fn mass_matrix(&self, _q: &Vector<1>) -> Matrix<1> {
        Matrix::<1>::new(self.effective_mass)
    }

    fn coriolis_matrix(&self, _q: &Vector<1>, _qd: &Vector<1>) -> Matrix<1> {
        Matrix::<1>::zeros()
    }

    fn gravity(&self, _q: &Vector<1>) -> Vector<1> {
        Vector::<1>::zeros()
    }

    fn motors(&self) -> &MotorSet<1> {
        &self.motors
    }
}
