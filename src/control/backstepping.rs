//! The backstepping family of the paper, on the physical model
//! `M q̈ + C q̇ + G = K i + d1`, `L i̇ + R i + Kb q̇ = u + d2`:
//! BC (eq. 46), ABSMC (eq. 47) and ABSMC+NDO (eqs. 14–38, gains eq. 48).
//!
//! The paper writes the law for the row-scaled model `(nKt)⁻¹M`, whose
//! inertia matrix is not symmetric when joints have different motors. Here
//! the physical symmetric `M` is kept and the Lyapunov functions are weighted
//! by `K = diag(n·Kt)` (`V = ½ z1ᵀK z1 + ½ z2ᵀM z2 + ½ sᵀK s + …`); the law
//! that results is the paper's law with the paper's gains, every term in the
//! paper's units (α2 and z3 in A, the `L̂(…)` bracket in A/s):
//!
//! ```text
//! α1 = q̇d − c1 z1,                          z2 = q̇ − α1
//! α2 = K⁻¹(C α1 + G + M α̇1 − d̂1) − c2 z2 − z1,   z3 = i − α2
//! s  = k z2 + z3
//! u  = R i + Kb q̇ − d̂2 + L (α̇2 − k ż2 − z2 − h s − δ̂ sw(s))     (ABSMC[+NDO])
//! u  = R i + Kb q̇       + L (α̇2 − z2 − c3 z3)                     (BC)
//! δ̂̇ = λ |s|  (per joint; frozen while the joint's voltage is clamped)
//! ```
//!
//! `ż2 = q̈ − α̇1` takes `q̈` from the nominal model with `d̂1`; `α̇2` is the
//! derivative of `α2` along that motion (see [`AlphaDot`]).
//!
//! ABSMC+NDO2 is the same sliding law on the ramp-model observer
//! ([`super::ramp`]): `d̂1` is predicted to the start of the hold (the
//! output delay) and `d̂2` to the middle of the hold, the mean of what the
//! held voltage must cancel. `α̇2` keeps `d̂̇1 ≈ 0` (docs/control.md says
//! why).

use hcm_model::{JointDynamics, Matrix, Vector};

use super::gains::{
    check_output_delay, AbsmcNdo2Gains, AbsmcNdoGains, AlphaDot, ControllerConfig, ControllerGains,
    GainError, Matched, Ndo2Options, ObserverGain, ResistiveTerm, SlidingGains, SwitchingGain,
    MAX_OUTPUT_DELAY_PERIODS,
};
use super::ndo::{Ndo, NdoSample};
use super::sliding::{adapt, switch};

use super::{Controller, Desired, Diagnostics, Measurement, Output};

/// Outputs remembered for an output delay of up to
/// [`MAX_OUTPUT_DELAY_PERIODS`] periods.
const APPLIED_HISTORY: usize = MAX_OUTPUT_DELAY_PERIODS as usize + 2;

/// The nominal model evaluated at one state.
struct ModelAt<const N: usize> {
    mass: Matrix<N>,
    coriolis: Matrix<N>,
    gravity: Vector<N>,
}

/// Where `α2` is evaluated: the state and the desired trajectory.
#[derive(Clone, Copy)]
struct CommandPoint<const N: usize> {
    q: Vector<N>,
    v: Vector<N>,
    qd: Vector<N>,
    vd: Vector<N>,
    ad: Vector<N>,
}

/// BC, ABSMC or ABSMC+NDO on a nominal model `D` with `N` joints.
#[derive(Debug, Clone)]
pub struct BacksteppingController<D, const N: usize> {
    model: D,
    config: ControllerConfig<N>,
    torque_gain: Vector<N>,
    inductance: Vector<N>,
    resistance: Vector<N>,
    back_emf: Vector<N>,
    ndo: Option<Ndo<N>>,
    delta: Vector<N>,
    twist: Vector<N>,
    /// The last outputs, newest first (`[0]` the one the last `step`
    /// returned, or what `applied_voltage` said replaced it).
    applied: [Vector<N>; APPLIED_HISTORY],
    filter: Option<(Vector<N>, Vector<N>)>,
    spring_at_desired: [bool; N],
    observer_gain: ObserverGain,
    /// The link's output delay (periods), for `output_delay_periods = "link"`.
    link_output_delay: f64,
}

impl<D: JointDynamics<N>, const N: usize> BacksteppingController<D, N> {
    /// A controller on the nominal `model`; fails if a gain is invalid.
    pub fn new(model: D, config: ControllerConfig<N>) -> Result<Self, GainError> {
        config.validate()?;
        let motors = *model.motors();
        let mut controller = Self {
            model,
            config,
            torque_gain: motors.torque_gain,
            inductance: motors.inductance,
            resistance: motors.resistance,
            back_emf: motors.back_emf,
            ndo: None,
            delta: Vector::zeros(),
            twist: Vector::zeros(),
            applied: [Vector::zeros(); APPLIED_HISTORY],
            filter: None,
            spring_at_desired: [false; N],
            observer_gain: ObserverGain::Fixed,
            link_output_delay: 0.0,
        };
        controller.install_gains();
        controller.reset();
        Ok(controller)
    }

    fn install_gains(&mut self) {
        let (observer, second_order) = match &self.config.gains {
            ControllerGains::AbsmcNdo(AbsmcNdoGains { observer, .. }) => (observer, false),
            ControllerGains::AbsmcNdo2(AbsmcNdo2Gains { observer, .. }) => (observer, true),
            _ => {
                self.ndo = None;
                return;
            }
        };
        let observer_gain = self.ndo2_options().observer_gain;
        let (p2, p3) = (observer.p2.0, observer.p3.0);
        match &mut self.ndo {
            Some(ndo) if ndo.is_second_order() == second_order => {
                ndo.mechanical.set_rate(p2);
                ndo.electrical.set_rate(p3);
                if observer_gain == self.observer_gain {
                    return;
                }
            }
            _ => {
                let motors = *self.model.motors();
                self.ndo = Some(if second_order {
                    let mut ndo = Ndo::second_order(p2, p3, &motors);
                    let pass = self.ndo2_options().nyquist_pass;
                    ndo.mechanical.pass_nyquist(pass.pole, pass.gain);
                    ndo
                } else {
                    Ndo::new(p2, p3, &motors)
                });
            }
        }
        let Some(ndo) = &mut self.ndo else {
            return;
        };
        let adaptation = match observer_gain {
            ObserverGain::Fixed => None,
            ObserverGain::Innovation { min, max, window } => Some((min, max, window)),
        };
        ndo.mechanical.adapt_gain(adaptation);
        ndo.electrical.adapt_gain(adaptation);
        self.observer_gain = observer_gain;
    }

    /// ABSMC+NDO2's options; the paper's structure for the other laws.
    fn ndo2_options(&self) -> Ndo2Options {
        match &self.config.gains {
            ControllerGains::AbsmcNdo2(g) => g.options,
            _ => Ndo2Options::PAPER,
        }
    }

    /// ABSMC+NDO2's output delay in periods (zero for the other laws).
    fn output_delay_periods(&self) -> f64 {
        match &self.config.gains {
            ControllerGains::AbsmcNdo2(g) => g.output_delay_periods.periods(self.link_output_delay),
            _ => 0.0,
        }
    }

    /// Tells the controller the link's output delay (periods: what
    /// `output_delay_periods = "link"` stands for; 0 until told, as
    /// offline). Negative, non-finite or longer than
    /// [`MAX_OUTPUT_DELAY_PERIODS`] is refused.
    pub fn set_link_output_delay(&mut self, periods: f64) -> Result<(), GainError> {
        check_output_delay("link output delay", periods)?;
        self.link_output_delay = periods;
        Ok(())
    }

    /// Replaces the gains (e.g. `gains.set` from the operator socket) and the
    /// rest of the configuration; observer estimates and `δ̂` are kept while
    /// the law keeps them. Invalid gains leave the controller unchanged.
    pub fn set_config(&mut self, config: ControllerConfig<N>) -> Result<(), GainError> {
        config.validate()?;
        self.config = config;
        self.install_gains();
        Ok(())
    }

    /// Joints whose rows of `G` in `α2` are evaluated with these joints at
    /// their desired positions (the others measured) instead of at the
    /// measured state: for joints held together by a stiff conservative
    /// coupling (the turnover wheels' tie-rod torsion) whose potential is
    /// least at the desired configuration. Cancelling that spring from
    /// measured positions feeds the coupling's mode back through the
    /// period's delay and destabilises it (docs/control.md, "The wheels'
    /// anti-phase mode"); the observer keeps the measured `G`, so the spring
    /// is not learnt back into `d̂1`.
    pub fn with_spring_at_desired(mut self, joints: [bool; N]) -> Self {
        self.spring_at_desired = joints;
        self
    }

    /// The configuration in force.
    pub fn config(&self) -> &ControllerConfig<N> {
        &self.config
    }

    /// The nominal model.
    pub fn model(&self) -> &D {
        &self.model
    }

    fn sliding(&self) -> Option<&SlidingGains<N>> {
        match &self.config.gains {
            ControllerGains::Bc(_) => None,
            ControllerGains::Absmc(g) => Some(g),
            ControllerGains::AbsmcNdo(g) => Some(&g.sliding),
            ControllerGains::AbsmcNdo2(g) => Some(&g.sliding),
        }
    }

    fn position_gains(&self) -> (&Vector<N>, &Vector<N>) {
        match &self.config.gains {
            ControllerGains::Bc(g) => (&g.c1.0, &g.c2.0),
            ControllerGains::Absmc(g)
            | ControllerGains::AbsmcNdo(AbsmcNdoGains { sliding: g, .. })
            | ControllerGains::AbsmcNdo2(AbsmcNdo2Gains { sliding: g, .. }) => (&g.c1.0, &g.c2.0),
        }
    }

    fn evaluate(&self, q: &Vector<N>, v: &Vector<N>) -> ModelAt<N> {
        let (mass, coriolis, gravity) = self.model.terms(q, v);
        ModelAt {
            mass,
            coriolis,
            gravity,
        }
    }

    /// `α2` at `point` with the model evaluated there; `d1_force` is `d̂1`.
    fn command(&self, at: &ModelAt<N>, point: &CommandPoint<N>, d1_force: &Vector<N>) -> Vector<N> {
        let (c1, c2) = self.position_gains();
        let z1 = point.q - point.qd;
        let alpha1 = point.vd - c1.component_mul(&z1);
        let alpha1_dot = point.ad - c1.component_mul(&(point.v - point.vd));
        let mut gravity = at.gravity;
        if self.spring_at_desired.iter().any(|&j| j) {
            let mut mixed = point.q;
            for (j, &at_desired) in self.spring_at_desired.iter().enumerate() {
                if at_desired {
                    mixed[j] = point.qd[j];
                }
            }
            let g = self.model.gravity(&mixed);
            for (j, &at_desired) in self.spring_at_desired.iter().enumerate() {
                if at_desired {
                    gravity[j] = g[j];
                }
            }
        }
        let force = at.coriolis * alpha1 + gravity + at.mass * alpha1_dot - d1_force;
        force.component_div(&self.torque_gain) - c2.component_mul(&(point.v - alpha1)) - z1
    }

    /// `α2` with the model evaluated at `point`.
    fn command_at(&self, point: &CommandPoint<N>, d1_force: &Vector<N>) -> Vector<N> {
        let at = self.evaluate(&point.q, &point.v);
        self.command(&at, point, d1_force)
    }

    /// The command-filter state after one period driven by `alpha2`.
    fn filtered(
        &mut self,
        alpha2: &Vector<N>,
        bandwidth: f64,
        damping: f64,
        dt: f64,
    ) -> (Vector<N>, Vector<N>) {
        let (mut x, mut xd) = self.filter.unwrap_or((*alpha2, Vector::zeros()));
        // Semi-implicit Euler in sub-steps short enough (ω·h ≤ 0.05) to keep
        // the filter's poles where the continuous design puts them.
        let substeps = ((bandwidth * dt / 0.05).ceil() as usize).max(1);
        let h = dt / substeps as f64;
        for _ in 0..substeps {
            xd += ((alpha2 - x) * (bandwidth * bandwidth) - xd * (2.0 * damping * bandwidth)) * h;
            x += xd * h;
        }
        self.filter = Some((x, xd));
        (x, xd)
    }
}

impl<D: JointDynamics<N>, const N: usize> Controller<N> for BacksteppingController<D, N> {
    fn step(&mut self, measured: &Measurement<N>, desired: &Desired<N>, dt: f64) -> Output<N> {
        self.step_after(measured, desired, dt, dt)
    }

    fn applied_voltage(&mut self, voltage: &Vector<N>) {
        self.applied[0] = *voltage;
    }

    fn reset(&mut self) {
        if let Some(ndo) = &mut self.ndo {
            ndo.reset();
        }
        self.delta = Vector::repeat(self.sliding().map_or(0.0, |g| g.delta_initial));
        self.twist = Vector::zeros();
        self.applied = [Vector::zeros(); APPLIED_HISTORY];
        self.filter = None;
    }
}

impl<D: JointDynamics<N>, const N: usize> BacksteppingController<D, N> {
    /// [`Controller::step`] for a sample taken `elapsed` after the previous
    /// one (more than the period after the loop skipped periods) whose
    /// output will be held for the next `period`: the observer, the
    /// adaptive law and the command filter integrate over the time that
    /// really passed, with the last output held all along (the drive held
    /// it); the hold compensation looks one period ahead.
    pub fn step_after(
        &mut self,
        measured: &Measurement<N>,
        desired: &Desired<N>,
        elapsed: f64,
        period: f64,
    ) -> Output<N> {
        let finite = |v: &Vector<N>| v.iter().all(|x| x.is_finite());
        let inputs_finite = [
            &measured.position,
            &measured.velocity,
            &measured.current,
            &desired.position,
            &desired.velocity,
            &desired.acceleration,
            &desired.jerk,
        ]
        .into_iter()
        .all(finite);
        let valid = |t: f64| t.is_finite() && t > 0.0;
        if !(inputs_finite && valid(elapsed) && valid(period)) {
            return self.reject();
        }
        // Work on a copy of the state so a non-finite result leaves it intact.
        let saved = (self.ndo, self.delta, self.twist, self.filter);
        let output = self.compute(measured, desired, elapsed, period);
        if finite(&output.voltage) && finite(&output.diagnostics.delta_hat) && finite(&self.twist) {
            self.push_applied(output.voltage);
            output
        } else {
            (self.ndo, self.delta, self.twist, self.filter) = saved;
            self.reject()
        }
    }

    fn push_applied(&mut self, voltage: Vector<N>) {
        self.applied.copy_within(0..APPLIED_HISTORY - 1, 1);
        self.applied[0] = voltage;
    }

    /// The mean voltage the drive held over the interval that ended with
    /// this sample: with the output delayed by `D = (m + f)·T`, the output
    /// of `m + 1` cycles ago for the interval's first `f·T` and that of `m`
    /// cycles ago for the rest (the last output itself without a delay).
    fn held_over_last_interval(&self) -> Vector<N> {
        let delay = self.output_delay_periods();
        let whole = (delay.floor() as usize).min(APPLIED_HISTORY - 2);
        let fraction = delay - whole as f64;
        if fraction == 0.0 {
            self.applied[whole]
        } else {
            self.applied[whole] * (1.0 - fraction) + self.applied[whole + 1] * fraction
        }
    }

    /// How this law obtains `α̇2`: ABSMC+NDO2 its own option, the paper's
    /// laws the shared one.
    fn alpha_dot(&self) -> AlphaDot {
        match &self.config.gains {
            ControllerGains::AbsmcNdo2(g) => g.options.alpha_dot,
            _ => self.config.alpha_dot,
        }
    }

    /// Whether the law predicts the state across the output delay
    /// (ABSMC+NDO2 only).
    fn ndo2_predicts_state(&self) -> bool {
        matches!(self.config.gains, ControllerGains::AbsmcNdo2(_))
    }

    /// The state `delay` after the sample, from the nominal model with the
    /// disturbance estimates, driven by the outputs already on their way:
    /// the output of `k + 1` cycles ago is held until `delay − k·T` from
    /// now. Per hold the current follows its first-order response at the
    /// sampled speed, and the speed and position the mean torque of it (the
    /// model evaluated once, at the sample).
    fn predicted_state(
        &self,
        at: &ModelAt<N>,
        measured: &Measurement<N>,
        d1_force: &Vector<N>,
        d2_volts: &Vector<N>,
        delay: f64,
        period: f64,
    ) -> (Vector<N>, Vector<N>, Vector<N>) {
        let (mut q, mut v, mut i) = (measured.position, measured.velocity, measured.current);
        let Some(mass) = at.mass.cholesky() else {
            return (q, v, i);
        };
        let holds = ((delay / period).ceil() as usize).min(APPLIED_HISTORY - 1);
        for k in (0..holds).rev() {
            let h = (delay - k as f64 * period).min(period);
            if h <= 0.0 {
                continue;
            }
            let u = self.applied[k];
            let mut mean_current = Vector::zeros();
            for j in 0..N {
                let (r, l) = (self.resistance[j], self.inductance[j]);
                let settled = (u[j] - self.back_emf[j] * v[j] + d2_volts[j]) / r;
                let decay = (-h * r / l).exp();
                let start = i[j] - settled;
                mean_current[j] = settled + start * (1.0 - decay) * l / (r * h);
                i[j] = settled + start * decay;
            }
            let force = self.torque_gain.component_mul(&mean_current) + d1_force
                - at.coriolis * v
                - at.gravity;
            let a = mass.solve(&force);
            q += v * h + a * (0.5 * h * h);
            v += a * h;
        }
        (q, v, i)
    }

    /// A cycle whose inputs or result were not finite: 0 V, nothing updated.
    fn reject(&mut self) -> Output<N> {
        self.push_applied(Vector::zeros());
        if let Some(ndo) = &mut self.ndo {
            ndo.forget_sample();
        }
        Output {
            voltage: Vector::zeros(),
            diagnostics: Diagnostics::rejected(self.delta),
        }
    }

    /// The law for one cycle with finite inputs; updates the observer, δ̂ and
    /// the command filter.
    fn compute(
        &mut self,
        measured: &Measurement<N>,
        desired: &Desired<N>,
        elapsed: f64,
        period: f64,
    ) -> Output<N> {
        let (q, v, i) = (measured.position, measured.velocity, measured.current);
        let sampled = self.evaluate(&q, &v);

        let delay = self.output_delay_periods() * period;
        let held = self.held_over_last_interval();
        let (d1_force, d2_volts) = match &mut self.ndo {
            Some(ndo) => {
                let sample = NdoSample {
                    momentum: sampled.mass * v,
                    smooth_force: sampled.coriolis.transpose() * v - sampled.gravity,
                    velocity: v,
                    current: i,
                };
                let (d1, d2) = ndo.update(&sample, &held, elapsed);
                if ndo.is_second_order() {
                    // The hold starts `delay` after the sample: d1 enters α2
                    // as of its start, the voltage cancels d2's mean over it.
                    (
                        ndo.mechanical.predicted(delay),
                        ndo.electrical.predicted(delay + 0.5 * period),
                    )
                } else {
                    (d1, d2)
                }
            }
            None => (Vector::zeros(), Vector::zeros()),
        };
        // Under an output delay ABSMC+NDO2 computes the voltage for the
        // state and the reference its hold will start at.
        let (q, v, i, desired, at) = if delay > 0.0 && self.ndo2_predicts_state() {
            let ahead =
                self.predicted_state(&sampled, measured, &d1_force, &d2_volts, delay, period);
            let at = self.evaluate(&ahead.0, &ahead.1);
            (ahead.0, ahead.1, ahead.2, desired_ahead(desired, delay), at)
        } else {
            (q, v, i, *desired, sampled)
        };
        let desired = &desired;

        let (c1, c2) = self.position_gains();
        let z1 = q - desired.position;
        let alpha1 = desired.velocity - c1.component_mul(&z1);
        let alpha1_dot = desired.acceleration - c1.component_mul(&(v - desired.velocity));
        let z2 = v - alpha1;
        let _ = c2;

        // q̈ from the nominal model with d̂1 (zero without the observer).
        let force = self.torque_gain.component_mul(&i) + d1_force - at.coriolis * v - at.gravity;
        let acceleration = at
            .mass
            .cholesky()
            .map(|m| m.solve(&force))
            .unwrap_or_else(Vector::zeros);

        let centre = CommandPoint {
            q,
            v,
            qd: desired.position,
            vd: desired.velocity,
            ad: desired.acceleration,
        };
        let (alpha2, alpha2_dot) = match self.alpha_dot() {
            AlphaDot::Model { step } => {
                let alpha2 = self.command(&at, &centre, &d1_force);
                let ahead = CommandPoint {
                    q: q + v * step,
                    v: v + acceleration * step,
                    qd: desired.position + desired.velocity * step,
                    vd: desired.velocity + desired.acceleration * step,
                    ad: desired.acceleration + desired.jerk * step,
                };
                (alpha2, (self.command_at(&ahead, &d1_force) - alpha2) / step)
            }
            AlphaDot::CommandFilter { bandwidth, damping } => {
                // α2 is linear in d̂1 (−K⁻¹d̂1): the filter runs on the rest
                // and d̂1 enters as it is, its rate taken as zero as the
                // model's difference takes it. Filtering d̂1 too would
                // differentiate the observer's estimate into the voltage.
                let raw = self.command(&at, &centre, &Vector::zeros());
                let (x, xd) = self.filtered(&raw, bandwidth, damping, elapsed);
                (x - d1_force.component_div(&self.torque_gain), xd)
            }
        };
        let z3 = i - alpha2;
        let z2_dot = acceleration - alpha1_dot;

        let damped = self.config.resistive_term == ResistiveTerm::Damped;
        let resistance = self.resistance;
        let resistive = |error: &Vector<N>| {
            let current = if damped { i - error } else { i };
            resistance.component_mul(&current)
        };
        let base = self.back_emf.component_mul(&v) - d2_volts;
        let options = self.ndo2_options();
        let (unclamped, s, sliding) = match &self.config.gains {
            ControllerGains::Bc(g) => {
                let rate = alpha2_dot - z2 - g.c3.0.component_mul(&z3);
                let u = base + resistive(&z3) + self.inductance.component_mul(&rate);
                (u, Vector::zeros(), None)
            }
            ControllerGains::Absmc(g)
            | ControllerGains::AbsmcNdo(AbsmcNdoGains { sliding: g, .. })
            | ControllerGains::AbsmcNdo2(AbsmcNdo2Gains { sliding: g, .. }) => {
                let s = g.k.0.component_mul(&z2) + z3;
                let matched = match options.matched {
                    Matched::Adaptive => {
                        self.delta.component_mul(&s.map(|x| switch(g.switching, x)))
                    }
                    Matched::SuperTwisting { k1, .. } => {
                        s.map(|x| k1 * x.abs().sqrt() * switch(g.switching, x)) + self.twist
                    }
                };
                let rate = alpha2_dot
                    - g.k.0.component_mul(&z2_dot)
                    - z2
                    - g.h.0.component_mul(&s)
                    - matched;
                let u = base + resistive(&s) + self.inductance.component_mul(&rate);
                (u, s, Some(*g))
            }
        };

        // The drive holds u over the period while the speed and the current
        // keep changing: add the half-period rise of the back EMF and of the
        // resistive drop, so the period's mean voltage balance is the one the
        // continuous-time law asks for.
        let unclamped = if self.config.hold_compensation {
            let current_rate =
                (unclamped - self.resistance.component_mul(&i) - self.back_emf.component_mul(&v)
                    + d2_volts)
                    .component_div(&self.inductance);
            unclamped
                + (self.resistance.component_mul(&current_rate)
                    + self.back_emf.component_mul(&acceleration))
                    * (0.5 * period)
        } else {
            unclamped
        };
        let limit = &self.config.voltage_limit.0;
        let voltage = unclamped.zip_map(limit, |u, l| u.clamp(-l, l));
        let mut clamped = [false; N];
        for (j, flag) in clamped.iter_mut().enumerate() {
            *flag = unclamped[j].abs() > limit[j];
        }

        if let Some(g) = sliding {
            let frozen = |j: usize| self.config.anti_windup && clamped[j];
            match (options.matched, options.switching_gain) {
                (Matched::SuperTwisting { k2, .. }, _) => {
                    for j in (0..N).filter(|&j| !frozen(j)) {
                        self.twist[j] += k2 * switch(g.switching, s[j]) * elapsed;
                    }
                }
                (Matched::Adaptive, SwitchingGain::PerJoint) => {
                    for j in (0..N).filter(|&j| !frozen(j)) {
                        self.delta[j] = adapt(g.adaptation, g.lambda, self.delta[j], s[j], elapsed);
                    }
                }
                (Matched::Adaptive, SwitchingGain::Scalar) => {
                    // Eq. (37): δ̂̇ = λ‖s‖₁, frozen while any joint is clamped.
                    if !(0..N).any(frozen) {
                        let norm = s.iter().map(|x| x.abs()).sum::<f64>();
                        let delta = adapt(g.adaptation, g.lambda, self.delta[0], norm, elapsed);
                        self.delta = Vector::repeat(delta);
                    }
                }
            }
        }
        Output {
            voltage,
            diagnostics: Diagnostics {
                z1,
                z2,
                z3,
                s,
                current_command: alpha2,
                d1_hat: d1_force,
                d2_hat: d2_volts,
                delta_hat: match options.matched {
                    Matched::Adaptive => self.delta,
                    Matched::SuperTwisting { .. } => self.twist,
                },
                unclamped_voltage: unclamped,
                clamped,
                rejected: false,
            },
        }
    }
}

/// The reference `delay` later, by its jerk-exact Taylor expansion.
fn desired_ahead<const N: usize>(d: &Desired<N>, delay: f64) -> Desired<N> {
    let h = delay;
    Desired {
        position: d.position
            + d.velocity * h
            + d.acceleration * (h * h / 2.0)
            + d.jerk * (h * h * h / 6.0),
        velocity: d.velocity + d.acceleration * h + d.jerk * (h * h / 2.0),
        acceleration: d.acceleration + d.jerk * h,
        jerk: d.jerk,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::gains::{paper_hcm, single_joint, Law, OutputDelay};
    use crate::control::PerJoint;
    use hcm_model::MotorSet;

    /// A slider-like 1-DOF mass with the paper's slider motor.
    struct Mass(MotorSet<1>);

    impl Mass {
        fn new() -> Self {
            Mass(MotorSet {
                torque_gain: Vector::<1>::new(353.1),
                inductance: Vector::<1>::new(2.87e-3),
                resistance: Vector::<1>::new(1.638),
                back_emf: Vector::<1>::new(58.87),
            })
        }
    }

    impl JointDynamics<1> for Mass {
        fn mass_matrix(&self, _q: &Vector<1>) -> Matrix<1> {
            Matrix::<1>::new(80.0)
        }
        fn coriolis_matrix(&self, _q: &Vector<1>, _qd: &Vector<1>) -> Matrix<1> {
            Matrix::<1>::zeros()
        }
        fn gravity(&self, _q: &Vector<1>) -> Vector<1> {
            Vector::<1>::new(300.0)
        }
        fn motors(&self) -> &MotorSet<1> {
            &self.0
        }
    }

    fn controller(law: Law) -> BacksteppingController<Mass, 1> {
        let gains = single_joint(&paper_hcm(law), 0);
        BacksteppingController::new(
            Mass::new(),
            ControllerConfig::new(gains, PerJoint::splat(48.0)),
        )
        .unwrap()
    }

    fn at(q: f64) -> Measurement<1> {
        Measurement {
            position: Vector::<1>::new(q),
            velocity: Vector::<1>::zeros(),
            current: Vector::<1>::new(0.85),
        }
    }

    #[test]
    fn non_finite_inputs_give_zero_volts_and_leave_the_state_alone() {
        let mut c = controller(Law::AbsmcNdo);
        let desired = Desired::hold(Vector::<1>::new(0.01));
        for _ in 0..50 {
            c.step(&at(0.0), &desired, 1e-3);
        }
        let before = c.step(&at(0.0), &desired, 1e-3);
        let mut bad = at(0.0);
        bad.velocity[0] = f64::NAN;
        for (m, dt) in [(bad, 1e-3), (at(0.0), f64::NAN), (at(0.0), 0.0)] {
            let out = c.step(&m, &desired, dt);
            assert!(out.diagnostics.rejected);
            assert_eq!(out.voltage, Vector::<1>::zeros());
            assert_eq!(out.diagnostics.delta_hat, before.diagnostics.delta_hat);
        }
        let mut wild = desired;
        wild.jerk[0] = f64::INFINITY;
        assert!(c.step(&at(0.0), &wild, 1e-3).diagnostics.rejected);
        // The observer kept its estimate and carries on.
        let after = c.step(&at(0.0), &desired, 1e-3);
        assert!(!after.diagnostics.rejected);
        assert!(after.voltage[0].is_finite());
        assert!((after.diagnostics.d1_hat[0] - before.diagnostics.d1_hat[0]).abs() < 1.0);
    }

    #[test]
    fn gains_are_swapped_at_run_time_and_invalid_ones_refused() {
        let mut c = controller(Law::AbsmcNdo);
        let desired = Desired::hold(Vector::<1>::new(0.01));
        let mut last = None;
        for _ in 0..100 {
            last = Some(c.step(&at(0.0), &desired, 1e-3));
        }
        let delta = last.unwrap().diagnostics.delta_hat;
        assert!(delta[0] > 0.0);

        let mut config = *c.config();
        let ControllerGains::AbsmcNdo(AbsmcNdoGains { sliding, .. }) = &mut config.gains else {
            unreachable!()
        };
        sliding.h.0[0] = -3.0;
        assert!(c.set_config(config).is_err());
        assert_eq!(c.config().gains, single_joint(&paper_hcm(Law::AbsmcNdo), 0));

        let mut config = *c.config();
        let ControllerGains::AbsmcNdo(AbsmcNdoGains { sliding, .. }) = &mut config.gains else {
            unreachable!()
        };
        sliding.h.0[0] = 6.0;
        c.set_config(config).unwrap();
        let out = c.step(&at(0.0), &desired, 1e-3);
        assert!(
            out.diagnostics.delta_hat[0] >= delta[0],
            "δ̂ kept across the swap"
        );

        // Switching the law to BC drops the observer; back to NDO starts it anew.
        c.set_config(ControllerConfig::new(
            single_joint(&paper_hcm(Law::Bc), 0),
            PerJoint::splat(48.0),
        ))
        .unwrap();
        assert_eq!(
            c.step(&at(0.0), &desired, 1e-3).diagnostics.d1_hat,
            Vector::<1>::zeros()
        );
    }

    /// Two decoupled slider-like masses (for the options that couple joints).
    #[derive(Clone)]
    struct Pair(MotorSet<2>);

    impl JointDynamics<2> for Pair {
        fn mass_matrix(&self, _q: &Vector<2>) -> Matrix<2> {
            Matrix::<2>::from_diagonal(&Vector::<2>::new(80.0, 80.0))
        }
        fn coriolis_matrix(&self, _q: &Vector<2>, _qd: &Vector<2>) -> Matrix<2> {
            Matrix::<2>::zeros()
        }
        fn gravity(&self, _q: &Vector<2>) -> Vector<2> {
            Vector::<2>::new(300.0, 300.0)
        }
        fn motors(&self) -> &MotorSet<2> {
            &self.0
        }
    }

    fn pair(options: Ndo2Options) -> BacksteppingController<Pair, 2> {
        let one = Mass::new().0;
        let motors = MotorSet {
            torque_gain: Vector::<2>::repeat(one.torque_gain[0]),
            inductance: Vector::<2>::repeat(one.inductance[0]),
            resistance: Vector::<2>::repeat(one.resistance[0]),
            back_emf: Vector::<2>::repeat(one.back_emf[0]),
        };
        let ControllerGains::AbsmcNdo2(g) = single_joint(&paper_hcm(Law::AbsmcNdo2), 0) else {
            unreachable!()
        };
        let two = |v: &PerJoint<1>| PerJoint::<2>::splat(v.0[0]);
        let gains = ControllerGains::AbsmcNdo2(AbsmcNdo2Gains {
            sliding: SlidingGains {
                c1: two(&g.sliding.c1),
                c2: two(&g.sliding.c2),
                k: two(&g.sliding.k),
                h: two(&g.sliding.h),
                lambda: g.sliding.lambda,
                delta_initial: g.sliding.delta_initial,
                switching: g.sliding.switching,
                adaptation: g.sliding.adaptation,
            },
            observer: crate::control::NdoGains {
                p2: two(&g.observer.p2),
                p3: two(&g.observer.p3),
            },
            output_delay_periods: OutputDelay::Periods(0.0),
            options,
        });
        BacksteppingController::new(
            Pair(motors),
            ControllerConfig::new(gains, PerJoint::splat(48.0)),
        )
        .unwrap()
    }

    /// Joint 0 off target by 1 mm, joint 1 by 3 mm, both at rest.
    fn apart() -> (Measurement<2>, Desired<2>) {
        (
            Measurement {
                position: Vector::<2>::zeros(),
                velocity: Vector::<2>::zeros(),
                current: Vector::<2>::new(0.85, 0.85),
            },
            Desired::hold(Vector::<2>::new(1e-3, 3e-3)),
        )
    }

    /// Eq. (37)'s scalar δ̂ grows by λ‖s‖₁·T, the same on every joint;
    /// per joint each grows by its own λ|s_j|·T.
    #[test]
    fn the_scalar_switching_gain_adapts_with_the_one_norm_of_s() {
        let (m, d) = apart();
        let (lambda, dt) = (5.0, 1e-3);
        let adaptive = Ndo2Options {
            matched: Matched::Adaptive,
            ..Ndo2Options::default()
        };
        let mut scalar = pair(Ndo2Options {
            switching_gain: SwitchingGain::Scalar,
            ..adaptive
        });
        let mut per_joint = pair(adaptive);
        for _ in 0..20 {
            let a = scalar.step(&m, &d, dt).diagnostics;
            let b = per_joint.step(&m, &d, dt).diagnostics;
            assert_eq!(a.z1, b.z1);
        }
        let before = scalar.step(&m, &d, dt).diagnostics.delta_hat;
        let out = scalar.step(&m, &d, dt).diagnostics;
        let norm = out.s[0].abs() + out.s[1].abs();
        assert_eq!(out.delta_hat[0], out.delta_hat[1]);
        assert!((out.delta_hat[0] - before[0] - lambda * norm * dt).abs() < 1e-12);
        let joint = per_joint.step(&m, &d, dt).diagnostics.delta_hat;
        assert!(joint[0] < joint[1], "per joint: {joint:?}");
        assert!(
            out.delta_hat[0] > joint[1],
            "{} vs {joint:?}",
            out.delta_hat[0]
        );
    }

    /// Super-twisting: δ̂ is not adapted; the integral term grows by
    /// k2·sgn(s)·T, and the voltage is continuous in s (no sgn jump).
    #[test]
    fn super_twisting_integrates_the_sign_and_is_continuous_in_s() {
        let (k1, k2, dt) = (2.0, 40.0, 1e-3);
        let options = Ndo2Options {
            matched: Matched::SuperTwisting { k1, k2 },
            ..Ndo2Options::default()
        };
        let mut c = pair(options);
        let (m, d) = apart();
        let mut last = Vector::<2>::zeros();
        for _ in 0..10 {
            let out = c.step(&m, &d, dt).diagnostics;
            let sign = |x: f64| switch(crate::control::Switching::Sign, x);
            let expected = last + out.s.map(|x| k2 * sign(x) * dt);
            assert!(
                (out.delta_hat - expected).norm() < 1e-12,
                "{:?}",
                out.delta_hat
            );
            last = out.delta_hat;
        }
        // Across s = 0 (found by bisection on the current, δ̂(0) = 10 A/s):
        // the paper's term jumps by tens of mV (2 L δ̂ before the rest of
        // the law reacts), super-twisting's not.
        fn jump_across_zero(options: Ndo2Options) -> f64 {
            let mut c = pair(options);
            let mut config = *c.config();
            if let ControllerGains::AbsmcNdo2(g) = &mut config.gains {
                g.sliding.delta_initial = 10.0;
            }
            c.set_config(config).unwrap();
            c.reset();
            let m = apart().0;
            let d = Desired::hold(Vector::<2>::zeros());
            for _ in 0..50 {
                c.step(&m, &d, 1e-3);
            }
            let at = |offset: f64| {
                let mut probe = c.clone();
                let mut m = m;
                m.current[0] += offset;
                let out = probe.step(&m, &d, 1e-3).diagnostics;
                (out.s[0], out.unclamped_voltage[0])
            };
            let (mut lo, mut hi) = (-1.0, 1.0);
            assert!(at(lo).0 < 0.0 && at(hi).0 > 0.0);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if at(mid).0 < 0.0 {
                    lo = mid
                } else {
                    hi = mid
                }
            }
            (at(hi).1 - at(lo).1).abs()
        }
        let (twisting, adaptive) = (
            jump_across_zero(options),
            jump_across_zero(Ndo2Options {
                matched: Matched::Adaptive,
                ..Ndo2Options::default()
            }),
        );
        assert!(twisting < 1e-5, "super-twisting jumps {twisting} V");
        assert!(adaptive > 0.02, "the paper's term jumps {adaptive} V");
    }
}
