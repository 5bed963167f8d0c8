//! A counting global allocator (per thread) proves that a controller step and an
//! estimator update allocate nothing (they run in the real-time thread).

mod common;
#[path = "support/counting_alloc.rs"]
mod counting_alloc;

use common::{Pendulum, TwoLink};
use hcm_gateway::control::gains::{paper_hcm, single_joint, Law};
use hcm_gateway::control::{
    AlphaDot, BacksteppingController, Controller, ControllerConfig, ControllerGains, Desired,
    EstimatorConfig, PerJoint, ResistiveTerm, StateEstimator,
};
use hcm_gateway::simulate::AxisControllers;
use hcm_model::{HcmConfig, HcmDynamics, JointDynamics, Trajectory, TravelAxis, Vector};

/// Steps `controller` and an estimator 200 times along a moving trajectory
/// and returns how many allocations happened meanwhile.
fn allocations_in_steps<D: JointDynamics<N>, const N: usize>(
    mut controller: BacksteppingController<D, N>,
) -> usize {
    let mut estimator = StateEstimator::<N>::new(EstimatorConfig::default());
    let mut checksum = 0.0;
    let allocations = counting_alloc::allocations_in(|| {
        for k in 0..200 {
            let t = k as f64 * 1e-3;
            let position = Vector::<N>::repeat(0.2 * t.sin());
            let measured = estimator.update(&position, &Vector::<N>::repeat(0.5), 1e-3);
            let desired = Desired {
                position: Vector::repeat(0.21 * t.sin()),
                velocity: Vector::repeat(0.21 * t.cos()),
                acceleration: Vector::repeat(-0.21 * t.sin()),
                jerk: Vector::repeat(-0.21 * t.cos()),
            };
            let out = controller.step(&measured, &desired, 1e-3);
            checksum += out.voltage.sum();
        }
    });
    assert!(checksum.is_finite());
    allocations
}

fn two(gains: ControllerGains<1>) -> ControllerGains<2> {
    // Reuse the 1-DOF gains on both joints through a serde round trip of the
    // per-joint arrays (done before counting starts).
    let value = serde_json::to_value(gains).unwrap();
    serde_json::from_value(double_arrays(value)).unwrap()
}

fn double_arrays(value: serde_json::Value) -> serde_json::Value {
    use serde_json::Value;
    match value {
        Value::Array(a) if a.len() == 1 => Value::Array(vec![a[0].clone(), a[0].clone()]),
        Value::Object(o) => {
            Value::Object(o.into_iter().map(|(k, v)| (k, double_arrays(v))).collect())
        }
        other => other,
    }
}

#[test]
fn controller_steps_allocate_nothing() {
    for law in Law::ALL {
        let one = single_joint(&paper_hcm(law), 4);
        for alpha_dot in [
            AlphaDot::Model { step: 1e-4 },
            AlphaDot::CommandFilter {
                bandwidth: 300.0,
                damping: 0.9,
            },
        ] {
            let mut config = ControllerConfig::new(one, PerJoint::splat(50.0));
            config.alpha_dot = alpha_dot;
            let pendulum =
                BacksteppingController::new(Pendulum::wheel_driven(1.0), config).unwrap();
            assert_eq!(
                allocations_in_steps(pendulum),
                0,
                "{law:?} 1-DOF {alpha_dot:?}"
            );

            let mut config2 = ControllerConfig::new(two(one), PerJoint::splat(50.0));
            config2.alpha_dot = alpha_dot;
            let arm = BacksteppingController::new(TwoLink::new(1.0), config2).unwrap();
            assert_eq!(allocations_in_steps(arm), 0, "{law:?} 2-DOF {alpha_dot:?}");
        }
    }
}

#[test]
fn hcm_and_travel_controllers_allocate_nothing() {
    let config = HcmConfig::shipped();
    let trajectory = Trajectory::shipped_for(&config);
    for law in Law::ALL {
        let gains = paper_hcm(law);
        let model = HcmDynamics::from_config(&config);
        let six = BacksteppingController::new(
            model,
            ControllerConfig::new(gains, PerJoint::splat(100.0)),
        )
        .unwrap();
        assert_eq!(allocations_in_steps(six), 0, "{law:?} 6-DOF HCM");

        let mut all = AxisControllers::paper(
            law,
            HcmDynamics::from_config(&config),
            [
                TravelAxis::from_config(&config, 0),
                TravelAxis::from_config(&config, 1),
            ],
            100.0,
            ResistiveTerm::default(),
        )
        .unwrap();
        let samples: Vec<_> = (0..100)
            .map(|k| trajectory.eval(6.0 + k as f64 * 1e-3))
            .collect();
        // Without a link delay, and with one that ABSMC+NDO2 predicts the
        // state across (its shipped `output_delay_periods = "link"`).
        for link_delay in [0.0, 1.25] {
            all.set_link_output_delay(link_delay).unwrap();
            let mut estimator = StateEstimator::<8>::new(EstimatorConfig::default());
            let allocations = counting_alloc::allocations_in(|| {
                for desired in &samples {
                    let measured = estimator.update(&desired.q, &Vector::<8>::repeat(0.3), 1e-3);
                    let (u, _, _) = all.step(&measured, desired, 1e-3);
                    all.applied(&u);
                }
            });
            assert_eq!(
                allocations, 0,
                "{law:?} eight axes, link delay {link_delay}"
            );
        }
    }
}

#[test]
fn the_counter_sees_allocations() {
    counting_alloc::assert_counter_works();
}
