//! Chattering measured on a recorded control signal: its total variation
//! per second and the RMS of its content above a cut-off frequency.
//!
//! The high-frequency part is found through Parseval's theorem: the energy of
//! the DFT bins at or below the cut-off (computed bin by bin with the Goertzel
//! recursion, `O(n)` per bin, no FFT dependency needed for the few hundred
//! bins involved) is subtracted from the total. The record is first detrended
//! by the straight line through its end points, so the jump between its end
//! and its start — a rectangular window's leakage — does not count as
//! high-frequency content.

use serde::Serialize;

/// Chattering figures of one signal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Chattering {
    /// `Σ|u[k+1] − u[k]|` divided by the record's duration (units of u per s).
    pub total_variation_per_second: f64,
    /// RMS of the part of the signal above the cut-off (units of u).
    pub rms_above_cutoff: f64,
}

/// Measures a signal sampled every `dt` seconds, with a cut-off `cutoff_hz`.
pub fn measure(signal: &[f64], dt: f64, cutoff_hz: f64) -> Chattering {
    let n = signal.len();
    if n < 2 || dt.is_nan() || dt <= 0.0 {
        return Chattering {
            total_variation_per_second: 0.0,
            rms_above_cutoff: 0.0,
        };
    }
    let duration = (n - 1) as f64 * dt;
    let variation: f64 = signal.windows(2).map(|w| (w[1] - w[0]).abs()).sum();

    let (first, last) = (signal[0], signal[n - 1]);
    let slope = (last - first) / (n - 1) as f64;
    let detrended: Vec<f64> = signal
        .iter()
        .enumerate()
        .map(|(k, x)| x - first - slope * k as f64)
        .collect();
    let total: f64 = detrended.iter().map(|x| x * x).sum();

    // Bins 0..=K lie at or below the cut-off; bins n−K..n mirror them.
    let resolution = 1.0 / (n as f64 * dt);
    let highest = ((cutoff_hz / resolution).floor() as usize).min(n / 2);
    // Eight bins at a time: independent recurrences the CPU overlaps.
    const LANES: usize = 8;
    let mut low = 0.0;
    let mut first_bin = 0;
    while first_bin <= highest {
        let mut coefficient = [0.0; LANES];
        for (lane, c) in coefficient.iter_mut().enumerate() {
            let omega = 2.0 * std::f64::consts::PI * (first_bin + lane) as f64 / n as f64;
            *c = 2.0 * omega.cos();
        }
        let (mut s1, mut s2) = ([0.0; LANES], [0.0; LANES]);
        for x in &detrended {
            for lane in 0..LANES {
                let s0 = x + coefficient[lane] * s1[lane] - s2[lane];
                s2[lane] = s1[lane];
                s1[lane] = s0;
            }
        }
        for lane in 0..LANES {
            let bin = first_bin + lane;
            if bin > highest {
                break;
            }
            let power =
                s1[lane] * s1[lane] + s2[lane] * s2[lane] - coefficient[lane] * s1[lane] * s2[lane];
            let mirrored = bin != 0 && !(n % 2 == 0 && bin == n / 2);
            low += if mirrored { 2.0 * power } else { power };
        }
        first_bin += LANES;
    }
    let high = (total - low / n as f64).max(0.0);
    Chattering {
        total_variation_per_second: variation / duration,
        rms_above_cutoff: (high / n as f64).sqrt(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separates_a_slow_ramp_from_a_fast_tone() {
        let dt = 1e-3;
        let slow: Vec<f64> = (0..4000)
            .map(|k| {
                let t = k as f64 * dt;
                3.0 * t + (2.0 * std::f64::consts::PI * 5.0 * t).sin()
            })
            .collect();
        let quiet = measure(&slow, dt, 50.0);
        assert!(quiet.rms_above_cutoff < 1e-3, "{quiet:?}");

        let noisy: Vec<f64> = slow
            .iter()
            .enumerate()
            .map(|(k, x)| x + 0.5 * (2.0 * std::f64::consts::PI * 200.0 * k as f64 * dt).sin())
            .collect();
        let loud = measure(&noisy, dt, 50.0);
        // A sine of amplitude 0.5 has RMS 0.5/√2.
        assert!(
            (loud.rms_above_cutoff - 0.5 / 2f64.sqrt()).abs() < 5e-3,
            "{loud:?}"
        );
        // ∫|3 + 10π cos(10πt)| dt per second ≈ 20.1 for the slow part; the
        // fast tone (4·0.5·200 = 400 per second, a little less sampled at
        // 5 points a period) dominates the noisy one.
        assert!(
            (quiet.total_variation_per_second - 20.1).abs() < 0.2,
            "{quiet:?}"
        );
        let fast = loud.total_variation_per_second;
        assert!((370.0..430.0).contains(&fast), "{loud:?}");
    }
}
