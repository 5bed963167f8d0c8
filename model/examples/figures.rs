//! Prints the derived figures quoted in docs/model.md (reflected inertias,
//! electrical damping, tie-mode frequencies, holding currents, speed limits).
//!
//! Run: `cargo run -p hcm-model --example figures`.

use hcm_model::{
    HcmConfig, HcmDynamics, JointDynamics, Matrix, Trajectory, TravelAxis, Vector, AXIS_NAMES,
};

fn main() {
    let config = HcmConfig::shipped();
    let model = HcmDynamics::from_config(&config);
    let q = Trajectory::shipped()
        .eval(10.0)
        .q
        .fixed_rows::<6>(0)
        .into_owned();
    let m = model.mass_matrix(&q);
    // Stiffness ∂G/∂q by central differences (a development figure only).
    let mut k = Matrix::<6>::zeros();
    for j in 0..6 {
        let mut e = Vector::<6>::zeros();
        e[j] = 1e-6;
        k.set_column(
            j,
            &((model.gravity(&(q + e)) - model.gravity(&(q - e))) / 2e-6),
        );
    }
    let l_inv = m
        .cholesky()
        .expect("M is positive definite")
        .l()
        .try_inverse()
        .expect("L is invertible");
    let modes = (l_inv * k * l_inv.transpose()).symmetric_eigen();
    let mut hz: Vec<f64> = modes
        .eigenvalues
        .iter()
        .map(|v| v.signum() * v.abs().sqrt() / std::f64::consts::TAU)
        .collect();
    hz.sort_by(f64::total_cmp);
    println!("at the immersed pose q = {:.4?}", q.as_slice());
    println!("M diagonal: {:.4?}", m.diagonal().as_slice());
    println!("modes of the linearised mechanism (Hz, negative = unstable): {hz:.3?}");
    let motors = model.motors();
    for j in [0, 4] {
        let damping = motors.torque_gain[j] * motors.back_emf[j] / motors.resistance[j];
        println!(
            "{}: n·Kt = {:.2}, n·KE = {:.3}, electrical damping n²·Kt·KE/R = {:.1}, mechanical time constant M/damping = {:.2} ms, L/R = {:.2} ms",
            AXIS_NAMES[j],
            motors.torque_gain[j],
            motors.back_emf[j],
            damping,
            m[(j, j)] / damping * 1e3,
            motors.inductance[j] / motors.resistance[j] * 1e3
        );
        println!(
            "{}: no-load speed at {} V: {:.3} per s",
            AXIS_NAMES[j],
            config.drive.voltage_limit,
            config.drive.voltage_limit / motors.back_emf[j]
        );
    }
    let g = model.gravity(&Vector::<6>::zeros());
    println!(
        "holding force at home: {:.3?} -> currents {:.4?} A",
        g.as_slice(),
        g.component_div(&motors.torque_gain).as_slice()
    );
    for side in 0..2 {
        let t = TravelAxis::from_config(&config, side);
        let mt = t.motors();
        println!(
            "travel{}: effective mass {:.2} kg, n·Kt = {:.2} N/A, electrical damping {:.0} N·s/m",
            side + 1,
            t.effective_mass(),
            mt.torque_gain[0],
            mt.torque_gain[0] * mt.back_emf[0] / mt.resistance[0]
        );
    }
    let trajectory = Trajectory::shipped();
    let mut peak_v = [0.0_f64; 8];
    let mut peak_a = [0.0_f64; 8];
    for n in 0..=22_000 {
        let d = trajectory.eval(n as f64 * 1e-3);
        for k in 0..8 {
            peak_v[k] = peak_v[k].max(d.qd[k].abs());
            peak_a[k] = peak_a[k].max(d.qdd[k].abs());
        }
    }
    println!("trajectory peak |q̇| per axis: {peak_v:.4?}");
    println!("trajectory peak |q̈| per axis: {peak_a:.4?}");
}
