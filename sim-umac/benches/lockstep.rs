//! Lockstep speed of the full simulated UMAC (8-axis plant, registers,
//! motors, a watchdog PLC) at a 10 kHz servo step, against the bare
//! hcm-model plant advancing the same 1000 steps (the baseline).
//!
//! Simulated seconds per wall second = 0.1 s / (time per 1000 cycles).

#[path = "common/workload.rs"]
mod workload;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use hcm_model::{Plant, PlantOptions};
use std::hint::black_box;

fn lockstep(c: &mut Criterion) {
    let mut group = c.benchmark_group("lockstep_10khz");
    group.throughput(Throughput::Elements(1000));
    let (config, mut m) = workload::machine_10khz();
    assert!((m.servo_period() - 1e-4).abs() < 1e-9);
    group.bench_function("sim_umac_1000_servo_cycles", |b| {
        b.iter(|| {
            m.step(1000);
            black_box(m.controller.core.mem.encoder(1));
        })
    });
    let mut plant = Plant::new(&config.hcm, PlantOptions::from_config(&config.hcm));
    let mut t = 0.0;
    group.bench_function("baseline_plant_1000_rk4_steps", |b| {
        b.iter(|| {
            for _ in 0..1000 {
                plant.advance(black_box(&workload::BASELINE_VOLTS), t, 1e-4);
                t += 1e-4;
            }
            black_box(plant.state().q[0]);
        })
    });
    group.finish();
}

criterion_group!(benches, lockstep);
criterion_main!(benches);
