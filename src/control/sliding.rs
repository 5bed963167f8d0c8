//! The sliding-mode pieces: the switching function (the paper's `sgn` or a
//! boundary layer) and one discrete step of the adaptive law for `δ̂`.

use super::gains::{Adaptation, Switching};

/// The switching function applied to one component of `s`.
pub fn switch(switching: Switching, s: f64) -> f64 {
    match switching {
        Switching::Sign => {
            if s > 0.0 {
                1.0
            } else if s < 0.0 {
                -1.0
            } else {
                0.0
            }
        }
        Switching::Saturation { width } => (s / width).clamp(-1.0, 1.0),
        Switching::Tanh { width } => (s / width).tanh(),
    }
}

/// `δ̂` after one period `dt` of the adaptive law with rate `lambda`, given
/// the sliding variable `s` of the joint.
pub fn adapt(adaptation: Adaptation, lambda: f64, delta: f64, s: f64, dt: f64) -> f64 {
    match adaptation {
        Adaptation::Paper => delta + dt * lambda * s.abs(),
        Adaptation::SigmaModification { sigma } => {
            // Exact step of δ̇ = λ(|s| − σ δ) with |s| held over the period:
            // stable for any λσ·dt, and never negative.
            let decay = (-lambda * sigma * dt).exp();
            delta * decay + (1.0 - decay) * s.abs() / sigma
        }
        Adaptation::Projection { max } => (delta + dt * lambda * s.abs()).clamp(0.0, max),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boundary_layers_match_sign_outside_and_are_linear_inside() {
        assert_eq!(switch(Switching::Sign, -3.0), -1.0);
        assert_eq!(switch(Switching::Sign, 0.0), 0.0);
        let sat = Switching::Saturation { width: 0.1 };
        assert_eq!(switch(sat, 0.5), 1.0);
        assert!((switch(sat, 0.05) - 0.5).abs() < 1e-12);
        let tanh = Switching::Tanh { width: 0.1 };
        assert!((switch(tanh, 1.0) - 1.0).abs() < 1e-8);
        assert!((switch(tanh, 0.001) - 0.01).abs() < 1e-5);
    }

    #[test]
    fn sigma_modification_is_bounded_and_paper_law_grows() {
        let sigma = Adaptation::SigmaModification { sigma: 0.5 };
        let (mut paper, mut leaky) = (0.0, 0.0);
        for _ in 0..100_000 {
            paper = adapt(Adaptation::Paper, 5.0, paper, 0.2, 1e-3);
            leaky = adapt(sigma, 5.0, leaky, 0.2, 1e-3);
        }
        assert!((paper - 100.0).abs() < 1e-6);
        // Steady state |s|/σ.
        assert!((leaky - 0.4).abs() < 1e-9);
        let projected = adapt(Adaptation::Projection { max: 2.0 }, 5.0, 1.99, 10.0, 1e-3);
        assert_eq!(projected, 2.0);
    }
}
