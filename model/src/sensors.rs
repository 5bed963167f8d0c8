//! Measurements as the hardware gives them, and their inverse scaling for
//! the controller side: encoder counts from joint positions (motor-side
//! encoders, so counts per joint unit = counts per rev · n / 2π), 16-bit ADC
//! counts from armature currents, and 16-bit DAC counts for voltage commands
//! (±32767 ↔ ±dac_full_scale_volts, times the amplifier gain at the motor).
//!
//! Encoder counts here are unwrapped integers; the UMAC's 24-bit counter is
//! their low 24 bits ([`Sensors::wrap_24`]), and [`Sensors::unwrap_24`]
//! extends a reading back given the previous unwrapped count.

use crate::config::{HcmConfig, AXES};

/// Full-scale count of the 16-bit ADC and DAC.
pub const FULL_SCALE_COUNT: f64 = 32767.0;

/// Scalings between physical values and hardware counts for all eight axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensors {
    /// Encoder counts per joint unit (counts/m or counts/rad).
    pub counts_per_unit: [f64; AXES],
    /// Current at ADC full scale (A).
    pub adc_full_scale_current: [f64; AXES],
    /// Motor volts at DAC full scale (V): DAC full scale × amplifier gain.
    pub dac_full_scale_motor_volts: f64,
}

impl Sensors {
    /// The scalings of a parameter set.
    pub fn from_config(config: &HcmConfig) -> Self {
        Self {
            counts_per_unit: std::array::from_fn(|k| {
                let motor = config.axis_motor(k);
                motor.encoder_counts_per_rev * motor.n / std::f64::consts::TAU
            }),
            adc_full_scale_current: std::array::from_fn(|k| {
                config.axis_motor(k).adc_full_scale_current
            }),
            dac_full_scale_motor_volts: config.drive.dac_full_scale_volts
                * config.drive.amplifier_gain,
        }
    }

    /// Unwrapped encoder counts of joint positions `q` (nearest count).
    pub fn encoder_counts(&self, q: &[f64; AXES]) -> [i64; AXES] {
        std::array::from_fn(|k| (q[k] * self.counts_per_unit[k]).round() as i64)
    }

    /// Joint positions of unwrapped encoder counts.
    pub fn positions_from_counts(&self, counts: &[i64; AXES]) -> [f64; AXES] {
        std::array::from_fn(|k| counts[k] as f64 / self.counts_per_unit[k])
    }

    /// The low 24 bits of a count, as the UMAC's counter register holds it,
    /// sign-extended to the register's signed range.
    pub fn wrap_24(count: i64) -> i32 {
        let low = (count & 0x00FF_FFFF) as i32;
        if low & 0x0080_0000 != 0 {
            low - 0x0100_0000
        } else {
            low
        }
    }

    /// Extends a 24-bit counter reading to the unwrapped count nearest to
    /// `previous` (the last unwrapped count): correct while the axis moves
    /// less than 2²³ counts between readings (0.64 m on a slider at the
    /// shipped resolution).
    pub fn unwrap_24(previous: i64, raw: i32) -> i64 {
        let delta = i64::from(raw) - previous;
        let step = Self::wrap_24(delta);
        previous + i64::from(step)
    }

    /// ADC counts of armature currents `i` (nearest count, saturating at ±32767).
    pub fn adc_counts(&self, i: &[f64; AXES]) -> [i16; AXES] {
        std::array::from_fn(|k| {
            (i[k] / self.adc_full_scale_current[k] * FULL_SCALE_COUNT)
                .round()
                .clamp(-FULL_SCALE_COUNT, FULL_SCALE_COUNT) as i16
        })
    }

    /// Currents of ADC counts (A).
    pub fn currents_from_adc(&self, counts: &[i16; AXES]) -> [f64; AXES] {
        std::array::from_fn(|k| {
            f64::from(counts[k]) / FULL_SCALE_COUNT * self.adc_full_scale_current[k]
        })
    }

    /// DAC counts commanding motor voltages `u` (nearest count, saturating).
    pub fn dac_counts(&self, u: &[f64; AXES]) -> [i16; AXES] {
        std::array::from_fn(|k| {
            (u[k] / self.dac_full_scale_motor_volts * FULL_SCALE_COUNT)
                .round()
                .clamp(-FULL_SCALE_COUNT, FULL_SCALE_COUNT) as i16
        })
    }

    /// Motor voltages of DAC counts (V), amplifier enabled.
    pub fn voltages_from_dac(&self, counts: &[i16; AXES]) -> [f64; AXES] {
        std::array::from_fn(|k| {
            f64::from(counts[k]) / FULL_SCALE_COUNT * self.dac_full_scale_motor_volts
        })
    }

    /// Position resolution of each axis: one count (m or rad).
    pub fn position_resolution(&self) -> [f64; AXES] {
        std::array::from_fn(|k| 1.0 / self.counts_per_unit[k])
    }
}
