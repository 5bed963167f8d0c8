//! Draws a [`FigureSpec`] — a title, a legend row, and panels of lines
//! sharing the time axis — on any plotters backend, so the PNG and the SVG
//! come from the same code.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::downsample::Segment;
use super::font::FAMILY;
use super::ticks;

/// How the panels are arranged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrangement {
    /// One above the other, sharing the time axis label at the bottom.
    Stacked,
    /// Side by side (the README's overview).
    Row,
}

/// One line of the legend.
#[derive(Debug, Clone)]
pub struct LegendEntry {
    /// Text of the entry.
    pub label: String,
    /// Colour and width of its sample line.
    pub style: ShapeStyle,
    /// Drawn dashed (the switch-on marker).
    pub dashed: bool,
}

/// One line in one panel.
#[derive(Debug, Clone)]
pub struct Line {
    /// Colour and width.
    pub style: ShapeStyle,
    /// The (downsampled, scaled) points, one segment per unbroken stretch.
    pub segments: Vec<Segment>,
}

/// One joint's chart.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Caption above the chart (the joint).
    pub caption: String,
    /// The y axis' label with its unit.
    pub y_label: String,
    /// Lines, drawn in order (later on top).
    pub lines: Vec<Line>,
}

/// Everything one figure shows.
#[derive(Debug, Clone)]
pub struct FigureSpec {
    /// Title at the top.
    pub title: String,
    /// The shared time range (s).
    pub time_range: (f64, f64),
    /// The panels.
    pub panels: Vec<Panel>,
    /// The legend row under the title.
    pub legend: Vec<LegendEntry>,
    /// A vertical dashed marker at this time (s) in every panel.
    pub marker: Option<f64>,
    /// Panel arrangement.
    pub arrangement: Arrangement,
}

const HEADER_HEIGHT: u32 = 84;
const TITLE_SIZE: f64 = 26.0;
const LEGEND_SIZE: f64 = 17.0;
const CAPTION_SIZE: f64 = 19.0;
const TICK_SIZE: f64 = 15.0;
const AXIS_LABEL_SIZE: f64 = 16.0;
const MAX_Y_TICKS: usize = 7;
const MARKER_COLOR: RGBColor = RGBColor(60, 60, 60);

impl FigureSpec {
    /// Pixel size of the figure (also the SVG's view box).
    pub fn size(&self) -> (u32, u32) {
        let n = self.panels.len().max(1) as u32;
        match self.arrangement {
            Arrangement::Stacked => (1200, HEADER_HEIGHT + 290 * n),
            Arrangement::Row => (520 * n, HEADER_HEIGHT + 400),
        }
    }

    /// The marker's legend entry style.
    pub fn marker_style() -> ShapeStyle {
        MARKER_COLOR.stroke_width(2)
    }
}

/// How lines wider than one pixel are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineStyle {
    /// The backend's own stroke width (SVG: the viewer joins the lines).
    Native,
    /// Shifted 1-px copies (bitmaps).
    ShiftedCopies,
}

/// Draws `spec` on `root`; the caller presents the backend.
pub fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    spec: &FigureSpec,
    style: LineStyle,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (header, body) = root.split_vertically(HEADER_HEIGHT);
    draw_header(&header, spec)?;
    let n = spec.panels.len().max(1);
    let areas = match spec.arrangement {
        Arrangement::Stacked => body.split_evenly((n, 1)),
        Arrangement::Row => body.split_evenly((1, n)),
    };
    for (index, (panel, area)) in spec.panels.iter().zip(&areas).enumerate() {
        let time_label = spec.arrangement == Arrangement::Row || index + 1 == n;
        draw_panel(area, spec, panel, time_label, style)?;
    }
    Ok(())
}

fn draw_header<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    spec: &FigureSpec,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (width, _) = area.dim_in_pixel();
    let title = TextStyle::from((FAMILY, TITLE_SIZE).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Top));
    area.draw(&Text::new(
        spec.title.clone(),
        (width as i32 / 2, 12),
        title,
    ))?;

    let text = TextStyle::from((FAMILY, LEGEND_SIZE).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    const SAMPLE: i32 = 34;
    const GAP: i32 = 8;
    const SPACING: i32 = 30;
    let widths: Vec<i32> = spec
        .legend
        .iter()
        .map(|e| {
            area.estimate_text_size(&e.label, &text)
                .map(|(w, _)| w as i32)
        })
        .collect::<Result<_, _>>()?;
    let total: i32 = widths.iter().map(|w| SAMPLE + GAP + w).sum::<i32>()
        + SPACING * (widths.len() as i32 - 1).max(0);
    let y = 60;
    let mut x = (width as i32 - total).max(0) / 2;
    for (entry, w) in spec.legend.iter().zip(widths) {
        if entry.dashed {
            for k in 0..3 {
                let x0 = x + k * 13;
                area.draw(&PathElement::new(vec![(x0, y), (x0 + 8, y)], entry.style))?;
            }
        } else {
            area.draw(&PathElement::new(
                vec![(x, y), (x + SAMPLE, y)],
                entry.style,
            ))?;
        }
        area.draw(&Text::new(
            entry.label.clone(),
            (x + SAMPLE + GAP, y),
            text.clone(),
        ))?;
        x += SAMPLE + GAP + w + SPACING;
    }
    Ok(())
}

fn y_extent(panel: &Panel) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for (_, y) in panel.lines.iter().flat_map(|l| l.segments.iter().flatten()) {
        lo = lo.min(*y);
        hi = hi.max(*y);
    }
    ticks::padded_range(lo, hi, 0.06)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    spec: &FigureSpec,
    panel: &Panel,
    time_label: bool,
    style: LineStyle,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (t0, t1) = spec.time_range;
    let (y0, y1) = y_extent(panel);
    let max_x_ticks = match spec.arrangement {
        Arrangement::Stacked => 12,
        Arrangement::Row => 6,
    };
    let (_, x_step) = ticks::ticks(t0, t1, max_x_ticks);
    let (_, y_step) = ticks::ticks(y0, y1, MAX_Y_TICKS);
    let x_format = ticks::label_format(x_step, t0.abs().max(t1.abs()));
    let y_format = ticks::label_format(y_step, y0.abs().max(y1.abs()));

    let mut chart = ChartBuilder::on(area)
        .caption(&panel.caption, (FAMILY, CAPTION_SIZE))
        .margin_left(12)
        .margin_right(24)
        .margin_top(4)
        .margin_bottom(if time_label { 8 } else { 2 })
        .x_label_area_size(if time_label { 48 } else { 26 })
        .y_label_area_size(78)
        .build_cartesian_2d(t0..t1, y0..y1)?;
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(panel.y_label.as_str())
        .x_labels(max_x_ticks)
        .y_labels(MAX_Y_TICKS)
        .x_label_formatter(&x_format)
        .y_label_formatter(&y_format)
        .label_style((FAMILY, TICK_SIZE))
        .axis_desc_style((FAMILY, AXIS_LABEL_SIZE))
        .bold_line_style(RGBColor(225, 225, 225))
        .light_line_style(TRANSPARENT);
    if time_label {
        mesh.x_desc("t (s)");
    }
    mesh.draw()?;

    // One data unit per pixel, to draw wide lines on bitmaps as shifted
    // 1-px copies: plotters' polygonised wide lines spike across the figure
    // at the sharp reversals of min/max-downsampled data.
    let (width_px, height_px) = chart.plotting_area().dim_in_pixel();
    let pixel = (
        (t1 - t0) / f64::from(width_px.max(1)),
        (y1 - y0) / f64::from(height_px.max(1)),
    );
    for line in &panel.lines {
        let width = line.style.stroke_width;
        let offsets: Vec<(f64, f64)> = if style == LineStyle::Native || width <= 1 {
            vec![(0.0, 0.0)]
        } else {
            let centre = (width - 1) as f64 / 2.0;
            (0..width)
                .flat_map(|i| (0..width).map(move |j| (i as f64 - centre, j as f64 - centre)))
                .map(|(i, j)| (i * pixel.0, j * pixel.1))
                .collect()
        };
        let pass_style = match style {
            LineStyle::Native => line.style,
            LineStyle::ShiftedCopies => line.style.stroke_width(1),
        };
        for (dx, dy) in offsets {
            for segment in &line.segments {
                let points = segment.iter().map(|(x, y)| (x + dx, y + dy));
                chart.draw_series(LineSeries::new(points, pass_style))?;
            }
        }
    }
    if let Some(t) = spec.marker.filter(|t| (t0..=t1).contains(t)) {
        chart.draw_series(DashedLineSeries::new(
            [(t, y0), (t, y1)],
            8,
            5,
            FigureSpec::marker_style(),
        ))?;
    }
    Ok(())
}
