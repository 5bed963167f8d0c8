//! Axis ranges, tick positions and tick labels: steps of 1, 2 or 5 × 10^k,
//! labels with exactly the decimals the step needs, scientific notation
//! only for magnitudes a fixed-point label would make unreadable.

use plotters::coord::ranged1d::Ranged;
use plotters::coord::types::RangedCoordf64;

/// The data's extent padded by `pad` (a fraction of the span) on each side;
/// a flat or empty extent gets a small symmetric range around it.
pub fn padded_range(min: f64, max: f64, pad: f64) -> (f64, f64) {
    if !(min.is_finite() && max.is_finite()) || min > max {
        return (-1.0, 1.0);
    }
    let span = max - min;
    if span <= f64::EPSILON * max.abs().max(min.abs()).max(1e-300) {
        let half = if min == 0.0 { 1.0 } else { min.abs() * 0.1 };
        return (min - half, max + half);
    }
    (min - pad * span, max + pad * span)
}

/// The tick positions plotters draws for `[lo, hi]` with at most
/// `max_ticks` labels (its steps are 1, 2 or 5 × 10^k), and their step.
pub fn ticks(lo: f64, hi: f64, max_ticks: usize) -> (Vec<f64>, f64) {
    let positions = RangedCoordf64::from(lo..hi).key_points(max_ticks);
    let step = positions
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::INFINITY, f64::min);
    let step = if step.is_finite() && step > 0.0 {
        step
    } else {
        (hi - lo).abs().max(f64::MIN_POSITIVE)
    };
    (positions, step)
}

/// A label formatter for ticks `step` apart on an axis reaching `magnitude`:
/// fixed point with the decimals of the step, or `1.5e-6` style when the
/// magnitude is below 10⁻³ or at least 10⁵.
pub fn label_format(step: f64, magnitude: f64) -> impl Fn(&f64) -> String {
    let scientific = magnitude > 0.0 && !(1e-3..1e5).contains(&magnitude);
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    move |value: &f64| {
        let value = if value.abs() < step * 1e-6 {
            0.0
        } else {
            *value
        };
        if scientific {
            if value == 0.0 {
                "0".into()
            } else {
                format!("{value:.1e}")
            }
        } else {
            format!("{value:.decimals$}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_are_1_2_5_and_labels_have_the_steps_decimals() {
        let (positions, step) = ticks(-0.37, 0.52, 8);
        assert_eq!(step, 0.2);
        assert_eq!(positions.len(), 4);
        let format = label_format(step, 0.52);
        let labels: Vec<String> = positions.iter().map(format).collect();
        assert_eq!(labels, ["-0.2", "0.0", "0.2", "0.4"]);
        let (_, step) = ticks(0.0, 22.0, 12);
        assert_eq!(step, 2.0);
        assert_eq!(label_format(step, 22.0)(&4.0), "4");
        let (_, step) = ticks(-0.003, 0.004, 8);
        assert_eq!(step, 0.001);
        assert_eq!(label_format(step, 0.004)(&0.002), "0.002");
        assert_eq!(label_format(1e-6, 4e-6)(&2e-6), "2.0e-6");
    }

    #[test]
    fn flat_and_empty_ranges_get_a_span() {
        assert_eq!(padded_range(0.0, 0.0, 0.05), (-1.0, 1.0));
        assert_eq!(
            padded_range(f64::INFINITY, f64::NEG_INFINITY, 0.05),
            (-1.0, 1.0)
        );
        let (lo, hi) = padded_range(2.0, 2.0, 0.05);
        assert!(lo < 2.0 && hi > 2.0);
        assert_eq!(padded_range(0.0, 10.0, 0.1), (-1.0, 11.0));
    }
}
