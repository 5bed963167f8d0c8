//! Criterion benchmarks of the model: one RK4 plant step of all eight axes,
//! one controller period of the plant (10 RK4 steps at the default rates),
//! one evaluation of M, C and G of the 6-DOF mechanism (with M alone as the
//! baseline), and one trajectory evaluation.
//!
//! Run: `cargo bench -p hcm-model --bench plant`. The simulation speed
//! factor is the configured step (500 µs at 2 kHz) divided by the time per
//! RK4 step.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use hcm_model::{HcmConfig, HcmDynamics, JointDynamics, Plant, PlantOptions, Trajectory, Vector};

fn plant_step(c: &mut Criterion) {
    let config = HcmConfig::shipped();
    let trajectory = Trajectory::shipped();
    let mut plant = Plant::new(&config, PlantOptions::case2(&config));
    let start = plant.rest_state(&trajectory.eval(0.0).q);
    plant.set_state(start);
    let u = [1.0, -1.0, 1.0, -1.0, 0.5, 0.5, 0.2, 0.2];
    let step = 1.0 / config.plant.plant_rate_hz;
    let period = 1.0 / config.plant.control_rate_hz;
    let mut t = 0.0;
    c.bench_function("plant: one RK4 step, 8 axes", |b| {
        b.iter(|| {
            plant.advance(black_box(&u), t, step);
            t += step;
            if t > 1.0 {
                t = 0.0;
                plant.set_state(start);
            }
        })
    });
    let mut t = 0.0;
    c.bench_function("plant: one 1 ms controller period (10 RK4 steps)", |b| {
        b.iter(|| {
            plant.advance(black_box(&u), t, period);
            t += period;
            if t > 1.0 {
                t = 0.0;
                plant.set_state(start);
            }
        })
    });
}

fn model_terms(c: &mut Criterion) {
    let model = HcmDynamics::from_config(&HcmConfig::shipped());
    let q = Vector::<6>::from_column_slice(&[-0.05, 0.05, -0.04, 0.06, 1.0, 1.1]);
    let qd = Vector::<6>::from_column_slice(&[0.1, -0.1, 0.08, -0.12, 0.5, 0.6]);
    c.bench_function("model: M, C and G of the 6-DOF HCM (terms)", |b| {
        b.iter(|| model.terms(black_box(&q), black_box(&qd)))
    });
    c.bench_function("model: M, C and G through the JointDynamics trait", |b| {
        b.iter(|| {
            let q = black_box(&q);
            let qd = black_box(&qd);
            (
                model.mass_matrix(q),
                model.coriolis_matrix(q, qd),
                model.gravity(q),
            )
        })
    });
    c.bench_function("model: M alone (baseline)", |b| {
        b.iter(|| model.mass_matrix(black_box(&q)))
    });
}

fn trajectory_eval(c: &mut Criterion) {
    let trajectory = Trajectory::shipped();
    c.bench_function("trajectory: eval of all 8 axes with derivatives", |b| {
        b.iter(|| trajectory.eval(black_box(10.3)))
    });
}

criterion_group!(benches, plant_step, model_terms, trajectory_eval);
criterion_main!(benches);
