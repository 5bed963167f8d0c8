//! Joint-space controllers for electrically driven mechanisms: the paper's
//! backstepping family (BC, ABSMC, ABSMC+NDO) and ABSMC+NDO2 (its
//! second-order, delay-compensated observer), the nonlinear disturbance
//! observer, the position-based state estimator and chattering metrics.
//!
//! Everything here is generic over the number of joints `N` (nalgebra
//! fixed-size types) and allocation-free per step, so one implementation runs
//! the 6-DOF lifting-turnover mechanism and the 1-DOF travel axes inside the
//! real-time thread. See `docs/control.md` for the law as implemented.

pub mod axes;
pub mod backstepping;
pub mod chattering;
pub mod estimator;
pub mod gains;
pub mod limits;
pub mod ndo;
pub mod ramp;
pub mod settings;
pub mod sliding;

pub use axes::AxisControllers;
pub use backstepping::BacksteppingController;
pub use estimator::{EstimatorConfig, StateEstimator};
pub use gains::{
    AbsmcNdo2Gains, AbsmcNdoGains, Adaptation, AlphaDot, BcGains, ControllerConfig,
    ControllerGains, GainError, Law, Matched, Ndo2Options, NdoGains, NyquistPass, ObserverGain,
    OutputDelay, PerJoint, ResistiveTerm, SlidingGains, Switching, SwitchingGain,
};
pub use limits::GainLimits;
pub use ndo::Ndo;
pub use settings::ControllerSettings;

use hcm_model::Vector;

/// The state the controller is given each cycle, as estimated from the
/// hardware's signals (never the plant's true state).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement<const N: usize> {
    /// Joint positions from the encoders (m or rad).
    pub position: Vector<N>,
    /// Joint velocities estimated from the positions (m/s or rad/s).
    pub velocity: Vector<N>,
    /// Armature currents from the ADC (A).
    pub current: Vector<N>,
}

/// The desired joint trajectory at the current instant and its derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Desired<const N: usize> {
    /// Position `q_d`.
    pub position: Vector<N>,
    /// Velocity `q̇_d`.
    pub velocity: Vector<N>,
    /// Acceleration `q̈_d`.
    pub acceleration: Vector<N>,
    /// Jerk `q⃛_d` (needed for the model-based `α̇2`).
    pub jerk: Vector<N>,
}

impl<const N: usize> Desired<N> {
    /// Holding still at `position`.
    pub fn hold(position: Vector<N>) -> Self {
        Self {
            position,
            velocity: Vector::zeros(),
            acceleration: Vector::zeros(),
            jerk: Vector::zeros(),
        }
    }
}

/// What the controller computed in one cycle besides the voltage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Diagnostics<const N: usize> {
    /// Position tracking error `z1 = q − q_d`.
    pub z1: Vector<N>,
    /// Velocity error `z2 = q̇ − α1`.
    pub z2: Vector<N>,
    /// Current error `z3 = i − α2` (A).
    pub z3: Vector<N>,
    /// Sliding variable `s = k z2 + z3` (zero for BC).
    pub s: Vector<N>,
    /// The current command `α2` (A).
    pub current_command: Vector<N>,
    /// Estimated mechanical disturbance `d̂1` in the force channel (N or N·m).
    pub d1_hat: Vector<N>,
    /// Estimated electrical disturbance `d̂2` in the voltage channel (V).
    pub d2_hat: Vector<N>,
    /// Adapted switching gain `δ̂` per joint (A/s).
    pub delta_hat: Vector<N>,
    /// The voltage the law asked for before clamping (V).
    pub unclamped_voltage: Vector<N>,
    /// Joints whose voltage was clamped this cycle.
    pub clamped: [bool; N],
    /// The inputs (measurement, trajectory, period) or the law's result were
    /// not finite: the controller output 0 V and kept its state unchanged.
    pub rejected: bool,
}

impl<const N: usize> Diagnostics<N> {
    /// All-zero diagnostics for a rejected cycle, keeping `δ̂`.
    pub fn rejected(delta_hat: Vector<N>) -> Self {
        Self {
            z1: Vector::zeros(),
            z2: Vector::zeros(),
            z3: Vector::zeros(),
            s: Vector::zeros(),
            current_command: Vector::zeros(),
            d1_hat: Vector::zeros(),
            d2_hat: Vector::zeros(),
            delta_hat,
            unclamped_voltage: Vector::zeros(),
            clamped: [false; N],
            rejected: true,
        }
    }
}

/// One cycle's result: the voltages to apply and what led to them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output<const N: usize> {
    /// Armature voltages, already clamped to the drive's range (V).
    pub voltage: Vector<N>,
    /// Internal signals for logging and telemetry.
    pub diagnostics: Diagnostics<N>,
}

/// A joint-space voltage controller run once per control period.
///
/// `step` must not allocate, lock or block: it runs in the real-time thread.
pub trait Controller<const N: usize> {
    /// Computes the voltages for the next period from the estimated state and
    /// the desired trajectory; `dt` is the control period (s).
    fn step(&mut self, measured: &Measurement<N>, desired: &Desired<N>, dt: f64) -> Output<N>;

    /// Tells the controller which voltage was really applied over the period
    /// that follows its last `step` (e.g. after a safety override), so the
    /// observer integrates the truth. By default the controller assumes its
    /// own clamped output was applied.
    fn applied_voltage(&mut self, voltage: &Vector<N>);

    /// Forgets all history (observer, adaptation, filters) before a new start.
    fn reset(&mut self);
}
