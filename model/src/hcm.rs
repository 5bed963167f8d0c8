//! The 6-DOF Lagrangian model of the lifting-turnover mechanism,
//! q = (l1, l2, l3, l4, φ1, φ2), implementing [`JointDynamics<6>`].
//!
//! Every moving body is reduced to mass points `p_k(q)` in the vertical plane
//! of its side (x along the rail, z up) plus constant rotational inertias:
//! `M = Σ m_k J_kᵀ J_k + M_const`, `C = Σ m_k J_kᵀ J̇_k` (so `Ṁ − 2C` is
//! skew-symmetric by construction), `G = ∂V/∂q` with gravity and the
//! connecting rod's tie springs. All derivatives are analytic. A uniform link
//! between points `p_1`, `p_2` has exactly the kinetic energy of a point mass
//! `m` at its centre plus a point mass `m/12` on the vector `p_2 − p_1`.
//! docs/model.md derives the terms.

use nalgebra::SMatrix;

use crate::config::HcmConfig;
use crate::dynamics::{JointDynamics, Matrix, MotorSet, Vector};
use crate::kinematics::{LiftGeometry, SideState, SIDE_JOINTS};

/// Jacobian of one planar mass point: rows x and z, one column per joint.
type PointJacobian = SMatrix<f64, 2, 6>;

/// Number of configuration-dependent mass points: five per side, one payload.
const POINTS: usize = 11;

/// A mass point's mass, Jacobian and its time derivative.
#[derive(Debug, Clone, Copy)]
struct MassPoint {
    mass: f64,
    jacobian: PointJacobian,
    jacobian_dot: PointJacobian,
}

/// The lifting-turnover mechanism's rigid-body model and its six motors.
#[derive(Debug, Clone, PartialEq)]
pub struct HcmDynamics {
    geometry: LiftGeometry,
    /// Lifting platform masses `m1`, `m2` (kg).
    platform_mass: [f64; 2],
    /// Link masses `m_a`, `m_b` (kg), the same on both sides.
    link_mass: [f64; 2],
    /// Payload mass `m_p` (kg).
    payload_mass: f64,
    /// Payload centre-of-mass eccentricity `r_l3` (m).
    eccentricity: f64,
    /// Gravitational acceleration (m/s²).
    gravity: f64,
    /// Rod bending stiffness (N/m).
    tie_stiffness: f64,
    /// Rod torsional stiffness (N·m/rad).
    tie_torsional_stiffness: f64,
    /// The configuration-independent part of M: carriages, rotors, wheel
    /// discs and the payload's own rotational inertia.
    constant_mass: Matrix<6>,
    motors: MotorSet<6>,
}

impl HcmDynamics {
    /// The model of a parameter set (nominal, or deviated for the true plant).
    pub fn from_config(config: &HcmConfig) -> Self {
        let m = &config.mechanism;
        let slider = &config.motors.slider;
        let wheel = &config.motors.wheel;
        let mut constant_mass = Matrix::<6>::zeros();
        for (i, carriage) in [m.m_l1, m.m_l2, m.m_l3, m.m_l4].into_iter().enumerate() {
            constant_mass[(i, i)] = carriage + slider.n * slider.n * slider.rotor_inertia;
        }
        let wheel_disc = 0.5 * config.added.active_wheel_mass * m.r2 * m.r2;
        let payload_inertia = m.m_p * (m.b * m.b + m.c * m.c) / 12.0;
        for i in 4..6 {
            constant_mass[(i, i)] = wheel.n * wheel.n * wheel.rotor_inertia + wheel_disc;
        }
        // The payload turns with β = (φ1 + φ2)/2: ½ I β̇² puts I/4 in the block.
        for i in 4..6 {
            for j in 4..6 {
                constant_mass[(i, j)] += payload_inertia / 4.0;
            }
        }
        let motor_vector = |slider_value: f64, wheel_value: f64| {
            Vector::<6>::from_fn(|i, _| if i < 4 { slider_value } else { wheel_value })
        };
        Self {
            geometry: LiftGeometry::from_config(config),
            platform_mass: [m.m1, m.m2],
            link_mass: [m.m_a, m.m_b],
            payload_mass: m.m_p,
            eccentricity: m.r_l3,
            gravity: config.added.gravity,
            tie_stiffness: config.added.tie_stiffness,
            tie_torsional_stiffness: config.added.tie_torsional_stiffness,
            constant_mass,
            motors: MotorSet {
                torque_gain: motor_vector(slider.n * slider.kt, wheel.n * wheel.kt),
                inductance: motor_vector(slider.inductance, wheel.inductance),
                resistance: motor_vector(slider.resistance, wheel.resistance),
                back_emf: motor_vector(slider.n * slider.ke, wheel.n * wheel.ke),
            },
        }
    }

    /// The lift geometry (kinematics, fluid Jacobian).
    pub fn geometry(&self) -> &LiftGeometry {
        &self.geometry
    }

    /// Both sides' kinematic states.
    fn sides(&self, q: &Vector<6>, qd: &Vector<6>) -> [SideState; 2] {
        SIDE_JOINTS.map(|(ia, ib, _)| self.geometry.side_state(q[ia], q[ib], qd[ia], qd[ib]))
    }

    /// The configuration-dependent mass points at (q, q̇).
    fn mass_points(&self, q: &Vector<6>, qd: &Vector<6>) -> [MassPoint; POINTS] {
        let zero = MassPoint {
            mass: 0.0,
            jacobian: PointJacobian::zeros(),
            jacobian_dot: PointJacobian::zeros(),
        };
        let mut points = [zero; POINTS];
        let sides = self.sides(q, qd);
        // Apex z-row Jacobian and its derivative per side: z = −d(s).
        let mut apex_z = [PointJacobian::zeros(); 2];
        for (side, (st, (ia, ib, _))) in sides.iter().zip(SIDE_JOINTS).enumerate() {
            let base = side * 5;
            let mut apex = zero;
            apex.mass = self.platform_mass[side];
            apex.jacobian[(0, ia)] = 0.5;
            apex.jacobian[(0, ib)] = 0.5;
            apex.jacobian[(1, ia)] = st.dd_ds / 2.0;
            apex.jacobian[(1, ib)] = -st.dd_ds / 2.0;
            apex.jacobian_dot[(1, ia)] = st.d2d_ds2 * st.s_dot / 2.0;
            apex.jacobian_dot[(1, ib)] = -st.d2d_ds2 * st.s_dot / 2.0;
            apex_z[side] = apex.jacobian;
            apex_z[side].set_row(0, &nalgebra::RowSVector::<f64, 6>::zeros());
            let mut z_row_dot = PointJacobian::zeros();
            z_row_dot.set_row(1, &apex.jacobian_dot.row(1));
            points[base] = apex;

            // Link centres: x = (x_slider + x_c)/2, z = −d/2.
            for (k, (wa, wb)) in [(0.75, 0.25), (0.25, 0.75)].into_iter().enumerate() {
                let mut centre = zero;
                centre.mass = self.link_mass[k];
                centre.jacobian[(0, ia)] = wa;
                centre.jacobian[(0, ib)] = wb;
                centre.jacobian[(1, ia)] = apex.jacobian[(1, ia)] / 2.0;
                centre.jacobian[(1, ib)] = apex.jacobian[(1, ib)] / 2.0;
                centre.jacobian_dot = z_row_dot / 2.0;
                points[base + 1 + k] = centre;
            }
            // Link spans p_c − p_slider = (±s, −d), carrying m/12.
            for (k, sign) in [1.0, -1.0].into_iter().enumerate() {
                let mut span = zero;
                span.mass = self.link_mass[k] / 12.0;
                span.jacobian[(0, ia)] = -0.5 * sign;
                span.jacobian[(0, ib)] = 0.5 * sign;
                span.jacobian[(1, ia)] = apex.jacobian[(1, ia)];
                span.jacobian[(1, ib)] = apex.jacobian[(1, ib)];
                span.jacobian_dot = z_row_dot;
                points[base + 3 + k] = span;
            }
        }
        // Payload centre of mass: midpoint of the apexes, offset by the
        // eccentricity e at turnover angle β = (φ1 + φ2)/2:
        // X = x̄_c + e sin β, Z = z̄ − e cos β.
        let beta = (q[4] + q[5]) / 2.0;
        let beta_dot = (qd[4] + qd[5]) / 2.0;
        let (sin_b, cos_b) = beta.sin_cos();
        let e = self.eccentricity;
        let mut payload = zero;
        payload.mass = self.payload_mass;
        for i in 0..4 {
            payload.jacobian[(0, i)] = 0.25;
        }
        for side in 0..2 {
            for i in 0..4 {
                payload.jacobian[(1, i)] += apex_z[side][(1, i)] / 2.0;
                payload.jacobian_dot[(1, i)] += points[side * 5].jacobian_dot[(1, i)] / 2.0;
            }
        }
        for i in 4..6 {
            payload.jacobian[(0, i)] = e * cos_b / 2.0;
            payload.jacobian[(1, i)] = e * sin_b / 2.0;
            payload.jacobian_dot[(0, i)] = -e * sin_b * beta_dot / 2.0;
            payload.jacobian_dot[(1, i)] = e * cos_b * beta_dot / 2.0;
        }
        points[10] = payload;
        points
    }

    /// Potential energy `V(q)`: gravity plus the tie springs (J). Zero at the
    /// rail height with the sides aligned.
    pub fn potential_energy(&self, q: &Vector<6>) -> f64 {
        let sides = self.sides(q, &Vector::<6>::zeros());
        let mut v = 0.0;
        let mut depth_sum = 0.0;
        for (side, st) in sides.iter().enumerate() {
            // Apex at z = −d, link centres at z = −d/2.
            let weight = self.platform_mass[side] + (self.link_mass[0] + self.link_mass[1]) / 2.0;
            v -= self.gravity * weight * st.depth;
            depth_sum += st.depth;
        }
        let beta = (q[4] + q[5]) / 2.0;
        let payload_z = -depth_sum / 2.0 - self.eccentricity * beta.cos();
        v += self.gravity * self.payload_mass * payload_z;
        let dx = sides[0].centre - sides[1].centre;
        let dz = sides[0].depth - sides[1].depth;
        let dphi = q[4] - q[5];
        v += 0.5 * self.tie_stiffness * (dx * dx + dz * dz);
        v += 0.5 * self.tie_torsional_stiffness * dphi * dphi;
        v
    }

    /// Kinetic energy `½ q̇ᵀ M(q) q̇` (J).
    pub fn kinetic_energy(&self, q: &Vector<6>, qd: &Vector<6>) -> f64 {
        0.5 * qd.dot(&(self.mass_matrix(q) * qd))
    }

    /// Inverse dynamics: the joint forces `M q̈ + C q̇ + G` (N, N·m).
    pub fn inverse_dynamics(&self, q: &Vector<6>, qd: &Vector<6>, qdd: &Vector<6>) -> Vector<6> {
        self.mass_matrix(q) * qdd + self.coriolis_matrix(q, qd) * qd + self.gravity(q)
    }

    /// Forward dynamics: `q̈ = M⁻¹ (f − C q̇ − G)` for joint forces `f`.
    /// `None` only if M is not positive definite (a defective parameter set).
    pub fn forward_dynamics(
        &self,
        q: &Vector<6>,
        qd: &Vector<6>,
        f: &Vector<6>,
    ) -> Option<Vector<6>> {
        let rhs = f - self.coriolis_matrix(q, qd) * qd - self.gravity(q);
        let cholesky = self.mass_matrix(q).cholesky()?;
        Some(cholesky.solve(&rhs))
    }
}

impl JointDynamics<6> for HcmDynamics {
    fn mass_matrix(&self, q: &Vector<6>) -> Matrix<6> {
        let mut m = self.constant_mass;
        for point in self.mass_points(q, &Vector::<6>::zeros()) {
            m += point.jacobian.transpose() * point.jacobian * point.mass;
        }
        m
    }

    fn coriolis_matrix(&self, q: &Vector<6>, qd: &Vector<6>) -> Matrix<6> {
        let mut c = Matrix::<6>::zeros();
        for point in self.mass_points(q, qd) {
            c += point.jacobian.transpose() * point.jacobian_dot * point.mass;
        }
        c
    }

    fn gravity(&self, q: &Vector<6>) -> Vector<6> {
        let sides = self.sides(q, &Vector::<6>::zeros());
        let mut g = Vector::<6>::zeros();
        let mut depth_grad = [Vector::<6>::zeros(); 2];
        for (side, (st, (ia, ib, _))) in sides.iter().zip(SIDE_JOINTS).enumerate() {
            // ∂d/∂q: d(s) with s = s0 + (l_b − l_a)/2.
            depth_grad[side][ia] = -st.dd_ds / 2.0;
            depth_grad[side][ib] = st.dd_ds / 2.0;
            let weight = self.platform_mass[side] + (self.link_mass[0] + self.link_mass[1]) / 2.0;
            g -= depth_grad[side] * (self.gravity * weight);
        }
        // Payload: Z = −(d_L + d_R)/2 − e cos β.
        let payload_weight = self.gravity * self.payload_mass;
        g -= (depth_grad[0] + depth_grad[1]) * (payload_weight / 2.0);
        let beta = (q[4] + q[5]) / 2.0;
        let torque = payload_weight * self.eccentricity * beta.sin() / 2.0;
        g[4] += torque;
        g[5] += torque;
        // Tie springs.
        let dx = sides[0].centre - sides[1].centre;
        let dz = sides[0].depth - sides[1].depth;
        let kx = self.tie_stiffness * dx / 2.0;
        for (i, sign) in [(0, 1.0), (1, 1.0), (2, -1.0), (3, -1.0)] {
            g[i] += sign * kx;
        }
        g += (depth_grad[0] - depth_grad[1]) * (self.tie_stiffness * dz);
        let torsion = self.tie_torsional_stiffness * (q[4] - q[5]);
        g[4] += torsion;
        g[5] -= torsion;
        g
    }

    fn motors(&self) -> &MotorSet<6> {
        &self.motors
    }
}
