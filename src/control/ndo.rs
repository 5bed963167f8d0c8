//! The nonlinear disturbance observer (paper eqs. 9–13), in the channels
//! where the control law uses the estimates.
//!
//! Both disturbances enter a "momentum" balance `dP/dt = F(x, u) + d`:
//!
//! ```text
//! mechanical: P = M(q) q̇,  F = K i + Cᵀ(q, q̇) q̇ − G(q)   (d = d1, N or N·m)
//! electrical: P = L i,     F = u − R i − Kb q̇             (d = d2, V)
//! ```
//!
//! (the first uses `Ṁ = C + Cᵀ`, so no acceleration is needed). The paper's
//! observer `d̂ = z + p(x)` with `p(x) = p·P` and `l = ∂p/∂x` gives exactly
//! `d̂̇ = p (d − d̂)`: the error decays as `e^{−p t}` for a constant `d`, the
//! behaviour of eq. (10) with `l = diag(p2, p3)`.
//!
//! Discretisation: between two samples `k−1, k` the balance integrates to
//! `P_k − P_{k−1} = ∫F + d·T`; the integral is taken by the trapezoidal rule
//! for the state-dependent part and exactly for the voltage, which the drive
//! holds over the period. That gives a raw disturbance sample, which the
//! observer low-passes with the exact zero-order-hold step of `d̂̇ = p(d − d̂)`:
//! `d̂ ← d̂ + (1 − e^{−pT})(d_raw − d̂)`. The recursion is stable for any `pT`
//! (forward Euler would need `pT < 2`) and reaches 1 % of a step in
//! `ln(100)/p` seconds.

use hcm_model::Vector;

/// One channel of the observer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MomentumObserver<const N: usize> {
    rate: Vector<N>,
    blend: Vector<N>,
    blend_period: f64,
    previous: Option<(Vector<N>, Vector<N>)>,
    estimate: Vector<N>,
}

impl<const N: usize> MomentumObserver<N> {
    /// An observer whose error decays at `rate` (1/s) per joint.
    pub fn new(rate: Vector<N>) -> Self {
        Self {
            rate,
            blend: Vector::zeros(),
            blend_period: f64::NAN,
            previous: None,
            estimate: Vector::zeros(),
        }
    }

    /// Feeds the sample at the end of a period of length `dt`: the momentum
    /// `P`, the state-dependent known force `F(x)` now, and the input that was
    /// held over the period. Returns the updated estimate.
    pub fn update(
        &mut self,
        momentum: &Vector<N>,
        known: &Vector<N>,
        held_input: &Vector<N>,
        dt: f64,
    ) -> Vector<N> {
        if let Some((previous_momentum, previous_known)) = self.previous {
            if dt > 0.0 && dt.is_finite() {
                if dt != self.blend_period {
                    self.blend = self.rate.map(|p| 1.0 - (-p * dt).exp());
                    self.blend_period = dt;
                }
                let raw = (momentum - previous_momentum) / dt
                    - (previous_known + known) * 0.5
                    - held_input;
                self.estimate += self.blend.component_mul(&(raw - self.estimate));
            }
        }
        self.previous = Some((*momentum, *known));
        self.estimate
    }

    /// The current estimate.
    pub fn estimate(&self) -> &Vector<N> {
        &self.estimate
    }

    /// Changes the bandwidth, keeping the estimate.
    pub fn set_rate(&mut self, rate: Vector<N>) {
        self.rate = rate;
        self.blend_period = f64::NAN;
    }

    /// Forgets the history and the estimate.
    pub fn reset(&mut self) {
        self.previous = None;
        self.estimate = Vector::zeros();
    }
}

/// Both channels: `d1` (force channel, gain `p2`) and `d2` (voltage channel,
/// gain `p3`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ndo<const N: usize> {
    /// The mechanical channel.
    pub mechanical: MomentumObserver<N>,
    /// The electrical channel.
    pub electrical: MomentumObserver<N>,
}

/// What the observer needs from one sample, computed by the controller from
/// the nominal model at the measured state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NdoSample<const N: usize> {
    /// `M(q) q̇`.
    pub mechanical_momentum: Vector<N>,
    /// `K i + Cᵀ(q, q̇) q̇ − G(q)`.
    pub mechanical_known: Vector<N>,
    /// `L i`.
    pub electrical_momentum: Vector<N>,
    /// `−R i − Kb q̇`.
    pub electrical_known: Vector<N>,
}

impl<const N: usize> Ndo<N> {
    /// An observer with bandwidths `p2` (mechanical) and `p3` (electrical).
    pub fn new(p2: Vector<N>, p3: Vector<N>) -> Self {
        Self {
            mechanical: MomentumObserver::new(p2),
            electrical: MomentumObserver::new(p3),
        }
    }

    /// Updates both channels with the sample at the end of a period over
    /// which `applied_voltage` was held; returns `(d̂1, d̂2)`.
    pub fn update(
        &mut self,
        sample: &NdoSample<N>,
        applied_voltage: &Vector<N>,
        dt: f64,
    ) -> (Vector<N>, Vector<N>) {
        let d1 = self.mechanical.update(
            &sample.mechanical_momentum,
            &sample.mechanical_known,
            &Vector::zeros(),
            dt,
        );
        let d2 = self.electrical.update(
            &sample.electrical_momentum,
            &sample.electrical_known,
            applied_voltage,
            dt,
        );
        (d1, d2)
    }

    /// Forgets history and estimates.
    pub fn reset(&mut self) {
        self.mechanical.reset();
        self.electrical.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A mass pushed by a known force and a constant unknown one, sampled
    /// exactly: the estimate converges as e^{−pt}.
    #[test]
    fn recovers_constant_disturbance_of_a_point_mass() {
        let (mass, d, p, dt) = (3.0, 2.5, 200.0, 1e-3);
        let mut observer = MomentumObserver::<1>::new(Vector::<1>::repeat(p));
        let force = |t: f64| 4.0 * (3.0 * t).sin();
        // Velocity of the mass from rest: v = (∫force + d t)/m.
        let velocity = |t: f64| (4.0 / 3.0 * (1.0 - (3.0 * t).cos()) + d * t) / mass;
        let mut estimate = 0.0;
        for k in 0..=100 {
            let t = k as f64 * dt;
            let momentum = Vector::<1>::repeat(mass * velocity(t));
            estimate = observer.update(
                &momentum,
                &Vector::<1>::repeat(force(t)),
                &Vector::zeros(),
                dt,
            )[0];
            let expected_error = d * (-p * t).exp();
            if k > 0 {
                assert!(
                    ((d - estimate) - expected_error).abs() < 1e-3 * d,
                    "t={t} estimate={estimate}"
                );
            }
        }
        assert!((estimate - d).abs() < 0.01 * d);
    }
}
