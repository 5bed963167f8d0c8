//! Criterion benchmarks of the control path: one 6-DOF ABSMC+NDO step on the
//! HCM model (with BC as the baseline in the same run), one estimator update,
//! and the wall time of a whole case-2 closed loop at the default rates.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use hcm_gateway::control::gains::{paper_hcm, Law};
use hcm_gateway::control::{
    BacksteppingController, Controller, ControllerConfig, Desired, EstimatorConfig, Measurement,
    PerJoint, StateEstimator,
};
use hcm_gateway::simulate::{self, Case, RunOptions};
use hcm_model::{HcmConfig, HcmDynamics, Trajectory, Vector};

fn hcm_controller(law: Law) -> BacksteppingController<HcmDynamics, 6> {
    let config = HcmConfig::shipped();
    let model = HcmDynamics::from_config(&config);
    let controller_config =
        ControllerConfig::new(paper_hcm(law), PerJoint::splat(config.drive.voltage_limit));
    BacksteppingController::new(model, controller_config).expect("the paper's gains are valid")
}

fn controller_step(c: &mut Criterion) {
    let config = HcmConfig::shipped();
    let trajectory = Trajectory::shipped_for(&config);
    let sample = trajectory.eval(9.0);
    let desired = Desired {
        position: sample.q.fixed_rows::<6>(0).into_owned(),
        velocity: sample.qd.fixed_rows::<6>(0).into_owned(),
        acceleration: sample.qdd.fixed_rows::<6>(0).into_owned(),
        jerk: sample.qddd.fixed_rows::<6>(0).into_owned(),
    };
    let measured = Measurement {
        position: desired.position + Vector::<6>::repeat(1e-5),
        velocity: desired.velocity,
        current: Vector::<6>::repeat(0.8),
    };
    let mut group = c.benchmark_group("controller_step_6dof");
    for law in [Law::Bc, Law::Absmc, Law::AbsmcNdo, Law::AbsmcNdo2] {
        let mut controller = hcm_controller(law);
        group.bench_function(law.name(), |b| {
            b.iter(|| controller.step(black_box(&measured), black_box(&desired), 1e-3))
        });
    }
    group.finish();

    let mut estimator = StateEstimator::<8>::new(EstimatorConfig::default());
    let mut k = 0u64;
    c.bench_function("estimator_update_8_axes", |b| {
        b.iter(|| {
            k += 1;
            let q = Vector::<8>::repeat(k as f64 * 1e-6);
            estimator.update(black_box(&q), black_box(&Vector::<8>::zeros()), 1e-3)
        })
    });
}

fn closed_loop(c: &mut Criterion) {
    let config = HcmConfig::shipped();
    let trajectory = Trajectory::shipped_for(&config);
    let mut group = c.benchmark_group("closed_loop_case2");
    group.sample_size(10);
    group.bench_function("absmc_ndo_full_trajectory", |b| {
        b.iter(|| {
            let options = RunOptions::new(Case::Two, Law::AbsmcNdo);
            simulate::run(&config, &trajectory, &options).expect("runs")
        })
    });
    group.finish();
}

// No plots: criterion's plotting backend needs system fonts and panics
// without them (a fresh machine has none); the numbers are what we report.
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = controller_step, closed_loop
}
criterion_main!(benches);
