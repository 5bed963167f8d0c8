//! ABSMC+NDO2 (the second-order, delay-predicting observer) on the paper's
//! case 2: offline it must beat the paper's Table 3 with the bounds
//! measured in docs/results.md (so a regression of the observer fails
//! here), hold them on a harder plant (250 rad/s estimator, a seeded ±10 %
//! deviation, 10 mA of current noise), and over the wire in lockstep
//! (`paper`'s run: sim-umac and the daemon's gateway through the harness,
//! ASCII exchange) give the offline numbers.

use hcm_gateway::commands::paper::{self, ModeArg, PaperArgs};
use hcm_gateway::commands::simulate::{CaseArg, LawArg};
use hcm_gateway::control::gains::Law;
use hcm_gateway::control::EstimatorConfig;
use hcm_gateway::simulate::{self, Case, CurrentNoise, RunOptions, RunResult, AXIS_NAMES};
use hcm_model::{DeviationPattern, HcmConfig, Trajectory};

/// The measured case-2 bounds: sliders (m), wheels (rad), travel axes (m).
/// Measured 1.33–1.49e-5, 5.74e-5, 1.75e-5 (ABSMC+NDO2's command filter
/// for `α̇2`, 2026-12-25); the targets are 2.0e-5 and 2.0e-4, the
/// paper's 3.4e-5 and 6.1e-4.
const SLIDER: f64 = 1.6e-5;
const WHEEL: f64 = 7.0e-5;
const TRAVEL: f64 = 2.0e-5;

fn bound(axis: usize) -> f64 {
    match axis {
        0..=3 => SLIDER,
        4 | 5 => WHEEL,
        _ => TRAVEL,
    }
}

fn offline(options: RunOptions) -> RunResult {
    offline_at(&HcmConfig::shipped(), options)
}

fn offline_at(hcm: &HcmConfig, options: RunOptions) -> RunResult {
    let dip = Trajectory::shipped_for(hcm);
    simulate::run(hcm, &dip, &options).expect("offline run")
}

/// Asserts every axis' RMSE at most `bound(axis)`, naming the condition.
fn assert_within(result: &RunResult, bound: impl Fn(usize) -> f64, condition: &str) {
    for (axis, name) in AXIS_NAMES.iter().enumerate() {
        assert!(
            result.rmse[axis] <= bound(axis),
            "{name}: RMSE {:.3e} above {:.1e} {condition}",
            result.rmse[axis],
            bound(axis)
        );
    }
}

/// Told the delay, no cycle clamped; not told, clamped cycles and φ1's
/// RMSE more than `factor` times the told one.
fn assert_blind_runs_away(told: &RunResult, blind: &RunResult, factor: f64, condition: &str) {
    assert_eq!(
        told.clamped_cycles, 0,
        "{condition}: clamped with the delay predicted"
    );
    assert!(
        blind.rmse[4] > factor * told.rmse[4] && blind.clamped_cycles > 0,
        "{condition}: φ1 {:.3e} not predicted ({} clamped) against {:.3e} predicted",
        blind.rmse[4],
        blind.clamped_cycles,
        told.rmse[4]
    );
}

/// ABSMC+NDO2's settings with `output_delay_periods` set.
fn predicting(periods: f64) -> hcm_gateway::control::ControllerSettings {
    let mut settings = hcm_gateway::control::ControllerSettings {
        kind: Law::AbsmcNdo2,
        ..Default::default()
    };
    settings.absmc_ndo2.output_delay_periods = hcm_gateway::control::OutputDelay::Periods(periods);
    settings
}

/// 10 mA of white current noise, seed 1.
const NOISE: Option<CurrentNoise> = Some(CurrentNoise {
    sigma: 0.01,
    seed: 1,
});

#[test]
fn case2_offline_beats_table_3_on_every_axis_and_does_not_chatter() {
    let result = offline(RunOptions::new(Case::Two, Law::AbsmcNdo2));
    assert_within(&result, bound, "(the measured bound)");
    let chattering = result.chattering();
    for (axis, name) in AXIS_NAMES.iter().enumerate() {
        let c = chattering[axis];
        assert!(
            c.total_variation_per_second <= 8.0,
            "{name}: voltage total variation {:.2} V/s",
            c.total_variation_per_second
        );
        assert!(
            c.rms_above_cutoff <= 10e-3,
            "{name}: {:.2} mV RMS above 50 Hz",
            c.rms_above_cutoff * 1e3
        );
    }
    assert_eq!(result.clamped_cycles, 0);
}

#[test]
fn case2_offline_holds_on_a_harder_plant() {
    let options = RunOptions {
        estimator: EstimatorConfig { bandwidth: 250.0 },
        deviation_pattern: DeviationPattern::Seeded(1),
        current_noise: Some(CurrentNoise {
            sigma: 0.01,
            seed: 1,
        }),
        ..RunOptions::new(Case::Two, Law::AbsmcNdo2)
    };
    // Measured 1.34–1.51e-5 m, 6.40e-5 rad, 1.82–1.88e-5 m: within the
    // default plant's bounds, so within the 1.5× of its targets.
    let result = offline(options);
    assert_within(
        &result,
        bound,
        "with a 250 rad/s estimator, seeded deviation and 10 mA noise",
    );
    assert_eq!(result.clamped_cycles, 0);
}

/// Case 2 under the realtime ASCII exchange's one-period output delay
/// (`simulate --link-delay 1`) with 10 mA of current noise: ABSMC+NDO2
/// told the delay (`output_delay_periods = 1`, the state prediction) stays
/// within the targets (2.0e-5 m on the sliders, 2.0e-4 rad on the
/// wheels) without clamping (measured 1.88e-5 m, 1.11e-4 rad). At 1 kHz
/// the law holds this delay not told too (1.55e-5 m, 6.5e-5 rad): the
/// prediction is what 500 Hz needs (the next test; docs/control.md).
#[test]
fn case2_offline_under_the_ascii_delay_holds_the_targets_when_predicted() {
    let predicted = offline(RunOptions {
        controller: Some(predicting(1.0)),
        current_noise: NOISE,
        output_delay_periods: 1.0,
        ..RunOptions::new(Case::Two, Law::AbsmcNdo2)
    });
    // The targets name the sliders and the wheels; the travel axes
    // (measured 2.5e-5) are held to 1.5× the sliders' (3.0e-5).
    let target = |axis| match axis {
        0..=3 => 2.0e-5,
        4 | 5 => 2.0e-4,
        _ => 3.0e-5,
    };
    assert_within(&predicted, target, "with the delay predicted");
    assert_eq!(predicted.clamped_cycles, 0);
    for bad in [-1.0, f64::NAN, 4.5] {
        let hcm = HcmConfig::shipped();
        let refused = simulate::run(
            &hcm,
            &Trajectory::shipped_for(&hcm),
            &RunOptions {
                output_delay_periods: bad,
                ..RunOptions::new(Case::Two, Law::AbsmcNdo2)
            },
        );
        assert!(
            matches!(refused, Err(simulate::SimulateError::OutputDelay(_))),
            "link delay {bad}: {:?}",
            refused.err()
        );
    }
}

/// At 500 Hz the ASCII exchange's one period is 2 ms: told the delay,
/// ABSMC+NDO2 holds case 2 with 10 mA of noise without clamping, under the
/// paper's Table 3 (3.4e-5 m, 6.1e-4 rad; measured 3.34e-5 m, 2.57e-4
/// rad, 3.24e-5 m on the travel axes); not told, it clamps and the wheels
/// run away (measured 0.32 rad, 5 666 clamped cycles). With the model's
/// directional difference for `α̇2` (the shared option) the sliders ran
/// away told or not (6.9e-3 m, 5 907 clamped): docs/control.md, "α̇2
/// under the output delay".
#[test]
fn at_500_hz_the_ascii_delay_is_held_when_predicted() {
    let mut hcm = HcmConfig::shipped();
    hcm.plant.control_rate_hz = 500.0;
    let run = |predicted: f64| {
        offline_at(
            &hcm,
            RunOptions {
                controller: Some(predicting(predicted)),
                current_noise: NOISE,
                output_delay_periods: 1.0,
                ..RunOptions::new(Case::Two, Law::AbsmcNdo2)
            },
        )
    };
    let told = run(1.0);
    let paper = |axis| match axis {
        4 | 5 => 6.1e-4,
        _ => 3.4e-5,
    };
    assert_within(&told, paper, "at 500 Hz with the delay predicted");
    assert_blind_runs_away(&told, &run(0.0), 100.0, "500 Hz");
}

/// `hcm-gateway paper --case 2 --controller absmc-ndo2`: the harness's
/// sim-umac in lockstep, one servo cycle per control period, ASCII.
#[test]
fn case2_over_the_wire_in_lockstep_is_the_offline_run() {
    let report = paper::execute(&PaperArgs {
        out: std::env::temp_dir(),
        json: true,
        case: vec![CaseArg::Two],
        controller: vec![LawArg::AbsmcNdo2],
        duration: None,
        no_figures: true,
        cyclic_mode: Some(ModeArg::Ascii),
        ..PaperArgs::new(std::env::temp_dir())
    })
    .expect("the run over the wire");
    let [run] = report.runs.as_slice() else {
        panic!("one run expected, got {}", report.runs.len())
    };
    assert_eq!(run.law, Law::AbsmcNdo2);
    assert_eq!(run.overruns, 0);
    assert_eq!(run.output_latency_periods, 0);
    for (axis, name) in AXIS_NAMES.iter().enumerate() {
        let ratio = run.wire[axis] / run.offline[axis];
        println!(
            "{:<8} wire {:.4e} offline {:.4e} ratio {ratio:.4}",
            name, run.wire[axis], run.offline[axis]
        );
        assert!(
            run.wire[axis] <= bound(axis),
            "{}: RMSE over the wire {:.3e} above {:.1e}",
            name,
            run.wire[axis],
            bound(axis)
        );
        // Measured 0.9981–1.0029 (docs/results.md, "Over the wire within
        // 1 %"): the offline run starts from the wire's settling hold.
        assert!(
            (0.99..=1.01).contains(&ratio),
            "{}: over the wire {:.3e} vs offline {:.3e} (ratio {ratio:.4})",
            name,
            run.wire[axis],
            run.offline[axis]
        );
    }
}
