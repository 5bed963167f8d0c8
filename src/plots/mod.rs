//! Figures of closed-loop runs as PNG and SVG: the paper's Figs. 3–7
//! (joint tracking errors, motor voltages, estimated versus true joint and
//! motor disturbances) with one panel per reported joint, and a one-row
//! overview of the tracking errors for the README.
//!
//! The input is transport-agnostic: a [`Trace`] per run (time plus named
//! per-axis series), built from offline [`crate::simulate::RunResult`]s with
//! [`Trace::from_run`] or from any samples implementing [`PlotSample`]
//! (the daemon's over-the-wire cycles). Drawing uses plotters with its
//! `ab_glyph` text renderer and the embedded DejaVu Sans, so no system font
//! or font library is needed.
//!
//! ```no_run
//! use hcm_gateway::plots::{self, FigureOptions, Trace};
//! # fn demo(baseline: &hcm_gateway::simulate::RunResult,
//! #         proposed: &hcm_gateway::simulate::RunResult) -> Result<(), plots::PlotError> {
//! let runs = [Trace::from_run(baseline), Trace::from_run(proposed)];
//! let options = FigureOptions::for_case(proposed.case);
//! for written in plots::write_all(&runs, &options, "out".as_ref())? {
//!     println!("{}", written.png.display());
//! }
//! # Ok(()) }
//! ```

mod downsample;
mod figures;
mod font;
mod output;
mod render;
mod ticks;
mod trace;

use std::path::{Path, PathBuf};

pub use downsample::{min_max as downsample_min_max, Segment};
pub use trace::{PlotSample, Signal, Trace};

use crate::simulate::Case;

/// A figure could not be made or written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The output directory or a figure file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The directory or file.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// plotters failed while drawing (a defect, or the font lacks a glyph).
    #[error("{path}: drawing failed: {message}")]
    Draw {
        /// The figure file being drawn.
        path: PathBuf,
        /// plotters' description.
        message: String,
    },
    /// The PNG encoder rejected the image.
    #[error("{path}: PNG encoding failed: {message}")]
    Encode {
        /// The PNG file.
        path: PathBuf,
        /// The encoder's description.
        message: String,
    },
    /// The embedded font could not be parsed (a build defect).
    #[error("the embedded font assets/fonts/DejaVuSans.ttf could not be loaded")]
    Font,
    /// A series does not have one value per sample time.
    #[error(
        "trace {trace}: {signal:?} on axis {axis} has {values} values for {times} sample times"
    )]
    LengthMismatch {
        /// The trace's label.
        trace: String,
        /// The series' signal.
        signal: Signal,
        /// The series' axis.
        axis: usize,
        /// Values given.
        values: usize,
        /// Sample times of the trace.
        times: usize,
    },
    /// No run, or a run without samples, was given.
    #[error("nothing to plot: {0}")]
    NoData(String),
}

/// One panel of a figure: a joint, by its model axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Caption, e.g. "First slider (l1)".
    pub name: String,
    /// Axis index in the model's order (`0..AXES`).
    pub axis: usize,
    /// Rotary joint (rad, N·m) rather than linear (m, N).
    pub rotary: bool,
}

impl Joint {
    /// The joints the paper reports: first slider, second slider, first
    /// active wheel (the mechanism is symmetric).
    pub fn reported() -> Vec<Joint> {
        let joint = |name: &str, axis, rotary| Joint {
            name: name.to_string(),
            axis,
            rotary,
        };
        vec![
            joint("First slider (l1)", 0, false),
            joint("Second slider (l2)", 1, false),
            joint("Active wheel (φ1)", 4, true),
        ]
    }
}

/// The figures this module draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Figure {
    /// Joint position tracking error `q − q_d` (paper Fig. 3 for case 1,
    /// Fig. 4 for case 2), in mm or mrad.
    TrackingError,
    /// Control input (voltage) of each motor (Fig. 5), in V.
    Voltage,
    /// Estimated versus true joint disturbance `d1` (Fig. 6), in N or N·m.
    JointDisturbance,
    /// Estimated versus true motor disturbance `d2` (Fig. 7), in V.
    MotorDisturbance,
    /// The tracking errors side by side in one row (for the README).
    Overview,
}

impl Figure {
    /// The figures corresponding to the paper's Figs. 3–7.
    pub const PAPER: [Figure; 4] = [
        Figure::TrackingError,
        Figure::Voltage,
        Figure::JointDisturbance,
        Figure::MotorDisturbance,
    ];

    /// The file name without prefix and extension.
    pub fn stem(self) -> &'static str {
        match self {
            Figure::TrackingError => "tracking-error",
            Figure::Voltage => "voltage",
            Figure::JointDisturbance => "joint-disturbance",
            Figure::MotorDisturbance => "motor-disturbance",
            Figure::Overview => "overview",
        }
    }
}

/// How a set of figures is titled, named and marked.
#[derive(Debug, Clone, PartialEq)]
pub struct FigureOptions {
    /// Start of every title, e.g. "Case 1".
    pub title: String,
    /// Start of every file name: `<prefix>-<figure>.png`.
    pub file_prefix: String,
    /// The paper's case, to cite the corresponding figure in titles.
    pub case: Option<Case>,
    /// Time of a vertical marker "disturbances on" (s), drawn when it lies
    /// inside the run.
    pub switch_on: Option<f64>,
    /// One panel per joint, top to bottom.
    pub joints: Vec<Joint>,
}

impl FigureOptions {
    /// The paper's case: "Case N" titles, `caseN-` files, the reported
    /// joints, and the switch-on marker at 12 s for case 1.
    pub fn for_case(case: Case) -> Self {
        let on = case.disturbance_on_at();
        Self {
            title: format!("Case {}", case.number()),
            file_prefix: format!("case{}", case.number()),
            case: Some(case),
            switch_on: (on > 0.0).then_some(on),
            joints: Joint::reported(),
        }
    }

    /// Any other run (e.g. the demo): `title` in titles, `file_prefix` in
    /// file names, the reported joints, no marker.
    pub fn named(title: impl Into<String>, file_prefix: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            file_prefix: file_prefix.into(),
            case: None,
            switch_on: None,
            joints: Joint::reported(),
        }
    }
}

/// The two files of one figure.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Written {
    /// Which figure.
    pub figure: Figure,
    /// The PNG.
    pub png: PathBuf,
    /// The SVG.
    pub svg: PathBuf,
}

/// Writes `figure` of `runs` into `dir` (created if missing) as
/// `<prefix>-<stem>.png` and `.svg`; `Ok(None)` when no run has any of the
/// figure's series (e.g. disturbances of a source that has none).
pub fn write_figure(
    figure: Figure,
    runs: &[Trace],
    options: &FigureOptions,
    dir: &Path,
) -> Result<Option<Written>, PlotError> {
    check_runs(runs)?;
    let Some(spec) = figures::spec(figure, runs, options) else {
        tracing::debug!(figure = figure.stem(), "no data for figure, skipped");
        return Ok(None);
    };
    font::ensure_registered()?;
    std::fs::create_dir_all(dir).map_err(|source| PlotError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let base = dir.join(format!("{}-{}", options.file_prefix, figure.stem()));
    let png = base.with_extension("png");
    let svg = base.with_extension("svg");
    output::write_png(&spec, &png)?;
    output::write_svg(&spec, &svg)?;
    tracing::info!(png = %png.display(), svg = %svg.display(), "wrote figure");
    Ok(Some(Written { figure, png, svg }))
}

/// Writes the figures corresponding to the paper's Figs. 3–7 that the runs
/// have data for.
pub fn write_paper_figures(
    runs: &[Trace],
    options: &FigureOptions,
    dir: &Path,
) -> Result<Vec<Written>, PlotError> {
    let mut written = Vec::new();
    for figure in Figure::PAPER {
        written.extend(write_figure(figure, runs, options, dir)?);
    }
    Ok(written)
}

/// Writes the one-row tracking-error overview (the README's figure).
pub fn write_overview(
    runs: &[Trace],
    options: &FigureOptions,
    dir: &Path,
) -> Result<Written, PlotError> {
    write_figure(Figure::Overview, runs, options, dir)?.ok_or_else(|| {
        PlotError::NoData("no run has a tracking error on the figure's joints".into())
    })
}

/// The paper's figures and the overview.
pub fn write_all(
    runs: &[Trace],
    options: &FigureOptions,
    dir: &Path,
) -> Result<Vec<Written>, PlotError> {
    let mut written = write_paper_figures(runs, options, dir)?;
    written.push(write_overview(runs, options, dir)?);
    Ok(written)
}

fn check_runs(runs: &[Trace]) -> Result<(), PlotError> {
    if runs.is_empty() {
        return Err(PlotError::NoData("no run given".into()));
    }
    if let Some(empty) = runs.iter().find(|r| r.is_empty()) {
        return Err(PlotError::NoData(format!(
            "run {} has no samples",
            empty.label()
        )));
    }
    Ok(())
}
