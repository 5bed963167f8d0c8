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

use crate::config::HcmConfig;
use crate::dynamics::{JointDynamics, Matrix, MotorSet, Vector};
use crate::kinematics::{LiftGeometry, SideState, SIDE_JOINTS};

/// A row of a planar Jacobian over the six joints.
type Row = nalgebra::RowSVector<f64, 6>;

/// The rows of the configuration-dependent Jacobians (see
/// [`HcmDynamics::mass_and_coriolis`]).
struct JacobianRows {
    /// Each side's apex `∂z/∂q`.
    apex_z: [Row; 2],
    /// Its time derivative.
    apex_z_dot: [Row; 2],
    /// Payload centre's `∂X/∂q`.
    payload_x: Row,
    /// Its time derivative.
    payload_x_dot: Row,
    /// Payload centre's `∂Z/∂q`.
    payload_z: Row,
    /// Its time derivative.
    payload_z_dot: Row,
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
    /// Each side's mass moving with the apex's vertical motion, weighted by
    /// its share of it: `m_i + (m_a + m_b)/3` (kg).
    vertical_mass: [f64; 2],
    /// The configuration-independent part of M: carriages, rotors, wheel
    /// discs, the payload's own rotational inertia and the horizontal motion
    /// of platforms and links.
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
        // Horizontal motion of each side's points is linear in (l_a, l_b):
        // apex ẋ = (l̇a + l̇b)/2, link centres (3l̇a + l̇b)/4 and (l̇a + 3l̇b)/4,
        // link spans ±(l̇b − l̇a)/2 carrying m/12 (see the module comment).
        for (side, (ia, ib, _)) in SIDE_JOINTS.into_iter().enumerate() {
            let platform = [m.m1, m.m2][side];
            let rows: [(f64, [f64; 2]); 5] = [
                (platform, [0.5, 0.5]),
                (m.m_a, [0.75, 0.25]),
                (m.m_b, [0.25, 0.75]),
                (m.m_a / 12.0, [-0.5, 0.5]),
                (m.m_b / 12.0, [0.5, -0.5]),
            ];
            let idx = [ia, ib];
            for (mass, x) in rows {
                for r in 0..2 {
                    for c in 0..2 {
                        constant_mass[(idx[r], idx[c])] += mass * x[r] * x[c];
                    }
                }
            }
        }
        let motor_vector = |slider_value: f64, wheel_value: f64| {
            Vector::<6>::from_fn(|i, _| if i < 4 { slider_value } else { wheel_value })
        };
        Self {
            geometry: LiftGeometry::from_config(config),
            platform_mass: [m.m1, m.m2],
            link_mass: [m.m_a, m.m_b],
            // Vertical: apex −d (weight 1), link centres −d/2 (weight ¼ of the
            // squared rate each), link spans −d carrying m/12.
            vertical_mass: [m.m1, m.m2].map(|platform| platform + (m.m_a + m.m_b) / 3.0),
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

    /// `M(q)` and `C(q, q̇)` in one pass.
    ///
    /// Every mass point's vertical Jacobian row on a side is a multiple of
    /// `∂z_apex/∂q` (apex 1, link centres ½, link spans 1), so the side's
    /// configuration-dependent part is `μ·zᵀz` with `μ = m_i + (m_a + m_b)/3`
    /// and its Coriolis part `μ·zᵀż`; the payload adds `m_p (JᵀJ, JᵀJ̇)`.
    pub fn mass_and_coriolis(&self, q: &Vector<6>, qd: &Vector<6>) -> (Matrix<6>, Matrix<6>) {
        self.mass_and_coriolis_of(&self.sides(q, qd), q, qd)
    }

    /// The configuration-dependent Jacobian rows and their time derivatives.
    fn rows(&self, sides: &[SideState; 2], q: &Vector<6>, qd: &Vector<6>) -> JacobianRows {
        let mut apex_z = [Row::zeros(); 2];
        let mut apex_z_dot = [Row::zeros(); 2];
        for (side, (st, (ia, ib, _))) in sides.iter().zip(SIDE_JOINTS).enumerate() {
            // Apex z = −d(s), s = s0 + (l_b − l_a)/2.
            apex_z[side][ia] = st.dd_ds / 2.0;
            apex_z[side][ib] = -st.dd_ds / 2.0;
            apex_z_dot[side][ia] = st.d2d_ds2 * st.s_dot / 2.0;
            apex_z_dot[side][ib] = -st.d2d_ds2 * st.s_dot / 2.0;
        }
        // Payload centre of mass: the apexes' midpoint offset by the
        // eccentricity e at β = (φ1 + φ2)/2: X = x̄_c + e sin β, Z = z̄ − e cos β.
        let beta = (q[4] + q[5]) / 2.0;
        let beta_dot = (qd[4] + qd[5]) / 2.0;
        let (sin_b, cos_b) = beta.sin_cos();
        let e = self.eccentricity;
        let mut payload_x = Row::from_element(0.25);
        payload_x[4] = e * cos_b / 2.0;
        payload_x[5] = payload_x[4];
        let mut payload_x_dot = Row::zeros();
        payload_x_dot[4] = -e * sin_b * beta_dot / 2.0;
        payload_x_dot[5] = payload_x_dot[4];
        let mut payload_z = (apex_z[0] + apex_z[1]) / 2.0;
        payload_z[4] = e * sin_b / 2.0;
        payload_z[5] = payload_z[4];
        let mut payload_z_dot = (apex_z_dot[0] + apex_z_dot[1]) / 2.0;
        payload_z_dot[4] = e * cos_b * beta_dot / 2.0;
        payload_z_dot[5] = payload_z_dot[4];
        JacobianRows {
            apex_z,
            apex_z_dot,
            payload_x,
            payload_x_dot,
            payload_z,
            payload_z_dot,
        }
    }

    fn mass_and_coriolis_of(
        &self,
        sides: &[SideState; 2],
        q: &Vector<6>,
        qd: &Vector<6>,
    ) -> (Matrix<6>, Matrix<6>) {
        let r = self.rows(sides, q, qd);
        let m = self.mass_of(&r);
        let mut c = Matrix::<6>::zeros();
        for side in 0..2 {
            c += r.apex_z[side].transpose() * r.apex_z_dot[side] * self.vertical_mass[side];
        }
        c += (r.payload_x.transpose() * r.payload_x_dot
            + r.payload_z.transpose() * r.payload_z_dot)
            * self.payload_mass;
        (m, c)
    }

    /// `M` from the rows.
    fn mass_of(&self, r: &JacobianRows) -> Matrix<6> {
        let mut m = self.constant_mass;
        for side in 0..2 {
            m += r.apex_z[side].transpose() * r.apex_z[side] * self.vertical_mass[side];
        }
        m += (r.payload_x.transpose() * r.payload_x + r.payload_z.transpose() * r.payload_z)
            * self.payload_mass;
        m
    }

    /// `M(q)` and the bias force `C(q, q̇) q̇ + G(q)`, with `C q̇` formed as a
    /// vector (`Σ m Jᵀ (J̇ q̇)`) rather than through the matrix: what forward
    /// dynamics needs, at less cost.
    pub fn mass_and_bias(&self, q: &Vector<6>, qd: &Vector<6>) -> (Matrix<6>, Vector<6>) {
        let sides = self.sides(q, qd);
        let r = self.rows(&sides, q, qd);
        let m = self.mass_of(&r);
        let mut bias = self.gravity_of(&sides, q);
        for side in 0..2 {
            let rate = r.apex_z_dot[side].dot(&qd.transpose());
            bias += r.apex_z[side].transpose() * (self.vertical_mass[side] * rate);
        }
        let x_rate = r.payload_x_dot.dot(&qd.transpose());
        let z_rate = r.payload_z_dot.dot(&qd.transpose());
        bias += (r.payload_x.transpose() * x_rate + r.payload_z.transpose() * z_rate)
            * self.payload_mass;
        (m, bias)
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
        let (m, bias) = self.mass_and_bias(q, qd);
        m * qdd + bias
    }

    /// Forward dynamics: `q̈ = M⁻¹ (f − C q̇ − G)` for joint forces `f`.
    /// `None` only if M is not positive definite (a defective parameter set).
    pub fn forward_dynamics(
        &self,
        q: &Vector<6>,
        qd: &Vector<6>,
        f: &Vector<6>,
    ) -> Option<Vector<6>> {
        let (m, bias) = self.mass_and_bias(q, qd);
        let rhs = f - bias;
        let cholesky = m.cholesky()?;
        Some(cholesky.solve(&rhs))
    }
}

impl JointDynamics<6> for HcmDynamics {
    fn mass_matrix(&self, q: &Vector<6>) -> Matrix<6> {
        self.mass_and_coriolis(q, &Vector::<6>::zeros()).0
    }

    fn coriolis_matrix(&self, q: &Vector<6>, qd: &Vector<6>) -> Matrix<6> {
        self.mass_and_coriolis(q, qd).1
    }

    fn gravity(&self, q: &Vector<6>) -> Vector<6> {
        self.gravity_of(&self.sides(q, &Vector::<6>::zeros()), q)
    }

    fn motors(&self) -> &MotorSet<6> {
        &self.motors
    }

    /// `M`, `C` and `G` in one pass, sharing the kinematics.
    fn terms(&self, q: &Vector<6>, qd: &Vector<6>) -> (Matrix<6>, Matrix<6>, Vector<6>) {
        let sides = self.sides(q, qd);
        let (m, c) = self.mass_and_coriolis_of(&sides, q, qd);
        (m, c, self.gravity_of(&sides, q))
    }
}

impl HcmDynamics {
    /// `G = ∂V/∂q` from precomputed side kinematics.
    fn gravity_of(&self, sides: &[SideState; 2], q: &Vector<6>) -> Vector<6> {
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
}
