//! The contract between a mechanism model and the controllers that use it.
//!
//! An electrically driven mechanism with `N` joints, in physical joint-space
//! units (m for sliders, rad for wheels):
//!
//! ```text
//! M(q) q̈ + C(q, q̇) q̇ + G(q) = K i + d1          (mechanics)
//! L di/dt + R i + Kb q̇     = u + d2              (armature circuits)
//! ```
//!
//! with `K = diag(n·Kt)` the joint-space torque (or force) gain per ampere and
//! `Kb = diag(n·KE)` the back-EMF per unit of *joint* speed. `M` is the
//! physical, symmetric positive-definite inertia matrix and `C` is chosen so
//! that `Ṁ − 2C` is skew-symmetric.

use nalgebra::{SMatrix, SVector};

/// A joint-space vector of `N` components.
pub type Vector<const N: usize> = SVector<f64, N>;
/// An `N × N` joint-space matrix.
pub type Matrix<const N: usize> = SMatrix<f64, N, N>;

/// Per-joint parameters of the motors that drive the joints, in joint space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorSet<const N: usize> {
    /// `n·Kt`: joint force (N) or torque (N·m) per ampere of armature current.
    pub torque_gain: Vector<N>,
    /// Armature inductance `L` (H).
    pub inductance: Vector<N>,
    /// Armature resistance `R` (Ω).
    pub resistance: Vector<N>,
    /// `n·KE`: back-EMF (V) per unit of joint speed (m/s or rad/s).
    pub back_emf: Vector<N>,
}

/// The rigid-body dynamics of an `N`-joint mechanism and the motors driving it.
///
/// Implementations must not allocate: every method returns fixed-size values.
pub trait JointDynamics<const N: usize> {
    /// The inertia matrix `M(q)` (kg, kg·m or kg·m² per entry's units).
    fn mass_matrix(&self, q: &Vector<N>) -> Matrix<N>;
    /// The Coriolis and centrifugal matrix `C(q, q̇)`, with `Ṁ − 2C` skew.
    fn coriolis_matrix(&self, q: &Vector<N>, qd: &Vector<N>) -> Matrix<N>;
    /// The gravity (and other potential) force vector `G(q) = ∂V/∂q`.
    fn gravity(&self, q: &Vector<N>) -> Vector<N>;
    /// The motors driving the joints.
    fn motors(&self) -> &MotorSet<N>;

    /// `(M(q), C(q, q̇), G(q))` together. Models that share work between the
    /// three (the HCM's kinematics) override this; it is what a controller
    /// or a plant calls once per step.
    fn terms(&self, q: &Vector<N>, qd: &Vector<N>) -> (Matrix<N>, Matrix<N>, Vector<N>) {
        (
            self.mass_matrix(q),
            self.coriolis_matrix(q, qd),
            self.gravity(q),
        )
    }
}
