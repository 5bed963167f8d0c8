//! Controller gains and options as serde structures, their validation, and
//! the paper's defaults (eqs. 46–48).
//!
//! Gains are per joint (`PerJoint<N>`, a TOML/JSON array of exactly `N`
//! numbers) so the daemon can load them from configuration and replace them
//! at run time (`gains.set`); `validate` names the offending field and joint.

use std::fmt;
use std::marker::PhantomData;

use hcm_model::Vector;
use serde::de::{self, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A gain or limit per joint; serialises as an array of `N` numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerJoint<const N: usize>(pub Vector<N>);

impl<const N: usize> PerJoint<N> {
    /// The same value on every joint.
    pub fn splat(value: f64) -> Self {
        Self(Vector::repeat(value))
    }

    /// From an array of `N` values.
    pub fn from_array(values: [f64; N]) -> Self {
        Self(Vector::from(values))
    }

    /// The underlying vector.
    pub fn vector(&self) -> &Vector<N> {
        &self.0
    }
}

impl<const N: usize> Serialize for PerJoint<N> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_seq(self.0.iter())
    }
}

impl<'de, const N: usize> Deserialize<'de> for PerJoint<N> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct PerJointVisitor<const N: usize>(PhantomData<[f64; N]>);

        impl<'de, const N: usize> Visitor<'de> for PerJointVisitor<N> {
            type Value = PerJoint<N>;

            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                write!(f, "an array of {N} numbers, one per joint")
            }

            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut values = Vector::<N>::zeros();
                for (index, value) in values.iter_mut().enumerate() {
                    *value = seq
                        .next_element()?
                        .ok_or_else(|| de::Error::invalid_length(index, &self))?;
                }
                if seq.next_element::<f64>()?.is_some() {
                    return Err(de::Error::invalid_length(N + 1, &self));
                }
                Ok(PerJoint(values))
            }
        }

        deserializer.deserialize_seq(PerJointVisitor::<N>(PhantomData))
    }
}

/// A gain that failed validation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GainError {
    /// A gain that must be positive and finite is not.
    #[error("gain `{field}` of joint {joint} is {value}; it must be positive and finite")]
    NotPositive {
        /// The field's name as it appears in configuration.
        field: &'static str,
        /// The joint's index (0-based).
        joint: usize,
        /// The rejected value.
        value: f64,
    },
    /// A scalar option that must be positive and finite is not.
    #[error("`{field}` is {value}; it must be positive and finite")]
    ScalarNotPositive {
        /// The field's name as it appears in configuration.
        field: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A scalar option that must be non-negative and finite is not.
    #[error("`{field}` is {value}; it must be zero or positive and finite")]
    ScalarNegative {
        /// The field's name as it appears in configuration.
        field: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A value above the largest one supported.
    #[error("`{field}` is {value}; it must not exceed {max}")]
    AboveMaximum {
        /// The field's name as it appears in configuration.
        field: &'static str,
        /// The rejected value.
        value: f64,
        /// The largest value accepted.
        max: f64,
    },
    /// An upper bound below its lower bound.
    #[error("`{field}` is {value}; it must not be below the minimum {min}")]
    BelowMinimum {
        /// The field's name as it appears in configuration.
        field: &'static str,
        /// The rejected value.
        value: f64,
        /// The lower bound it must reach.
        min: f64,
    },
}

impl GainError {
    /// The key of the offending value relative to its table, e.g. `c1[3]`
    /// or `lambda`.
    pub fn key(&self) -> String {
        match self {
            Self::NotPositive { field, joint, .. } => format!("{field}[{joint}]"),
            Self::ScalarNotPositive { field, .. }
            | Self::ScalarNegative { field, .. }
            | Self::AboveMaximum { field, .. }
            | Self::BelowMinimum { field, .. } => (*field).to_string(),
        }
    }

    /// The rule broken, with the value, for a message that names the key.
    pub fn rule(&self) -> String {
        match self {
            Self::NotPositive { value, .. } => {
                format!("gain must be a finite number > 0, got {value}")
            }
            Self::ScalarNotPositive { value, .. } => {
                format!("must be a finite number > 0, got {value}")
            }
            Self::ScalarNegative { value, .. } => {
                format!("must be a finite number ≥ 0, got {value}")
            }
            Self::AboveMaximum { value, max, .. } => {
                format!("must be at most {max}, got {value}")
            }
            Self::BelowMinimum { value, min, .. } => {
                format!("must be at least the minimum {min}, got {value}")
            }
        }
    }
}

fn check_joints<const N: usize>(field: &'static str, v: &PerJoint<N>) -> Result<(), GainError> {
    match v.0.iter().position(|x| !(x.is_finite() && *x > 0.0)) {
        Some(joint) => Err(GainError::NotPositive {
            field,
            joint,
            value: v.0[joint],
        }),
        None => Ok(()),
    }
}

fn check_positive(field: &'static str, value: f64) -> Result<(), GainError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(GainError::ScalarNotPositive { field, value })
    }
}

fn check_non_negative(field: &'static str, value: f64) -> Result<(), GainError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(GainError::ScalarNegative { field, value })
    }
}

/// Backstepping (BC) gains, eq. (46).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcGains<const N: usize> {
    /// Position-error gain `c1` (1/s).
    pub c1: PerJoint<N>,
    /// Velocity-error gain `c2` (A per m/s or A per rad/s).
    pub c2: PerJoint<N>,
    /// Current-error gain `c3` (1/s).
    pub c3: PerJoint<N>,
}

impl<const N: usize> BcGains<N> {
    /// Checks every gain is positive and finite.
    pub fn validate(&self) -> Result<(), GainError> {
        check_joints("c1", &self.c1)?;
        check_joints("c2", &self.c2)?;
        check_joints("c3", &self.c3)
    }
}

/// The switching function that replaces `sgn(s)` in the sliding-mode term.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Switching {
    /// The paper's `sgn(s)` (chatters in discrete time).
    #[default]
    Sign,
    /// Boundary layer `sat(s/width)`, `width` in the units of `s` (A).
    Saturation {
        /// Boundary-layer half width (A).
        width: f64,
    },
    /// Smooth `tanh(s/width)`.
    Tanh {
        /// Boundary-layer scale (A).
        width: f64,
    },
}

/// The adaptive law for the switching gain `δ̂`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Adaptation {
    /// The paper's eq. (37) per joint: `δ̂̇ = λ |s|`; only ever grows.
    #[default]
    Paper,
    /// σ-modification: `δ̂̇ = λ (|s| − σ δ̂)`, bounded under noise.
    SigmaModification {
        /// Leakage `σ` (A/s per A/s … i.e. in units of s, A).
        sigma: f64,
    },
    /// The paper's law with `δ̂` projected onto `[0, max]`.
    Projection {
        /// Upper bound of `δ̂` (A/s).
        max: f64,
    },
}

/// Sliding-mode gains shared by ABSMC (eq. 47) and ABSMC+NDO (eq. 48).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlidingGains<const N: usize> {
    /// Position-error gain `c1` (1/s).
    pub c1: PerJoint<N>,
    /// Velocity-error gain `c2` (A per m/s or A per rad/s).
    pub c2: PerJoint<N>,
    /// Sliding-surface slope `k` in `s = k z2 + z3` (A per m/s or rad/s).
    pub k: PerJoint<N>,
    /// Reaching gain `h` (1/s).
    pub h: PerJoint<N>,
    /// Adaptation rate `λ` (1/s).
    pub lambda: f64,
    /// Initial switching gain `δ̂(0)` (A/s).
    #[serde(default)]
    pub delta_initial: f64,
    /// `sgn` or a boundary layer.
    #[serde(default)]
    pub switching: Switching,
    /// The adaptive law.
    #[serde(default)]
    pub adaptation: Adaptation,
}

impl<const N: usize> SlidingGains<N> {
    /// Checks every gain and option.
    pub fn validate(&self) -> Result<(), GainError> {
        check_joints("c1", &self.c1)?;
        check_joints("c2", &self.c2)?;
        check_joints("k", &self.k)?;
        check_joints("h", &self.h)?;
        check_positive("lambda", self.lambda)?;
        check_non_negative("delta_initial", self.delta_initial)?;
        match self.switching {
            Switching::Sign => {}
            Switching::Saturation { width } | Switching::Tanh { width } => {
                check_positive("switching.width", width)?
            }
        }
        match self.adaptation {
            Adaptation::Paper => Ok(()),
            Adaptation::SigmaModification { sigma } => check_positive("adaptation.sigma", sigma),
            Adaptation::Projection { max } => check_positive("adaptation.max", max),
        }
    }
}

/// Observer gains `p2` (mechanical) and `p3` (electrical), eq. (48): the
/// estimation errors decay as `e^{−p t}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NdoGains<const N: usize> {
    /// Mechanical-channel bandwidth `p2` (1/s).
    pub p2: PerJoint<N>,
    /// Electrical-channel bandwidth `p3` (1/s).
    pub p3: PerJoint<N>,
}

impl<const N: usize> NdoGains<N> {
    /// Checks every gain is positive and finite.
    pub fn validate(&self) -> Result<(), GainError> {
        check_joints("p2", &self.p2)?;
        check_joints("p3", &self.p3)
    }
}

/// ABSMC+NDO gains, eq. (48): the sliding-mode law and its observer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AbsmcNdoGains<const N: usize> {
    /// The sliding-mode gains.
    pub sliding: SlidingGains<N>,
    /// The observer gains.
    pub observer: NdoGains<N>,
}

impl<const N: usize> AbsmcNdoGains<N> {
    /// Checks every gain.
    pub fn validate(&self) -> Result<(), GainError> {
        self.sliding.validate()?;
        self.observer.validate()
    }
}

/// ABSMC+NDO2 gains: eq. (48)'s sliding gains and bandwidths, the observer
/// second-order (ramp model, double poles at `p2` and `p3`) and predicting
/// the disturbances across the drive's hold and the link's output delay.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AbsmcNdo2Gains<const N: usize> {
    /// The sliding-mode gains.
    pub sliding: SlidingGains<N>,
    /// The observer's bandwidths (each channel's double pole).
    pub observer: NdoGains<N>,
    /// Control periods between the sample and the start of the hold of the
    /// voltage computed from it: `"link"` (the default) for what the link
    /// reports (1 for the realtime ASCII exchange, 0 for dpram and in
    /// lockstep; `link::output_delay_periods`), or a number. The state and
    /// the estimates are predicted across it.
    #[serde(default)]
    pub output_delay_periods: OutputDelay,
    /// The options of issue 15 (defaults: the measured best, docs/results.md).
    #[serde(default)]
    pub options: Ndo2Options,
}

impl<const N: usize> AbsmcNdo2Gains<N> {
    /// Checks every gain.
    pub fn validate(&self) -> Result<(), GainError> {
        self.sliding.validate()?;
        self.observer.validate()?;
        if let OutputDelay::Periods(periods) = self.output_delay_periods {
            check_output_delay("output_delay_periods", periods)?;
        }
        self.options.validate()
    }
}

/// ABSMC+NDO2's output delay: the link's, or a number of periods. In the
/// configuration and the JSON of `gains.*`, `"link"` or a number.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum OutputDelay {
    /// What the link reports (the controller is told it when built).
    #[default]
    Link,
    /// This many control periods.
    Periods(f64),
}

impl OutputDelay {
    /// The delay in periods, `link` standing for the link's.
    pub fn periods(self, link: f64) -> f64 {
        match self {
            Self::Link => link,
            Self::Periods(periods) => periods,
        }
    }
}

impl Serialize for OutputDelay {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Link => serializer.serialize_str("link"),
            Self::Periods(periods) => serializer.serialize_f64(*periods),
        }
    }
}

impl<'de> Deserialize<'de> for OutputDelay {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct DelayVisitor;
        impl Visitor<'_> for DelayVisitor {
            type Value = OutputDelay;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("\"link\" or a number of periods")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<OutputDelay, E> {
                match v {
                    "link" => Ok(OutputDelay::Link),
                    other => Err(E::invalid_value(de::Unexpected::Str(other), &self)),
                }
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<OutputDelay, E> {
                Ok(OutputDelay::Periods(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<OutputDelay, E> {
                Ok(OutputDelay::Periods(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<OutputDelay, E> {
                Ok(OutputDelay::Periods(v as f64))
            }
        }
        deserializer.deserialize_any(DelayVisitor)
    }
}

/// An output delay of `periods` (`field` names it): finite, from 0 to
/// [`MAX_OUTPUT_DELAY_PERIODS`].
pub fn check_output_delay(field: &'static str, periods: f64) -> Result<(), GainError> {
    check_non_negative(field, periods)?;
    if periods > MAX_OUTPUT_DELAY_PERIODS {
        return Err(GainError::AboveMaximum {
            field,
            value: periods,
            max: MAX_OUTPUT_DELAY_PERIODS,
        });
    }
    Ok(())
}

/// The longest output delay ABSMC+NDO2 compensates (periods).
pub const MAX_OUTPUT_DELAY_PERIODS: f64 = 4.0;

/// ABSMC+NDO2's alternatives to its defaults, each measured in
/// docs/results.md ("absmc-ndo2 options").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ndo2Options {
    /// One `δ̂` per joint, or eq. (37)'s one scalar for the whole law (for
    /// `matched = adaptive`; super-twisting adapts no `δ̂`).
    #[serde(default)]
    pub switching_gain: SwitchingGain,
    /// What rejects the matched remainder the observer leaves.
    #[serde(default)]
    pub matched: Matched,
    /// The observer's bandwidths fixed, or adapted to its innovation.
    #[serde(default)]
    pub observer_gain: ObserverGain,
    /// The mechanical channel's innovation near the Nyquist frequency
    /// passed on to the `d̂1` the law uses.
    #[serde(default)]
    pub nyquist_pass: NyquistPass,
    /// How ABSMC+NDO2 obtains `α̇2`, in place of `[controller] alpha_dot`
    /// (which stays the paper's three laws' option): by default the command
    /// filter [`Ndo2Options::ALPHA_DOT`] (docs/control.md, "α̇2 under the
    /// output delay").
    #[serde(default = "ndo2_alpha_dot")]
    pub alpha_dot: AlphaDot,
}

fn ndo2_alpha_dot() -> AlphaDot {
    Ndo2Options::ALPHA_DOT
}

impl Default for Ndo2Options {
    /// Per-joint `δ̂·sgn(s)`, fixed bandwidths, the measured Nyquist pass
    /// and the command filter for `α̇2`.
    fn default() -> Self {
        Self {
            switching_gain: SwitchingGain::default(),
            matched: Matched::default(),
            observer_gain: ObserverGain::default(),
            nyquist_pass: NyquistPass::default(),
            alpha_dot: Self::ALPHA_DOT,
        }
    }
}

/// What of the mechanical channel's innovation near the Nyquist frequency
/// ABSMC+NDO2's `d̂1` carries (docs/control.md, "The 500 Hz Nyquist gain"):
/// the innovation through `(1 − pole)/(1 + pole·z⁻¹)` (1 at `z = −1`), times
/// `gain`. The momentum balance's raw `d1` answers a current alternating
/// every period with the mean torque it really gave, where the model's
/// acceleration takes the sampled current's peak: passing it lowers the
/// law's loop gain at the Nyquist frequency. `gain = 0`: off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NyquistPass {
    /// The resonator's pole `a` on the negative real axis (`−a`), in [0, 1]:
    /// near 1 a narrow band around the Nyquist frequency.
    pub pole: f64,
    /// The fraction of that content passed on (≥ 0).
    pub gain: f64,
}

impl NyquistPass {
    /// Nothing passed (the ramp filter's own response only).
    pub const OFF: Self = Self {
        pole: 0.0,
        gain: 0.0,
    };

    /// Checks the pole and the gain.
    pub fn validate(&self) -> Result<(), GainError> {
        check_non_negative("options.nyquist_pass.pole", self.pole)?;
        if self.pole > 1.0 {
            return Err(GainError::AboveMaximum {
                field: "options.nyquist_pass.pole",
                value: self.pole,
                max: 1.0,
            });
        }
        check_non_negative("options.nyquist_pass.gain", self.gain)
    }
}

/// The measured default (docs/results.md, "The 500 Hz Nyquist gain"): pole
/// 0.95, gain 0.75.
impl Default for NyquistPass {
    fn default() -> Self {
        Self {
            pole: 0.95,
            gain: 0.75,
        }
    }
}

impl Ndo2Options {
    /// The paper's structure: per-joint `δ̂·sgn(s)`, fixed bandwidths (what
    /// ABSMC and ABSMC+NDO run).
    pub const PAPER: Self = Self {
        switching_gain: SwitchingGain::PerJoint,
        matched: Matched::Adaptive,
        observer_gain: ObserverGain::Fixed,
        nyquist_pass: NyquistPass::OFF,
        // Not consulted: the paper's laws take `[controller] alpha_dot`.
        alpha_dot: AlphaDot::Model { step: 1e-5 },
    };

    /// ABSMC+NDO2's default `α̇2`: a critically damped command filter at
    /// 1000 rad/s. The model's directional difference differentiates the
    /// current through the nominal dynamics; on the state predicted across
    /// an output delay that closes a loop the sliders do not survive
    /// (measured in docs/control.md).
    pub const ALPHA_DOT: AlphaDot = AlphaDot::CommandFilter {
        bandwidth: 1000.0,
        damping: 1.0,
    };

    /// Checks every option's numbers.
    pub fn validate(&self) -> Result<(), GainError> {
        self.nyquist_pass.validate()?;
        self.alpha_dot.validate_keyed([
            "options.alpha_dot.step",
            "options.alpha_dot.bandwidth",
            "options.alpha_dot.damping",
        ])?;
        match self.matched {
            Matched::Adaptive => {}
            Matched::SuperTwisting { k1, k2 } => {
                check_positive("options.matched.k1", k1)?;
                check_positive("options.matched.k2", k2)?;
            }
        }
        match self.observer_gain {
            ObserverGain::Fixed => Ok(()),
            ObserverGain::Innovation { min, max, window } => {
                check_positive("options.observer_gain.min", min)?;
                check_positive("options.observer_gain.max", max)?;
                check_positive("options.observer_gain.window", window)?;
                if max < min {
                    return Err(GainError::BelowMinimum {
                        field: "options.observer_gain.max",
                        value: max,
                        min,
                    });
                }
                Ok(())
            }
        }
    }
}

/// How many switching gains `δ̂` the sliding law adapts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SwitchingGain {
    /// One per joint, `δ̂̇_j = λ |s_j|` (the `K`-weighted law's).
    #[default]
    PerJoint,
    /// Eq. (37) as printed: one `δ̂` for all joints, `δ̂̇ = λ ‖s‖₁`.
    Scalar,
}

/// The term that rejects the matched remainder (in `L(…)`, A/s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Matched {
    /// The paper's `δ̂·sw(s)` with `δ̂` adapted (`switching_gain` says how
    /// many).
    #[default]
    Adaptive,
    /// Super-twisting: `k1 √|s| sw(s) + ∫ k2 sw(s) dt` (`sw` the sliding
    /// gains' `switching`; the integral frozen on a clamped joint),
    /// continuous in `s`; adapts no `δ̂`.
    SuperTwisting {
        /// Proportional gain (A^½/s).
        k1: f64,
        /// Integral gain (A/s²).
        k2: f64,
    },
}

/// The observer's bandwidths.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ObserverGain {
    /// `p2`, `p3` as configured.
    #[default]
    Fixed,
    /// The paper's future work, an adaptive NDO gain: each joint's and
    /// channel's bandwidth is `p·(min + (max − min)·ρ)`, `ρ = |ē|/√(ē²)`
    /// the innovation's mean over its RMS over `window` seconds (1 for a
    /// lagging estimate, near 0 for white noise).
    Innovation {
        /// Bandwidth factor on pure noise.
        min: f64,
        /// Bandwidth factor on a lagging estimate.
        max: f64,
        /// Averaging time of the innovation's statistics (s).
        window: f64,
    },
}

/// Which law runs, with its gains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "law", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ControllerGains<const N: usize> {
    /// Backstepping without sliding mode or observer.
    Bc(BcGains<N>),
    /// Adaptive backstepping sliding mode, no observer.
    Absmc(SlidingGains<N>),
    /// Adaptive backstepping sliding mode with the disturbance observer.
    AbsmcNdo(AbsmcNdoGains<N>),
    /// The same with the second-order, delay-compensated observer.
    AbsmcNdo2(AbsmcNdo2Gains<N>),
}

impl<const N: usize> ControllerGains<N> {
    /// Checks every gain.
    pub fn validate(&self) -> Result<(), GainError> {
        match self {
            Self::Bc(g) => g.validate(),
            Self::Absmc(g) => g.validate(),
            Self::AbsmcNdo(g) => g.validate(),
            Self::AbsmcNdo2(g) => g.validate(),
        }
    }

    /// Which law these gains are for.
    pub fn law(&self) -> Law {
        match self {
            Self::Bc(_) => Law::Bc,
            Self::Absmc(_) => Law::Absmc,
            Self::AbsmcNdo(_) => Law::AbsmcNdo,
            Self::AbsmcNdo2(_) => Law::AbsmcNdo2,
        }
    }

    /// The law's short name: `bc`, `absmc`, `absmc-ndo` or `absmc-ndo2`.
    pub fn name(&self) -> &'static str {
        self.law().name()
    }
}

/// How the controller obtains `α̇2`, the derivative of the current command.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum AlphaDot {
    /// From the nominal model along the predicted motion (q̈ from the model
    /// with `d̂1`, `d̂̇ ≈ 0`): a forward directional difference of `α2` with a
    /// time step `step` (s), one extra evaluation of the model.
    Model {
        /// Time step of the directional difference (s).
        step: f64,
    },
    /// A second-order command filter on `α2` (dynamic-surface style), run
    /// on `α2` less its `d̂1` term, which enters unfiltered with `d̂̇1 ≈ 0`.
    CommandFilter {
        /// Natural frequency (rad/s).
        bandwidth: f64,
        /// Damping ratio.
        damping: f64,
    },
}

impl AlphaDot {
    /// Checks the step, or the filter's bandwidth and damping.
    pub fn validate(&self) -> Result<(), GainError> {
        self.validate_keyed(["alpha_dot.step", "alpha_dot.bandwidth", "alpha_dot.damping"])
    }

    /// [`AlphaDot::validate`] reporting under `keys`: the step's, the
    /// bandwidth's and the damping's.
    fn validate_keyed(&self, keys: [&'static str; 3]) -> Result<(), GainError> {
        let [step_key, bandwidth_key, damping_key] = keys;
        match *self {
            Self::Model { step } => check_positive(step_key, step),
            Self::CommandFilter { bandwidth, damping } => {
                check_positive(bandwidth_key, bandwidth)?;
                check_positive(damping_key, damping)
            }
        }
    }
}

impl Default for AlphaDot {
    fn default() -> Self {
        Self::Model { step: 1e-5 }
    }
}

/// How the voltage law feeds forward the armature's resistive drop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ResistiveTerm {
    /// The paper's `R i` (eq. 36): cancels the motor's own electrical
    /// damping, so current errors decay only at the rate `h` (or `c3`).
    Paper,
    /// `R (i − e)` with `e = s` (sliding laws) or `e = z3` (BC): keeps the
    /// motor's electrical pole `R/L` on the last error variable, adding
    /// `−(R/L) eᵀK e` to the Lyapunov derivative.
    #[default]
    Damped,
}

/// Everything a backstepping controller needs besides the model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig<const N: usize> {
    /// The law and its gains.
    pub gains: ControllerGains<N>,
    /// The drive's voltage range `±voltage_limit` per joint (V).
    pub voltage_limit: PerJoint<N>,
    /// How `α̇2` is obtained.
    #[serde(default)]
    pub alpha_dot: AlphaDot,
    /// Freeze `δ̂` on joints whose voltage is clamped (default true).
    #[serde(default = "default_true")]
    pub anti_windup: bool,
    /// The resistive feed-forward of the voltage law.
    #[serde(default)]
    pub resistive_term: ResistiveTerm,
    /// Compensate the zero-order hold: add the half-period rise of the back
    /// EMF and of the resistive drop to the held voltage (default true).
    #[serde(default = "default_true")]
    pub hold_compensation: bool,
}

fn default_true() -> bool {
    true
}

impl<const N: usize> ControllerConfig<N> {
    /// A configuration with the model-based `α̇2` and anti-wind-up on.
    pub fn new(gains: ControllerGains<N>, voltage_limit: PerJoint<N>) -> Self {
        Self {
            gains,
            voltage_limit,
            alpha_dot: AlphaDot::default(),
            anti_windup: true,
            resistive_term: ResistiveTerm::default(),
            hold_compensation: true,
        }
    }

    /// Checks gains and options.
    pub fn validate(&self) -> Result<(), GainError> {
        self.gains.validate()?;
        check_joints("voltage_limit", &self.voltage_limit)?;
        self.alpha_dot.validate()
    }
}

/// Per-joint values for the HCM: sliders `l1…l4` then wheels `φ1, φ2`.
fn hcm(slider: f64, wheel: f64) -> PerJoint<6> {
    PerJoint::from_array([slider, slider, slider, slider, wheel, wheel])
}

/// The paper's BC gains, eq. (46).
pub fn bc_paper() -> BcGains<6> {
    BcGains {
        c1: hcm(10.0, 8.0),
        c2: hcm(10.0, 8.0),
        c3: hcm(15.0, 10.0),
    }
}

/// The paper's ABSMC gains, eq. (47).
pub fn absmc_paper() -> SlidingGains<6> {
    SlidingGains {
        c1: hcm(7.0, 4.0),
        c2: hcm(7.0, 4.0),
        k: hcm(6.0, 4.0),
        h: hcm(5.0, 3.0),
        lambda: 5.0,
        delta_initial: 0.0,
        switching: Switching::Sign,
        adaptation: Adaptation::Paper,
    }
}

/// The paper's ABSMC+NDO sliding gains, eq. (48).
pub fn absmc_ndo_paper() -> SlidingGains<6> {
    SlidingGains {
        c1: hcm(4.8, 3.0),
        c2: hcm(4.8, 3.0),
        k: hcm(4.0, 3.0),
        h: hcm(3.0, 2.0),
        lambda: 5.0,
        delta_initial: 0.0,
        switching: Switching::Sign,
        adaptation: Adaptation::Paper,
    }
}

/// The paper's observer gains, eq. (48).
pub fn ndo_paper() -> NdoGains<6> {
    NdoGains {
        p2: hcm(600.0, 400.0),
        p3: hcm(150.0, 120.0),
    }
}

/// The paper's gains for each law on the 6-DOF HCM.
pub fn paper_hcm(law: Law) -> ControllerGains<6> {
    match law {
        Law::Bc => ControllerGains::Bc(bc_paper()),
        Law::Absmc => ControllerGains::Absmc(absmc_paper()),
        Law::AbsmcNdo => ControllerGains::AbsmcNdo(AbsmcNdoGains {
            sliding: absmc_ndo_paper(),
            observer: ndo_paper(),
        }),
        Law::AbsmcNdo2 => ControllerGains::AbsmcNdo2(absmc_ndo2_default()),
    }
}

/// ABSMC+NDO2's default: eq. (48)'s sliding gains and electrical
/// bandwidth `p3`, the mechanical double pole at a quarter of eq. (48)'s
/// `p2` (150 and 100 rad/s: at 600/400 the double pole passes twice the
/// first-order observer's noise above its bandwidth, and the loop goes
/// unstable with a 250 rad/s estimator, a seeded deviation or 10 mA of
/// current noise — docs/results.md), no output delay (the output goes out
/// in the cycle it is computed, as offline and over the wire in lockstep).
pub fn absmc_ndo2_default() -> AbsmcNdo2Gains<6> {
    AbsmcNdo2Gains {
        sliding: absmc_ndo_paper(),
        observer: NdoGains {
            p2: hcm(150.0, 100.0),
            p3: ndo_paper().p3,
        },
        output_delay_periods: OutputDelay::Link,
        options: Ndo2Options::default(),
    }
}

/// Takes joint `index` of 6-DOF gains as 1-DOF gains (the travel axes run
/// the sliders' gains: the paper gives none for them).
pub fn single_joint(gains: &ControllerGains<6>, index: usize) -> ControllerGains<1> {
    let one = |v: &PerJoint<6>| PerJoint::<1>::splat(v.0[index]);
    let sliding = |g: &SlidingGains<6>| SlidingGains {
        c1: one(&g.c1),
        c2: one(&g.c2),
        k: one(&g.k),
        h: one(&g.h),
        lambda: g.lambda,
        delta_initial: g.delta_initial,
        switching: g.switching,
        adaptation: g.adaptation,
    };
    match gains {
        ControllerGains::Bc(g) => ControllerGains::Bc(BcGains {
            c1: one(&g.c1),
            c2: one(&g.c2),
            c3: one(&g.c3),
        }),
        ControllerGains::Absmc(g) => ControllerGains::Absmc(sliding(g)),
        ControllerGains::AbsmcNdo(g) => ControllerGains::AbsmcNdo(AbsmcNdoGains {
            sliding: sliding(&g.sliding),
            observer: NdoGains {
                p2: one(&g.observer.p2),
                p3: one(&g.observer.p3),
            },
        }),
        ControllerGains::AbsmcNdo2(g) => ControllerGains::AbsmcNdo2(AbsmcNdo2Gains {
            sliding: sliding(&g.sliding),
            observer: NdoGains {
                p2: one(&g.observer.p2),
                p3: one(&g.observer.p3),
            },
            output_delay_periods: g.output_delay_periods,
            options: g.options,
        }),
    }
}

/// The laws, for command lines and reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Law {
    /// Backstepping.
    Bc,
    /// Adaptive backstepping sliding mode.
    Absmc,
    /// ABSMC with the nonlinear disturbance observer.
    AbsmcNdo,
    /// ABSMC with the second-order, delay-compensated observer (not the
    /// paper's).
    AbsmcNdo2,
}

impl Law {
    /// Every law, in the order they are documented (the paper's proposed
    /// one first, this project's ABSMC+NDO2 last).
    pub const ALL: [Law; 4] = [Self::AbsmcNdo, Self::Absmc, Self::Bc, Self::AbsmcNdo2];

    /// The paper's three laws.
    pub const PAPER: [Law; 3] = [Self::Bc, Self::Absmc, Self::AbsmcNdo];

    /// Parses the configuration / operator name (`bc`, `absmc`, `absmc-ndo`,
    /// `absmc-ndo2`).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|law| law.name() == name)
    }

    /// Whether the law runs a disturbance observer (ABSMC+NDO, ABSMC+NDO2).
    pub fn has_observer(self) -> bool {
        matches!(self, Self::AbsmcNdo | Self::AbsmcNdo2)
    }

    /// The key of this law's gains in the `[controller]` section.
    pub fn table(self) -> &'static str {
        match self {
            Self::Bc => "bc",
            Self::Absmc => "absmc",
            Self::AbsmcNdo => "absmc_ndo",
            Self::AbsmcNdo2 => "absmc_ndo2",
        }
    }

    /// The law's short name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Bc => "bc",
            Self::Absmc => "absmc",
            Self::AbsmcNdo => "absmc-ndo",
            Self::AbsmcNdo2 => "absmc-ndo2",
        }
    }

    /// The law's name as the paper writes it, for tables and legends.
    pub fn display_name(self) -> &'static str {
        match self {
            Self::Bc => "BC",
            Self::Absmc => "ABSMC",
            Self::AbsmcNdo => "ABSMC+NDO",
            Self::AbsmcNdo2 => "ABSMC+NDO2",
        }
    }
}

impl fmt::Display for Law {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_gains_are_valid() {
        for law in Law::ALL {
            paper_hcm(law).validate().unwrap();
            single_joint(&paper_hcm(law), 0).validate().unwrap();
        }
    }

    #[test]
    fn validation_names_field_and_joint() {
        let mut g = absmc_ndo_paper();
        g.h.0[4] = -1.0;
        let err = g.validate().unwrap_err();
        assert_eq!(
            err,
            GainError::NotPositive {
                field: "h",
                joint: 4,
                value: -1.0
            }
        );
        assert!(err.to_string().contains("`h` of joint 4"));
        let mut n = ndo_paper();
        n.p3.0[0] = f64::NAN;
        assert!(matches!(
            n.validate(),
            Err(GainError::NotPositive {
                field: "p3",
                joint: 0,
                ..
            })
        ));
    }

    #[test]
    fn absmc_ndo2_is_named_alike_on_the_cli_in_config_and_json() {
        assert_eq!(Law::from_name("absmc-ndo2"), Some(Law::AbsmcNdo2));
        assert_eq!(
            serde_json::from_str::<Law>("\"absmc-ndo2\"").unwrap(),
            Law::AbsmcNdo2
        );
        assert_eq!(Law::AbsmcNdo2.table(), "absmc_ndo2");
        let text = serde_json::to_string(&paper_hcm(Law::AbsmcNdo2)).unwrap();
        assert!(text.contains("\"law\":\"absmc-ndo2\""), "{text}");
        assert!(text.contains("\"output_delay_periods\":\"link\""), "{text}");
        let mut g = absmc_ndo2_default();
        g.output_delay_periods = OutputDelay::Periods(f64::NAN);
        assert_eq!(g.validate().unwrap_err().key(), "output_delay_periods");
        for (json, delay) in [
            ("\"link\"", OutputDelay::Link),
            ("1", OutputDelay::Periods(1.0)),
            ("0.25", OutputDelay::Periods(0.25)),
        ] {
            assert_eq!(serde_json::from_str::<OutputDelay>(json).unwrap(), delay);
        }
        let wrong = serde_json::from_str::<OutputDelay>("\"auto\"").unwrap_err();
        assert!(
            wrong.to_string().contains("\"link\" or a number"),
            "{wrong}"
        );
    }

    /// The Nyquist pass: on by default for ABSMC+NDO2, off in the paper's
    /// structure, its pole within [0, 1] and its gain not negative.
    #[test]
    fn the_nyquist_pass_is_validated_by_key() {
        assert_eq!(Ndo2Options::default().nyquist_pass.gain, 0.75);
        assert_eq!(Ndo2Options::PAPER.nyquist_pass, NyquistPass::OFF);
        let mut g = absmc_ndo2_default();
        g.options.nyquist_pass.pole = 1.5;
        assert_eq!(g.validate().unwrap_err().key(), "options.nyquist_pass.pole");
        g.options.nyquist_pass = NyquistPass {
            pole: 0.9,
            gain: -1.0,
        };
        assert_eq!(g.validate().unwrap_err().key(), "options.nyquist_pass.gain");
        g.options.nyquist_pass = NyquistPass::OFF;
        assert!(g.validate().is_ok());
    }

    #[test]
    fn absmc_ndo2_has_its_own_alpha_dot_validated_by_key() {
        assert_eq!(
            Ndo2Options::default().alpha_dot,
            AlphaDot::CommandFilter {
                bandwidth: 1000.0,
                damping: 1.0
            }
        );
        let parsed: Ndo2Options = toml::from_str("").unwrap();
        assert_eq!(parsed.alpha_dot, Ndo2Options::ALPHA_DOT);
        let parsed: Ndo2Options =
            toml::from_str("alpha_dot = { kind = \"model\", step = 1e-5 }").unwrap();
        assert_eq!(parsed.alpha_dot, AlphaDot::Model { step: 1e-5 });
        let mut g = absmc_ndo2_default();
        g.options.alpha_dot = AlphaDot::CommandFilter {
            bandwidth: 0.0,
            damping: 1.0,
        };
        assert_eq!(
            g.validate().unwrap_err().key(),
            "options.alpha_dot.bandwidth"
        );
        g.options.alpha_dot = AlphaDot::Model { step: f64::NAN };
        assert_eq!(g.validate().unwrap_err().key(), "options.alpha_dot.step");
    }

    #[test]
    fn gains_round_trip_through_json() {
        let gains = paper_hcm(Law::AbsmcNdo);
        let text = serde_json::to_string(&gains).unwrap();
        assert!(text.contains("\"law\":\"absmc-ndo\""));
        let back: ControllerGains<6> = serde_json::from_str(&text).unwrap();
        assert_eq!(back, gains);
    }

    #[test]
    fn wrong_length_and_unknown_keys_are_rejected() {
        let short = r#"{"law":"bc","c1":[1,1],"c2":[1,1,1],"c3":[1,1,1]}"#;
        let err = serde_json::from_str::<ControllerGains<3>>(short).unwrap_err();
        assert!(err.to_string().contains("3 numbers"), "{err}");
        let long = r#"{"law":"bc","c1":[1,1,1,1],"c2":[1,1,1],"c3":[1,1,1]}"#;
        assert!(serde_json::from_str::<ControllerGains<3>>(long).is_err());
        let unknown = r#"{"law":"bc","c1":[1],"c2":[1],"c3":[1],"c4":[1]}"#;
        let err = serde_json::from_str::<ControllerGains<1>>(unknown).unwrap_err();
        assert!(err.to_string().contains("c4"), "{err}");
    }

    #[test]
    fn config_loads_from_toml_with_defaults() {
        let text = r#"
            voltage_limit = [48.0]
            [gains]
            law = "absmc"
            c1 = [7.0]
            c2 = [7.0]
            k = [6.0]
            h = [5.0]
            lambda = 5.0
            switching = { kind = "tanh", width = 0.05 }
        "#;
        let config: ControllerConfig<1> = toml::from_str(text).unwrap();
        config.validate().unwrap();
        assert!(config.anti_windup);
        assert_eq!(config.alpha_dot, AlphaDot::default());
        match config.gains {
            ControllerGains::Absmc(g) => {
                assert_eq!(g.switching, Switching::Tanh { width: 0.05 })
            }
            other => panic!("wrong law {other:?}"),
        }
    }
}
