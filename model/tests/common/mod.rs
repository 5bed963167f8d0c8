//! Helpers shared by the integration tests: a seeded generator of random
//! states inside the machine's working range.

pub use hcm_model::seeded::SplitMix64;
use hcm_model::{HcmConfig, Vector};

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
