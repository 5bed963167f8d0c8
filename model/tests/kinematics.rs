//! Kinematics: inverse ∘ forward is the identity, the jet derivatives match
//! finite differences, and the fluid mapping Jᵀ f equals the paper's (J_invᵀ)⁺ f.

mod common;

use common::{random_q, SplitMix64};
use hcm_model::kinematics::SIDE_JOINTS;
use hcm_model::{HcmConfig, LiftGeometry, SidePose, Vector};
use nalgebra::SMatrix;

fn geometry() -> (HcmConfig, LiftGeometry) {
    let config = HcmConfig::shipped();
    let g = LiftGeometry::from_config(&config);
    (config, g)
}

#[test]
fn inverse_of_forward_is_the_identity() {
    let (config, g) = geometry();
    let mut rng = SplitMix64::new(10);
    for _ in 0..1000 {
        let q = random_q(&mut rng, &config);
        let poses = g.forward(&q);
        let back = g
            .inverse(&poses)
            .expect("a joint state inside the limits is reachable");
        assert!((back - q).abs().max() < 1e-12, "q = {q}, back = {back}");
    }
}

#[test]
fn home_pose_has_the_paper_apex_angle() {
    let (config, g) = geometry();
    let [left, right] = g.forward(&Vector::<6>::zeros());
    let s0 = config.home_half_spread();
    // θ = 90°: the links meet at a right angle, so depth equals the half-spread.
    assert!((left.depth - s0).abs() < 1e-12);
    assert!((right.depth - s0).abs() < 1e-12);
    assert!((s0 - 0.495 * std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
}

#[test]
fn unreachable_depths_are_refused() {
    let (_, g) = geometry();
    let pose = SidePose {
        centre: 0.0,
        depth: 0.6,
        turnover: 0.0,
    };
    assert!(g.inverse(&[pose, pose]).is_none());
    assert!(g.sliders_of(0.0, -0.1).is_none());
}

#[test]
fn jet_derivatives_match_finite_differences() {
    let (_, g) = geometry();
    // A smooth test motion: depth(t) = 0.35 + 0.08 sin(2t), centre(t) = 0.02 cos(3t).
    let depth = |t: f64| {
        [
            0.35 + 0.08 * (2.0 * t).sin(),
            0.16 * (2.0 * t).cos(),
            -0.32 * (2.0 * t).sin(),
            -0.64 * (2.0 * t).cos(),
        ]
    };
    let centre = |t: f64| {
        [
            0.02 * (3.0 * t).cos(),
            -0.06 * (3.0 * t).sin(),
            -0.18 * (3.0 * t).cos(),
            0.54 * (3.0 * t).sin(),
        ]
    };
    let h = 1e-4;
    for k in 0..50 {
        let t = 0.1 * k as f64;
        let at = |t: f64| g.sliders_of_jet(&centre(t), &depth(t)).unwrap();
        let (la, lb) = at(t);
        let (la_p, lb_p) = at(t + h);
        let (la_m, lb_m) = at(t - h);
        for (x, xp, xm) in [(la, la_p, la_m), (lb, lb_p, lb_m)] {
            for order in 0..3 {
                let numeric = (xp[order] - xm[order]) / (2.0 * h);
                assert!(
                    (numeric - x[order + 1]).abs() < 1e-6 * (1.0 + x[order + 1].abs()),
                    "derivative {} at t = {t}: analytic {} numeric {numeric}",
                    order + 1,
                    x[order + 1]
                );
            }
        }
    }
}

#[test]
fn fluid_force_mapping_equals_the_pseudo_inverse_form_of_eq_43() {
    let (config, g) = geometry();
    let mut rng = SplitMix64::new(11);
    for _ in 0..200 {
        let q = random_q(&mut rng, &config);
        // J_inv: ∂q/∂(z_left, z_right) at fixed centre and turnover, by
        // differentiating the inverse kinematics numerically (test only).
        let poses = g.forward(&q);
        let mut j_inv = SMatrix::<f64, 6, 2>::zeros();
        let eps = 1e-7;
        for side in 0..2 {
            let mut plus = poses;
            let mut minus = poses;
            plus[side].depth -= eps; // z = −depth
            minus[side].depth += eps;
            let column = (g.inverse(&plus).unwrap() - g.inverse(&minus).unwrap()) / (2.0 * eps);
            j_inv.set_column(side, &column);
        }
        let pinv = j_inv.transpose().pseudo_inverse(1e-12).unwrap();
        let f = [37.0, -80.0];
        let expected = pinv * nalgebra::Vector2::new(f[0], f[1]);
        let actual = g.fluid_joint_force(&q, &f);
        assert!(
            (actual - expected).abs().max() < 1e-5 * expected.abs().max(),
            "Jᵀf = {actual}, (J_invᵀ)⁺f = {expected}"
        );
        // It acts on the sliders only, and does the same work: fᵀ ż = τᵀ q̇.
        for (_, _, wheel) in SIDE_JOINTS {
            assert_eq!(actual[wheel], 0.0);
        }
    }
}
