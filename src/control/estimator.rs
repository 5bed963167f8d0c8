//! The state estimator between the hardware and the controller: joint
//! velocities (and accelerations) from quantised encoder positions, and the
//! currents from the ADC as they are.
//!
//! Velocity is estimated per joint by a third-order tracking filter (an
//! α-β-γ filter: a triple integrator predicted over the period and corrected
//! by the position residual), with all three discrete poles placed at
//! `λ = e^{−ωT}` for a bandwidth `ω`:
//!
//! ```text
//! k1 = 1 − λ³,  k2 = 3 (1 − λ)² (1 + λ) / (2T),  k3 = (1 − λ)³ / T²
//! ```
//!
//! Being third order, it follows a constant acceleration with no lag in
//! position or velocity; the encoder's quantisation noise is passed to the
//! velocity roughly as `q_step·ω`.

use hcm_model::Vector;
use serde::{Deserialize, Serialize};

use super::gains::GainError;
use super::Measurement;

/// Estimator options.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Tracking-filter bandwidth `ω` (rad/s).
    pub bandwidth: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            bandwidth: Self::DEFAULT_BANDWIDTH,
        }
    }
}

impl EstimatorConfig {
    /// The default bandwidth (rad/s). At 1 kHz 300–1000 rad/s hold the
    /// wheels; at 500 Hz without output delay (lockstep) it takes ≥ 550, but
    /// with the one-period output delay of the ASCII cyclic exchange 800
    /// made the fault suite's sliders lose track (docs/control.md, "What
    /// was left at 500 Hz"), so the default stays.
    pub const DEFAULT_BANDWIDTH: f64 = 400.0;

    /// The highest bandwidth allowed at `rate_hz`: `π·rate` (ωT < π, the
    /// sampling rate's Nyquist frequency in rad/s).
    pub fn nyquist_limit(rate_hz: f64) -> f64 {
        std::f64::consts::PI * rate_hz
    }

    /// Checks the bandwidth is positive and finite.
    pub fn validate(&self) -> Result<(), GainError> {
        if self.bandwidth.is_finite() && self.bandwidth > 0.0 {
            Ok(())
        } else {
            Err(GainError::ScalarNotPositive {
                field: "estimator.bandwidth",
                value: self.bandwidth,
            })
        }
    }
}

/// Turns quantised positions and currents into a [`Measurement`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateEstimator<const N: usize> {
    config: EstimatorConfig,
    gains: Option<(f64, [f64; 3])>,
    state: Option<[Vector<N>; 3]>,
}

impl<const N: usize> StateEstimator<N> {
    /// A new estimator; the first sample initialises it at rest.
    pub fn new(config: EstimatorConfig) -> Self {
        Self {
            config,
            gains: None,
            state: None,
        }
    }

    fn gains_for(&mut self, dt: f64) -> [f64; 3] {
        match self.gains {
            Some((period, gains)) if period == dt => gains,
            _ => {
                let lambda = (-self.config.bandwidth * dt).exp();
                let one = 1.0 - lambda;
                let gains = [
                    1.0 - lambda.powi(3),
                    3.0 * one * one * (1.0 + lambda) / (2.0 * dt),
                    one.powi(3) / (dt * dt),
                ];
                self.gains = Some((dt, gains));
                gains
            }
        }
    }

    /// Feeds one sample taken `dt` after the previous one. A sample with a
    /// non-finite position is passed through (so the controller rejects the
    /// cycle) without touching the filter's state.
    pub fn update(&mut self, position: &Vector<N>, current: &Vector<N>, dt: f64) -> Measurement<N> {
        if !position.iter().all(|x| x.is_finite()) {
            return Measurement {
                position: *position,
                velocity: self.state.map_or_else(Vector::zeros, |s| s[1]),
                current: *current,
            };
        }
        let next = match self.state {
            Some([p, v, a]) if dt > 0.0 && dt.is_finite() => {
                let [k1, k2, k3] = self.gains_for(dt);
                let p_pred = p + v * dt + a * (0.5 * dt * dt);
                let v_pred = v + a * dt;
                let residual = position - p_pred;
                [
                    p_pred + residual * k1,
                    v_pred + residual * k2,
                    a + residual * k3,
                ]
            }
            Some(state) => state,
            None => [*position, Vector::zeros(), Vector::zeros()],
        };
        self.state = Some(next);
        Measurement {
            position: *position,
            velocity: next[1],
            current: *current,
        }
    }

    /// The estimated acceleration.
    pub fn acceleration(&self) -> Vector<N> {
        self.state.map(|s| s[2]).unwrap_or_else(Vector::zeros)
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        self.state = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_constant_acceleration_without_lag() {
        let mut est = StateEstimator::<1>::new(EstimatorConfig { bandwidth: 150.0 });
        let dt = 1e-3;
        let mut m = None;
        for k in 0..1000 {
            let t = k as f64 * dt;
            let q = Vector::<1>::repeat(0.3 * t * t + 0.1 * t);
            m = Some(est.update(&q, &Vector::zeros(), dt));
        }
        let t = 999.0 * dt;
        let v = m.unwrap().velocity[0];
        assert!((v - (0.6 * t + 0.1)).abs() < 1e-9, "v = {v}");
        assert!((est.acceleration()[0] - 0.6).abs() < 1e-6);
    }

    #[test]
    fn the_nyquist_limit_is_pi_times_the_rate() {
        assert!((EstimatorConfig::nyquist_limit(1000.0) - 3141.592653589793).abs() < 1e-9);
        assert!(EstimatorConfig::default().bandwidth < EstimatorConfig::nyquist_limit(200.0));
    }

    #[test]
    fn a_non_finite_sample_leaves_the_filter_as_it_was() {
        let mut est = StateEstimator::<1>::new(EstimatorConfig::default());
        for k in 0..100 {
            est.update(
                &Vector::<1>::repeat(0.01 * k as f64),
                &Vector::zeros(),
                1e-3,
            );
        }
        let bad = est.update(&Vector::<1>::repeat(f64::NAN), &Vector::zeros(), 1e-3);
        assert!(bad.position[0].is_nan());
        assert!((bad.velocity[0] - 10.0).abs() < 1e-6);
        let good = est.update(&Vector::<1>::repeat(1.0), &Vector::zeros(), 1e-3);
        assert!(good.velocity[0].is_finite());
    }

    #[test]
    fn quantisation_noise_on_velocity_is_bounded_by_bandwidth() {
        let (step, omega, dt) = (1e-6, 200.0, 1e-3);
        let mut est = StateEstimator::<1>::new(EstimatorConfig { bandwidth: omega });
        let mut worst: f64 = 0.0;
        for k in 0..5000 {
            let t = k as f64 * dt;
            let truth = 0.05 * (2.0 * t).sin();
            let q = Vector::<1>::repeat((truth / step).round() * step);
            let v = est.update(&q, &Vector::zeros(), dt).velocity[0];
            if k > 200 {
                worst = worst.max((v - 0.1 * (2.0 * t).cos()).abs());
            }
        }
        assert!(worst < 2.0 * step * omega, "worst velocity error {worst}");
    }
}
