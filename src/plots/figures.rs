//! What each figure shows: the paper's Figs. 3–7 (tracking error, voltage,
//! joint and motor disturbances) and the README overview, turned from runs
//! into a drawable [`FigureSpec`] — which series, in which unit, with which
//! colour and legend.

use plotters::style::{Color, RGBColor, ShapeStyle};

use super::downsample;
use super::render::{Arrangement, FigureSpec, LegendEntry, Line, Panel};
use super::trace::{Signal, Trace};
use super::{Figure, FigureOptions, Joint};

/// Points per drawn line: about two per pixel column of a panel.
const BUCKETS: usize = 1500;

/// Run colours in order (baseline first, then the proposed law).
const PALETTE: [RGBColor; 4] = [
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// The true disturbance: a thin black line over the wider estimate (wide
/// lines are not used for zig-zagging data: plotters' mitred joins spike).
const TRUTH: RGBColor = RGBColor(0, 0, 0);

fn run_style(index: usize) -> ShapeStyle {
    PALETTE[index % PALETTE.len()].stroke_width(2)
}

fn estimate_style(index: usize) -> ShapeStyle {
    PALETTE[index % PALETTE.len()].stroke_width(3)
}

fn truth_style() -> ShapeStyle {
    TRUTH.stroke_width(1)
}

/// The displayed unit of a signal on a joint, and the factor from SI.
/// Tracking errors peaking below 0.1 mm (0.1 mrad) are shown in µm (µrad).
fn unit(signal: Signal, joint: &Joint, peak: f64) -> (&'static str, f64) {
    let small = peak < 1e-4;
    match (signal, joint.rotary) {
        (Signal::TrackingError, false) if small => ("µm", 1e6),
        (Signal::TrackingError, true) if small => ("µrad", 1e6),
        (Signal::TrackingError, false) => ("mm", 1e3),
        (Signal::TrackingError, true) => ("mrad", 1e3),
        (Signal::Voltage | Signal::MotorDisturbance | Signal::MotorDisturbanceEstimate, _) => {
            ("V", 1.0)
        }
        (Signal::JointDisturbance | Signal::JointDisturbanceEstimate, false) => ("N", 1.0),
        (Signal::JointDisturbance | Signal::JointDisturbanceEstimate, true) => ("N·m", 1.0),
    }
}

/// The largest finite |value| of `signal` on `joint` over all runs.
fn peak(runs: &[Trace], signal: Signal, joint: &Joint) -> f64 {
    runs.iter()
        .filter_map(|r| r.series(signal, joint.axis))
        .flatten()
        .filter(|v| v.is_finite())
        .fold(0.0, |m, v| m.max(v.abs()))
}

fn line(trace: &Trace, signal: Signal, axis: usize, scale: f64, style: ShapeStyle) -> Option<Line> {
    let values = trace.series(signal, axis)?;
    let scaled: Vec<f64> = values.iter().map(|v| v * scale).collect();
    Some(Line {
        style,
        segments: downsample::min_max(trace.time(), &scaled, BUCKETS),
    })
}

fn time_range(runs: &[Trace]) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for t in runs.iter().flat_map(|r| r.time()).filter(|t| t.is_finite()) {
        lo = lo.min(*t);
        hi = hi.max(*t);
    }
    if lo < hi {
        (lo, hi)
    } else if lo.is_finite() {
        (lo, lo + 1.0)
    } else {
        (0.0, 1.0)
    }
}

/// The figure's title: the options' prefix, what it shows, and the paper's
/// figure it corresponds to.
fn title(figure: Figure, options: &FigureOptions) -> String {
    let what = match figure {
        Figure::TrackingError | Figure::Overview => "joint position tracking error",
        Figure::Voltage => "control input (voltage) of each motor",
        Figure::JointDisturbance => "estimated vs true disturbance of each joint",
        Figure::MotorDisturbance => "estimated vs true disturbance of each motor",
    };
    let paper = options.case.map(|case| match figure {
        Figure::TrackingError | Figure::Overview if case.number() == 1 => "Fig. 3",
        Figure::TrackingError | Figure::Overview => "Fig. 4",
        Figure::Voltage => "Fig. 5",
        Figure::JointDisturbance => "Fig. 6",
        Figure::MotorDisturbance => "Fig. 7",
    });
    match paper {
        Some(fig) => format!("{}: {what} (cf. paper {fig})", options.title),
        None => format!("{}: {what}", options.title),
    }
}

/// One line per run of `signal` (tracking error, voltage).
fn per_run(
    runs: &[Trace],
    signal: Signal,
    options: &FigureOptions,
) -> (Vec<Panel>, Vec<LegendEntry>) {
    let symbol = match signal {
        Signal::TrackingError => "e",
        _ => "u",
    };
    let panels = options
        .joints
        .iter()
        .map(|joint| {
            let (unit, scale) = unit(signal, joint, peak(runs, signal, joint));
            Panel {
                caption: joint.name.clone(),
                y_label: format!("{symbol} ({unit})"),
                lines: runs
                    .iter()
                    .enumerate()
                    .filter_map(|(k, run)| line(run, signal, joint.axis, scale, run_style(k)))
                    .collect(),
            }
        })
        .collect();
    let legend = runs
        .iter()
        .enumerate()
        .filter(|(_, run)| {
            options
                .joints
                .iter()
                .any(|j| run.series(signal, j.axis).is_some())
        })
        .map(|(k, run)| LegendEntry {
            label: run.label().to_string(),
            style: run_style(k),
            dashed: false,
        })
        .collect();
    (panels, legend)
}

/// The true disturbance under each run's estimate; the true one alone when
/// no run has an observer.
fn disturbance(
    runs: &[Trace],
    truth: Signal,
    estimate: Signal,
    symbol: &str,
    options: &FigureOptions,
) -> (Vec<Panel>, Vec<LegendEntry>) {
    let estimating: Vec<usize> = (0..runs.len())
        .filter(|&k| {
            options
                .joints
                .iter()
                .any(|j| runs[k].series(estimate, j.axis).is_some())
        })
        .collect();
    // Whose true disturbance to show: each estimating run's (they differ
    // through friction on the run's own velocity), or the first run's.
    let truth_runs: Vec<usize> = if estimating.is_empty() {
        (0..runs.len())
            .find(|&k| {
                options
                    .joints
                    .iter()
                    .any(|j| runs[k].series(truth, j.axis).is_some())
            })
            .into_iter()
            .collect()
    } else {
        estimating.clone()
    };
    let panels = options
        .joints
        .iter()
        .map(|joint| {
            let (unit, scale) = unit(truth, joint, peak(runs, truth, joint));
            let mut lines: Vec<Line> = estimating
                .iter()
                .filter_map(|&k| line(&runs[k], estimate, joint.axis, scale, estimate_style(k)))
                .collect();
            lines.extend(
                truth_runs
                    .iter()
                    .filter_map(|&k| line(&runs[k], truth, joint.axis, scale, truth_style())),
            );
            Panel {
                caption: joint.name.clone(),
                y_label: format!("{symbol} ({unit})"),
                lines,
            }
        })
        .collect();
    let mut legend: Vec<LegendEntry> = estimating
        .iter()
        .map(|&k| LegendEntry {
            label: format!("{symbol} estimated, {}", runs[k].label()),
            style: estimate_style(k),
            dashed: false,
        })
        .collect();
    if !truth_runs.is_empty() {
        legend.push(LegendEntry {
            label: format!("{symbol} true"),
            style: truth_style(),
            dashed: false,
        });
    }
    (panels, legend)
}

/// The drawable figure, or `None` when no run has any of its series.
pub fn spec(figure: Figure, runs: &[Trace], options: &FigureOptions) -> Option<FigureSpec> {
    let (panels, mut legend) = match figure {
        Figure::TrackingError | Figure::Overview => per_run(runs, Signal::TrackingError, options),
        Figure::Voltage => per_run(runs, Signal::Voltage, options),
        Figure::JointDisturbance => disturbance(
            runs,
            Signal::JointDisturbance,
            Signal::JointDisturbanceEstimate,
            "d₁",
            options,
        ),
        Figure::MotorDisturbance => disturbance(
            runs,
            Signal::MotorDisturbance,
            Signal::MotorDisturbanceEstimate,
            "d₂",
            options,
        ),
    };
    if panels.iter().all(|p| p.lines.is_empty()) {
        return None;
    }
    let time_range = time_range(runs);
    let marker = options
        .switch_on
        .filter(|t| *t > time_range.0 && *t < time_range.1);
    if let Some(t) = marker {
        legend.push(LegendEntry {
            label: format!("disturbances on ({t} s)"),
            style: FigureSpec::marker_style(),
            dashed: true,
        });
    }
    Some(FigureSpec {
        title: title(figure, options),
        time_range,
        panels,
        legend,
        marker,
        arrangement: match figure {
            Figure::Overview => Arrangement::Row,
            _ => Arrangement::Stacked,
        },
    })
}
