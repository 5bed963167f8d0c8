//! The move to a trajectory's start (`approach`): a point-to-point move in
//! joint space from the held position to where the trajectory begins, every
//! axis along the septic blend the trajectories use (velocity, acceleration
//! and jerk zero at both ends), all axes arriving together. Its duration is
//! the shortest that keeps every axis within its configured approach speed
//! and acceleration. Planned in the real-time thread when the command
//! arrives: fixed-size arithmetic, no allocation.

use hcm_model::trajectory::{septic, SEPTIC_PEAK_ACCELERATION, SEPTIC_PEAK_RATE};

use super::cycle::{Reference, Trajectory};
use crate::config::{Config, AXES};

/// Per-axis limits of an approach move (axis units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApproachLimits {
    /// Largest speed, units/s.
    pub speed: [f64; AXES],
    /// Largest acceleration, units/s².
    pub acceleration: [f64; AXES],
}

impl ApproachLimits {
    /// The configured `approach_speed` / `approach_acceleration` per axis.
    pub fn from_config(config: &Config) -> Self {
        let mut limits = Self {
            speed: [f64::INFINITY; AXES],
            acceleration: [f64::INFINITY; AXES],
        };
        for (axis, a) in config.axes.iter().enumerate().take(AXES) {
            limits.speed[axis] = a.approach_speed();
            limits.acceleration[axis] = a.approach_acceleration();
        }
        limits
    }
}

/// A planned move from `from` to `to` in `duration` seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    from: [f64; AXES],
    to: [f64; AXES],
    duration: f64,
}

impl Default for Approach {
    fn default() -> Self {
        Self {
            from: [0.0; AXES],
            to: [0.0; AXES],
            duration: 0.0,
        }
    }
}

impl Approach {
    /// The shortest septic move from `from` to `to` within `limits`, at
    /// least `min_duration` long (one control period).
    pub fn plan(
        from: [f64; AXES],
        to: [f64; AXES],
        limits: &ApproachLimits,
        min_duration: f64,
    ) -> Self {
        let mut duration = min_duration.max(0.0);
        for axis in 0..AXES {
            let distance = (to[axis] - from[axis]).abs();
            let by_speed = SEPTIC_PEAK_RATE * distance / limits.speed[axis];
            let by_acceleration =
                (SEPTIC_PEAK_ACCELERATION * distance / limits.acceleration[axis]).sqrt();
            for t in [by_speed, by_acceleration] {
                if t.is_finite() {
                    duration = duration.max(t);
                }
            }
        }
        Self { from, to, duration }
    }

    /// Where the move ends.
    pub fn target(&self) -> [f64; AXES] {
        self.to
    }
}

impl Trajectory for Approach {
    fn duration(&self) -> f64 {
        self.duration
    }

    fn sample(&self, t: f64) -> Reference {
        let mut r = Reference::default();
        if self.duration.is_nan() || self.duration <= 0.0 {
            r.position = self.to;
            return r;
        }
        let [s, ds, dds, ddds] = septic(t / self.duration);
        let (t1, t2, t3) = (
            self.duration,
            self.duration * self.duration,
            self.duration * self.duration * self.duration,
        );
        for axis in 0..AXES {
            let d = self.to[axis] - self.from[axis];
            r.position[axis] = if s >= 1.0 {
                self.to[axis]
            } else {
                self.from[axis] + d * s
            };
            r.velocity[axis] = d * ds / t1;
            r.acceleration[axis] = d * dds / t2;
            r.jerk[axis] = d * ddds / t3;
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> ApproachLimits {
        ApproachLimits {
            speed: [0.05, 0.05, 0.05, 0.05, 0.4, 0.4, 0.1, 0.1],
            acceleration: [0.1, 0.1, 0.1, 0.1, 0.8, 0.8, 0.2, 0.2],
        }
    }

    #[test]
    fn the_move_keeps_every_axis_within_its_limits_and_ends_at_rest_on_target() {
        let from = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let to = [0.08, -0.03, 0.08, -0.03, 0.5, 0.5, -0.01, 0.0];
        let limits = limits();
        let m = Approach::plan(from, to, &limits, 1e-3);
        // Slider 1 sets the pace: 0.08 m at 0.05 m/s peak → 3.5 s.
        assert!((m.duration() - SEPTIC_PEAK_RATE * 0.08 / 0.05).abs() < 1e-12);
        let n = 20_000;
        let (mut peak_v, mut peak_a) = ([0.0f64; AXES], [0.0f64; AXES]);
        let mut last = m.sample(0.0);
        assert_eq!(last.position, from);
        for k in 1..=n {
            let t = m.duration() * k as f64 / n as f64;
            let r = m.sample(t);
            for axis in 0..AXES {
                peak_v[axis] = peak_v[axis].max(r.velocity[axis].abs());
                peak_a[axis] = peak_a[axis].max(r.acceleration[axis].abs());
                // The velocity is the position's derivative.
                let dt = m.duration() / n as f64;
                let mid = (r.velocity[axis] + last.velocity[axis]) / 2.0;
                let diff = (r.position[axis] - last.position[axis]) / dt;
                assert!((mid - diff).abs() < 1e-6, "axis {axis} at {t}");
            }
            last = r;
        }
        for axis in 0..AXES {
            assert!(peak_v[axis] <= limits.speed[axis] * (1.0 + 1e-9), "{axis}");
            assert!(peak_a[axis] <= limits.acceleration[axis] * (1.0 + 1e-9));
        }
        assert!(peak_v[0] > 0.0499, "the pacing axis reaches its speed");
        let end = m.sample(m.duration() + 1.0);
        assert_eq!(end.position, to);
        assert_eq!(end.velocity, [0.0; AXES]);
        assert_eq!(end.acceleration, [0.0; AXES]);
        assert_eq!(end.jerk, [0.0; AXES]);
    }

    /// A controlled stop slows the trajectory's time (rate 1 → 0 over the
    /// ramp); the scaled reference's velocity and acceleration are the
    /// derivatives of its position.
    #[test]
    fn a_slowing_reference_stays_self_consistent() {
        let mut to = [0.0; AXES];
        to[0] = 0.1;
        let m = Approach::plan([0.0; AXES], to, &limits(), 1e-3);
        let ramp = 0.5;
        let t0 = m.duration() / 3.0;
        let at = |t: f64| {
            let rate = 1.0 - t / ramp;
            let tau = t0 + t - t * t / (2.0 * ramp);
            m.sample(tau).time_scaled(rate, -1.0 / ramp)
        };
        let h = 1e-5;
        for k in 1..10 {
            let t = ramp * k as f64 / 10.0;
            let (before, now, after) = (at(t - h), at(t), at(t + h));
            let v = (after.position[0] - before.position[0]) / (2.0 * h);
            let a = (after.velocity[0] - before.velocity[0]) / (2.0 * h);
            let j = (after.acceleration[0] - before.acceleration[0]) / (2.0 * h);
            assert!((v - now.velocity[0]).abs() < 1e-7, "v at {t}");
            assert!((a - now.acceleration[0]).abs() < 1e-6, "a at {t}");
            assert!(
                (j - now.jerk[0]).abs() < 1e-4,
                "j at {t}: {j} vs {}",
                now.jerk[0]
            );
        }
    }

    #[test]
    fn acceleration_paces_short_moves_and_a_null_move_lasts_one_period() {
        let limits = limits();
        let mut to = [0.0; AXES];
        to[4] = 0.01;
        let m = Approach::plan([0.0; AXES], to, &limits, 1e-3);
        let want = (SEPTIC_PEAK_ACCELERATION * 0.01 / 0.8).sqrt();
        assert!((m.duration() - want).abs() < 1e-12);
        let still = Approach::plan([0.2; AXES], [0.2; AXES], &limits, 1e-3);
        assert_eq!(still.duration(), 1e-3);
        assert_eq!(still.sample(0.0).position, [0.2; AXES]);
    }
}
