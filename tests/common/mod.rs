//! Small electrically driven test mechanisms (a pendulum and a planar
//! two-link arm) with an RK4 plant, for closed-loop tests of the controllers
//! that do not depend on the HCM model.
#![allow(dead_code)]

use hcm_gateway::control::Measurement;
use hcm_model::{JointDynamics, Matrix, MotorSet, Vector};

const GRAVITY: f64 = 9.81;

fn motors<const N: usize>(
    torque_gain: f64,
    inductance: f64,
    resistance: f64,
    back_emf: f64,
) -> MotorSet<N> {
    MotorSet {
        torque_gain: Vector::repeat(torque_gain),
        inductance: Vector::repeat(inductance),
        resistance: Vector::repeat(resistance),
        back_emf: Vector::repeat(back_emf),
    }
}

/// A pendulum of inertia `inertia` about its pivot, centre of mass `mgl`.
#[derive(Debug, Clone)]
pub struct Pendulum {
    pub inertia: f64,
    pub mgl: f64,
    pub motors: MotorSet<1>,
}

impl Pendulum {
    /// A pendulum driven through a 20:1 reducer by the paper's wheel motor.
    pub fn wheel_driven(scale: f64) -> Self {
        Self {
            inertia: 2.0 * scale,
            mgl: 3.0 * scale,
            motors: motors(20.0 * 0.959 / scale.sqrt(), 3.506e-3, 0.655, 20.0 * 0.16),
        }
    }
}

impl JointDynamics<1> for Pendulum {
    fn mass_matrix(&self, _q: &Vector<1>) -> Matrix<1> {
        Matrix::<1>::new(self.inertia)
    }
    fn coriolis_matrix(&self, _q: &Vector<1>, _qd: &Vector<1>) -> Matrix<1> {
        Matrix::<1>::zeros()
    }
    fn gravity(&self, q: &Vector<1>) -> Vector<1> {
        Vector::<1>::new(self.mgl * q[0].sin())
    }
    fn motors(&self) -> &MotorSet<1> {
        &self.motors
    }
}

/// A planar arm in a vertical plane: point masses at the link ends.
#[derive(Debug, Clone)]
pub struct TwoLink {
    pub masses: [f64; 2],
    pub lengths: [f64; 2],
    /// Reflected rotor inertia on each joint's diagonal.
    pub rotor: f64,
    pub motors: MotorSet<2>,
}

impl TwoLink {
    /// An arm whose joints are driven like the paper's wheels; `scale`
    /// multiplies the masses (a "true" plant differs from the nominal one).
    pub fn new(scale: f64) -> Self {
        Self {
            masses: [2.0 * scale, 1.0 * scale],
            lengths: [0.5, 0.4],
            rotor: 0.5 * scale,
            motors: motors(20.0 * 0.959, 3.506e-3, 0.655, 20.0 * 0.16),
        }
    }
}

impl JointDynamics<2> for TwoLink {
    fn mass_matrix(&self, q: &Vector<2>) -> Matrix<2> {
        let ([m1, m2], [l1, l2]) = (self.masses, self.lengths);
        let c2 = q[1].cos();
        let m12 = m2 * (l2 * l2 + l1 * l2 * c2);
        Matrix::<2>::new(
            m1 * l1 * l1 + m2 * (l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * c2) + self.rotor,
            m12,
            m12,
            m2 * l2 * l2 + self.rotor,
        )
    }
    fn coriolis_matrix(&self, q: &Vector<2>, qd: &Vector<2>) -> Matrix<2> {
        let h = -self.masses[1] * self.lengths[0] * self.lengths[1] * q[1].sin();
        Matrix::<2>::new(h * qd[1], h * (qd[0] + qd[1]), -h * qd[0], 0.0)
    }
    fn gravity(&self, q: &Vector<2>) -> Vector<2> {
        let ([m1, m2], [l1, l2]) = (self.masses, self.lengths);
        let g2 = m2 * GRAVITY * l2 * (q[0] + q[1]).cos();
        Vector::<2>::new((m1 + m2) * GRAVITY * l1 * q[0].cos() + g2, g2)
    }
    fn motors(&self) -> &MotorSet<2> {
        &self.motors
    }
}

/// The true state of a test plant.
#[derive(Debug, Clone, Copy)]
pub struct State<const N: usize> {
    pub q: Vector<N>,
    pub v: Vector<N>,
    pub i: Vector<N>,
}

/// An RK4 plant of the electrically driven mechanism `D` with disturbances
/// `d1(t)` (force) and `d2(t)` (volts), integrated at 10 kHz.
pub struct TestPlant<D, const N: usize> {
    pub dynamics: D,
    pub state: State<N>,
    pub d1: fn(f64) -> Vector<N>,
    pub d2: fn(f64) -> Vector<N>,
    pub voltage_limit: f64,
}

impl<D: JointDynamics<N>, const N: usize> TestPlant<D, N> {
    /// A plant at rest at `q`, holding against gravity with its currents.
    pub fn at_rest(
        dynamics: D,
        q: Vector<N>,
        d1: fn(f64) -> Vector<N>,
        d2: fn(f64) -> Vector<N>,
    ) -> Self {
        let i = (dynamics.gravity(&q) - d1(0.0)).component_div(&dynamics.motors().torque_gain);
        Self {
            dynamics,
            state: State {
                q,
                v: Vector::zeros(),
                i,
            },
            d1,
            d2,
            voltage_limit: f64::INFINITY,
        }
    }

    fn rates(&self, t: f64, x: &State<N>, u: &Vector<N>) -> State<N> {
        let motors = self.dynamics.motors();
        let force = motors.torque_gain.component_mul(&x.i) + (self.d1)(t)
            - self.dynamics.coriolis_matrix(&x.q, &x.v) * x.v
            - self.dynamics.gravity(&x.q);
        let a = self
            .dynamics
            .mass_matrix(&x.q)
            .cholesky()
            .expect("M is SPD")
            .solve(&force);
        let di = (u + (self.d2)(t)
            - motors.resistance.component_mul(&x.i)
            - motors.back_emf.component_mul(&x.v))
        .component_div(&motors.inductance);
        State {
            q: x.v,
            v: a,
            i: di,
        }
    }

    /// Holds `u` (clamped to the limit) from `t` for `duration`.
    pub fn advance(&mut self, u: &Vector<N>, t: f64, duration: f64) {
        let u = u.map(|x| x.clamp(-self.voltage_limit, self.voltage_limit));
        let steps = ((duration / 1e-4).round() as usize).max(1);
        let h = duration / steps as f64;
        for k in 0..steps {
            let t0 = t + k as f64 * h;
            let x = self.state;
            let add = |a: &State<N>, b: &State<N>, s: f64| State {
                q: a.q + b.q * s,
                v: a.v + b.v * s,
                i: a.i + b.i * s,
            };
            let k1 = self.rates(t0, &x, &u);
            let k2 = self.rates(t0 + h / 2.0, &add(&x, &k1, h / 2.0), &u);
            let k3 = self.rates(t0 + h / 2.0, &add(&x, &k2, h / 2.0), &u);
            let k4 = self.rates(t0 + h, &add(&x, &k3, h), &u);
            self.state = State {
                q: x.q + (k1.q + (k2.q + k3.q) * 2.0 + k4.q) * (h / 6.0),
                v: x.v + (k1.v + (k2.v + k3.v) * 2.0 + k4.v) * (h / 6.0),
                i: x.i + (k1.i + (k2.i + k3.i) * 2.0 + k4.i) * (h / 6.0),
            };
        }
    }

    /// The true state as a measurement (no quantisation, true velocity).
    pub fn exact(&self) -> Measurement<N> {
        Measurement {
            position: self.state.q,
            velocity: self.state.v,
            current: self.state.i,
        }
    }
}
