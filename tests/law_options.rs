//! Every option of the law (α̇2 from the model or a command filter, sgn or a
//! boundary layer, the paper's adaptation or σ-modification/projection, the
//! resistive term, the hold compensation) tracks a moving trajectory on a
//! two-link arm whose true masses are 10 % above the model's, under matched
//! and mismatched disturbances, with quantised sensors.

mod common;

use common::{TestPlant, TwoLink};
use hcm_gateway::control::gains::{absmc_ndo_paper, ndo_paper};
use hcm_gateway::control::{
    AbsmcNdoGains, Adaptation, AlphaDot, BacksteppingController, Controller, ControllerConfig,
    ControllerGains, Desired, EstimatorConfig, NdoGains, PerJoint, ResistiveTerm, SlidingGains,
    StateEstimator, Switching,
};
use hcm_model::Vector;

const DT: f64 = 1e-3;

fn d1(t: f64) -> Vector<2> {
    Vector::<2>::new(2.0 * (std::f64::consts::PI * t).cos(), 1.0)
}

fn d2(t: f64) -> Vector<2> {
    Vector::<2>::repeat(0.5 * (std::f64::consts::PI * t).cos())
}

fn pick(v: &PerJoint<6>) -> PerJoint<2> {
    PerJoint::from_array([v.0[4], v.0[5]])
}

fn gains(switching: Switching, adaptation: Adaptation) -> ControllerGains<2> {
    let g = absmc_ndo_paper();
    let n = ndo_paper();
    ControllerGains::AbsmcNdo(AbsmcNdoGains {
        sliding: SlidingGains {
            c1: pick(&g.c1),
            c2: pick(&g.c2),
            k: pick(&g.k),
            h: pick(&g.h),
            lambda: g.lambda,
            delta_initial: 0.0,
            switching,
            adaptation,
        },
        observer: NdoGains {
            p2: pick(&n.p2),
            p3: pick(&n.p3),
        },
    })
}

/// Runs 4 s of a slow two-joint swing; returns the RMSE over the last 2 s.
fn track(config: ControllerConfig<2>) -> f64 {
    let desired_at = |t: f64| {
        let w = 1.5;
        let a = Vector::<2>::new(0.4, -0.3);
        Desired {
            position: Vector::<2>::new(0.2, -0.5) + a * (w * t).sin(),
            velocity: a * (w * (w * t).cos()),
            acceleration: a * (-w * w * (w * t).sin()),
            jerk: a * (-w * w * w * (w * t).cos()),
        }
    };
    let start = desired_at(0.0);
    let mut plant = TestPlant::at_rest(TwoLink::new(1.1), start.position, d1, d2);
    let mut controller = BacksteppingController::new(TwoLink::new(1.0), config).unwrap();
    let mut estimator = StateEstimator::<2>::new(EstimatorConfig::default());
    let (step, amp) = (2.5e-6, 10.0 / 32767.0);
    let (mut sum, mut count) = (0.0, 0);
    for k in 0..4000 {
        let t = k as f64 * DT;
        let q = plant.state.q.map(|x| (x / step).round() * step);
        let i = plant.state.i.map(|x| (x / amp).round() * amp);
        let measured = estimator.update(&q, &i, DT);
        let desired = desired_at(t);
        if t >= 2.0 {
            sum += (plant.state.q - desired.position).norm_squared();
            count += 1;
        }
        let out = controller.step(&measured, &desired, DT);
        plant.advance(&out.voltage, t, DT);
    }
    (sum / count as f64).sqrt()
}

#[test]
fn every_option_of_the_law_tracks() {
    let base = ControllerConfig::new(
        gains(Switching::Sign, Adaptation::Paper),
        PerJoint::splat(60.0),
    );
    let reference = track(base);
    assert!(reference < 2e-3, "paper options: RMSE {reference}");
    let variants = [
        (
            "command filter",
            ControllerConfig {
                alpha_dot: AlphaDot::CommandFilter {
                    bandwidth: 200.0,
                    damping: 0.9,
                },
                ..base
            },
        ),
        (
            "saturation",
            ControllerConfig::new(
                gains(Switching::Saturation { width: 0.05 }, Adaptation::Paper),
                PerJoint::splat(60.0),
            ),
        ),
        (
            "tanh",
            ControllerConfig::new(
                gains(Switching::Tanh { width: 0.05 }, Adaptation::Paper),
                PerJoint::splat(60.0),
            ),
        ),
        (
            "σ-modification",
            ControllerConfig::new(
                gains(
                    Switching::Sign,
                    Adaptation::SigmaModification { sigma: 0.1 },
                ),
                PerJoint::splat(60.0),
            ),
        ),
        (
            "projection",
            ControllerConfig::new(
                gains(Switching::Sign, Adaptation::Projection { max: 5.0 }),
                PerJoint::splat(60.0),
            ),
        ),
        (
            "paper resistive term",
            ControllerConfig {
                resistive_term: ResistiveTerm::Paper,
                ..base
            },
        ),
        (
            "no hold compensation",
            ControllerConfig {
                hold_compensation: false,
                ..base
            },
        ),
    ];
    for (name, config) in variants {
        let rmse = track(config);
        assert!(
            rmse < 3.0 * reference.max(1e-4),
            "{name}: RMSE {rmse} vs {reference} with the paper's options"
        );
    }
}

#[test]
fn the_observer_matters_on_the_arm() {
    let with = ControllerConfig::new(
        gains(Switching::Sign, Adaptation::Paper),
        PerJoint::splat(60.0),
    );
    let sliding = match with.gains {
        ControllerGains::AbsmcNdo(g) => g.sliding,
        _ => unreachable!(),
    };
    let without = ControllerConfig::new(ControllerGains::Absmc(sliding), PerJoint::splat(60.0));
    let (a, b) = (track(with), track(without));
    assert!(b > 4.0 * a, "ABSMC {b} vs ABSMC+NDO {a}");
}
