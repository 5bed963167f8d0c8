//! Closed-loop tests of the observer and the voltage clamp on small test
//! mechanisms (a two-link arm and a pendulum), independent of the HCM model.

mod common;

use common::{Pendulum, TestPlant, TwoLink};
use hcm_gateway::control::gains::{absmc_ndo_paper, Law};
use hcm_gateway::control::{
    AbsmcNdoGains, BacksteppingController, Controller, ControllerConfig, ControllerGains, Desired,
    NdoGains, PerJoint, SlidingGains,
};
use hcm_model::Vector;

const DT: f64 = 1e-3;
const ON_AT: f64 = 0.05;
const D1: [f64; 2] = [3.0, -2.0];
const D2: [f64; 2] = [1.5, -1.0];

fn d1_step(t: f64) -> Vector<2> {
    if t >= ON_AT {
        Vector::<2>::from(D1)
    } else {
        Vector::zeros()
    }
}

fn d2_step(t: f64) -> Vector<2> {
    if t >= ON_AT {
        Vector::<2>::from(D2)
    } else {
        Vector::zeros()
    }
}

fn two_joint(g: &PerJoint<6>) -> PerJoint<2> {
    PerJoint::from_array([g.0[0], g.0[4]])
}

fn sliding_two() -> SlidingGains<2> {
    let g = absmc_ndo_paper();
    SlidingGains {
        c1: two_joint(&g.c1),
        c2: two_joint(&g.c2),
        k: two_joint(&g.k),
        h: two_joint(&g.h),
        lambda: g.lambda,
        delta_initial: g.delta_initial,
        switching: g.switching,
        adaptation: g.adaptation,
    }
}

/// The observer's estimates at one cycle.
struct Sample {
    t: f64,
    d1: Vector<2>,
    d2: Vector<2>,
}

/// Picks one estimate out of a sample.
type Pick = fn(&Sample) -> f64;

/// Runs ABSMC+NDO holding the arm still while a constant disturbance steps
/// on at `ON_AT`; returns the estimates per cycle.
fn hold_with_observer(p2: [f64; 2], p3: [f64; 2]) -> Vec<Sample> {
    let arm = TwoLink::new(1.0);
    let q0 = Vector::<2>::new(0.3, -0.6);
    let mut plant = TestPlant::at_rest(arm.clone(), q0, d1_step, d2_step);
    let gains = ControllerGains::AbsmcNdo(AbsmcNdoGains {
        sliding: sliding_two(),
        observer: NdoGains {
            p2: PerJoint::from_array(p2),
            p3: PerJoint::from_array(p3),
        },
    });
    let config = ControllerConfig::new(gains, PerJoint::splat(100.0));
    let mut controller = BacksteppingController::new(arm, config).unwrap();
    let desired = Desired::hold(q0);
    let mut log = Vec::new();
    for k in 0..400 {
        let t = k as f64 * DT;
        let out = controller.step(&plant.exact(), &desired, DT);
        log.push(Sample {
            t,
            d1: out.diagnostics.d1_hat,
            d2: out.diagnostics.d2_hat,
        });
        plant.advance(&out.voltage, t, DT);
    }
    log
}

/// The time after the switch-on from which the estimate stays within 1 %.
fn settled_at(log: &[Sample], pick: Pick, truth: f64) -> f64 {
    let last_bad = log
        .iter()
        .rposition(|e| (pick(e) - truth).abs() > 0.01 * truth.abs())
        .expect("the estimate starts at zero, more than 1 % off");
    log[last_bad + 1].t - ON_AT
}

#[test]
fn ndo_recovers_a_constant_disturbance_to_one_percent_in_the_time_its_gains_set() {
    let paper = hold_with_observer([600.0, 400.0], [150.0, 120.0]);
    let slow = hold_with_observer([150.0, 100.0], [37.5, 30.0]);
    let channels: [(Pick, f64, f64); 4] = [
        (|e| e.d1[0], D1[0], 600.0),
        (|e| e.d1[1], D1[1], 400.0),
        (|e| e.d2[0], D2[0], 150.0),
        (|e| e.d2[1], D2[1], 120.0),
    ];
    for (pick, truth, p) in channels {
        // e^{−p t} = 1 % at t = ln(100)/p.
        let predicted = 100f64.ln() / p;
        let fast = settled_at(&paper, pick, truth);
        assert!(
            fast <= 1.25 * predicted + DT && fast >= 0.75 * predicted - DT,
            "gain {p}: settled after {fast} s, predicted {predicted} s"
        );
        let quarter = settled_at(&slow, pick, truth);
        assert!(
            (quarter / fast - 4.0).abs() < 0.6,
            "a quarter of the gain should take four times as long: {quarter} s vs {fast} s"
        );
    }
}

fn pendulum_config(anti_windup: bool, limit: f64) -> ControllerConfig<1> {
    let g = hcm_gateway::control::gains::single_joint(
        &hcm_gateway::control::gains::paper_hcm(Law::AbsmcNdo),
        4,
    );
    let mut config = ControllerConfig::new(g, PerJoint::splat(limit));
    config.anti_windup = anti_windup;
    config
}

fn zero(_: f64) -> Vector<1> {
    Vector::zeros()
}

/// Commands a 1 rad step the 2 V drive cannot follow at once; returns the
/// per-cycle (time, error, voltage, δ̂, clamped).
fn saturating_step(anti_windup: bool) -> Vec<(f64, f64, f64, f64, bool)> {
    let pendulum = Pendulum::wheel_driven(1.0);
    let mut plant = TestPlant::at_rest(pendulum.clone(), Vector::<1>::zeros(), zero, zero);
    plant.voltage_limit = 2.0;
    let mut controller =
        BacksteppingController::new(pendulum, pendulum_config(anti_windup, 2.0)).unwrap();
    let desired = Desired::hold(Vector::<1>::new(1.0));
    (0..5000)
        .map(|k| {
            let t = k as f64 * DT;
            let out = controller.step(&plant.exact(), &desired, DT);
            plant.advance(&out.voltage, t, DT);
            let d = &out.diagnostics;
            (t, d.z1[0], out.voltage[0], d.delta_hat[0], d.clamped[0])
        })
        .collect()
}

#[test]
fn clamped_voltage_freezes_the_adaptation_and_recovers_without_wind_up() {
    let guarded = saturating_step(true);
    let clamped_cycles = guarded.iter().filter(|e| e.4).count();
    assert!(
        clamped_cycles > 20,
        "the step must saturate the drive ({clamped_cycles} cycles)"
    );
    let mut previous_delta = 0.0;
    for &(t, _, u, delta, clamped) in &guarded {
        assert!(
            u.abs() <= 2.0 + 1e-12,
            "t={t}: {u} V exceeds the drive's range"
        );
        if clamped {
            assert_eq!(delta, previous_delta, "t={t}: δ̂ moved while clamped");
        }
        previous_delta = delta;
    }
    let final_error = guarded.last().unwrap().1.abs();
    assert!(
        final_error < 1e-3,
        "the step must settle: error {final_error}"
    );

    let wound = saturating_step(false);
    let delta_guarded = guarded.last().unwrap().3;
    let delta_wound = wound.last().unwrap().3;
    assert!(
        delta_wound > 3.0 * delta_guarded,
        "without the freeze δ̂ winds up: {delta_wound} vs {delta_guarded}"
    );
}
