//! Helpers shared by the integration tests: a seeded generator of random
//! states inside the machine's working range.

use hcm_model::{HcmConfig, Vector};

/// SplitMix64: a tiny, seeded, reproducible generator. Hand-written so the
/// tests need no random-number crate; statistical quality is irrelevant here.
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let unit = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * unit
    }
}

/// A random HCM joint position inside the limit switches (wheels over a full turn and more).
#[allow(dead_code)]
pub fn random_q(rng: &mut SplitMix64, config: &HcmConfig) -> Vector<6> {
    Vector::<6>::from_fn(|k, _| {
        if k < 4 {
            rng.uniform(config.limits.lower[k], config.limits.upper[k])
        } else {
            rng.uniform(-4.0, 4.0)
        }
    })
}

/// A random HCM joint velocity (m/s for sliders, rad/s for wheels).
#[allow(dead_code)]
pub fn random_qd(rng: &mut SplitMix64) -> Vector<6> {
    Vector::<6>::from_fn(|k, _| {
        if k < 4 {
            rng.uniform(-0.5, 0.5)
        } else {
            rng.uniform(-3.0, 3.0)
        }
    })
}
