//! Lockstep speed in simulated seconds per second, by wall clock and by
//! this thread's CPU time (the machine is shared, so wall time includes
//! waiting for a core): the full simulated UMAC (8-axis plant, registers,
//! motors, a watchdog PLC) at a 10 kHz servo step, and in the same run the
//! bare hcm-model plant advancing the same steps (the baseline).
//!
//! `cargo run --release -p sim-umac --example lockstep_rate -- [simulated_seconds]`

#[path = "../benches/common/workload.rs"]
mod workload;

use hcm_model::{Plant, PlantOptions};
use std::time::Instant;

fn thread_cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn measure(label: &str, sim_seconds: f64, mut run: impl FnMut()) -> (f64, f64) {
    let wall = Instant::now();
    let cpu = thread_cpu_seconds();
    run();
    let cpu = thread_cpu_seconds() - cpu;
    let wall = wall.elapsed().as_secs_f64();
    println!(
        "{label}: {sim_seconds} s simulated in {wall:.3} s wall ({:.1}x), {cpu:.3} s CPU ({:.1}x)",
        sim_seconds / wall,
        sim_seconds / cpu
    );
    (sim_seconds / wall, sim_seconds / cpu)
}

fn main() {
    let sim_seconds: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(5.0);
    let cycles = (sim_seconds * 10_000.0).round() as u64;
    let (config, mut m) = workload::machine_10khz();
    let (sim_wall, sim_cpu) = measure("sim-umac lockstep 10 kHz", sim_seconds, || m.step(cycles));
    let mut plant = Plant::new(&config.hcm, PlantOptions::from_config(&config.hcm));
    let u = workload::BASELINE_VOLTS;
    let (base_wall, base_cpu) = measure("baseline: bare plant, 10 kHz RK4", sim_seconds, || {
        for k in 0..cycles {
            plant.advance(&u, k as f64 * 1e-4, 1e-4);
        }
    });
    println!(
        "sim-umac / bare plant speed: {:.2} (wall), {:.2} (CPU)",
        sim_wall / base_wall,
        sim_cpu / base_cpu
    );
}
