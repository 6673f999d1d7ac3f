//! Plots, each written as SVG and PNG: bird's-eye trajectories (ground truth and estimates, start
//! marked, equal axes) and t_rel / r_rel versus segment length. The font (DejaVu Sans) is embedded, so
//! nothing depends on the system's fonts.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use ronet_data::geometry::{Pose, translation};

use crate::error::{EvalError, Result};
use crate::report::{LengthResult, MethodReport};

const SIZE: (u32, u32) = (900, 800);
const FONT: &str = "sans-serif";

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded DejaVu Sans always parses; if it ever did not, text would be missing, not wrong.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

/// Colours for estimates; ground truth is black.
const PALETTE: [RGBColor; 8] = [
    RGBColor(230, 25, 75),
    RGBColor(0, 130, 200),
    RGBColor(60, 180, 75),
    RGBColor(245, 130, 48),
    RGBColor(145, 30, 180),
    RGBColor(70, 240, 240),
    RGBColor(240, 50, 230),
    RGBColor(128, 128, 0),
];

fn plot_error(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::Plot {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// Something drawable on any plotters backend.
trait Figure {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String>;
}

fn text<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Draws `figure` into `<stem>.svg` and `<stem>.png`; returns both paths.
fn save(stem: &Path, size: (u32, u32), figure: &impl Figure) -> Result<Vec<PathBuf>> {
    register_font();
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        figure.draw(&root).map_err(|e| plot_error(&svg, e))?;
        root.present().map_err(|e| plot_error(&svg, e))?;
    }
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        figure.draw(&root).map_err(|e| plot_error(&png, e))?;
        root.present().map_err(|e| plot_error(&png, e))?;
    }
    Ok(vec![svg, png])
}

/// One trajectory to draw.
#[derive(Debug, Clone, Copy)]
pub struct Track<'a> {
    pub label: &'a str,
    pub poses: &'a [Pose],
}

/// x/y ranges containing every point, widened so that one metre is as long on both axes.
fn equal_axes(points: impl Iterator<Item = (f64, f64)>, aspect: f64) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in points {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        return ((-1.0, 1.0), (-1.0, 1.0));
    }
    let margin = 0.05 * (x1 - x0).max(y1 - y0).max(2.0);
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let (mut w, mut h) = (x1 - x0 + 2.0 * margin, y1 - y0 + 2.0 * margin);
    if w / h > aspect {
        h = w / aspect;
    } else {
        w = h * aspect;
    }
    ((cx - w / 2.0, cx + w / 2.0), (cy - h / 2.0, cy + h / 2.0))
}

/// A labelled polyline in the x/y plane.
struct Line {
    label: String,
    points: Vec<(f64, f64)>,
    colour: RGBColor,
}

struct TrajectoryFigure {
    title: String,
    tracks: Vec<Line>,
}

impl Figure for TrajectoryFigure {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String> {
        // The plotting area is about 780 x 650 px after margins and labels.
        let (xr, yr) = equal_axes(
            self.tracks.iter().flat_map(|t| t.points.iter().copied()),
            780.0 / 650.0,
        );
        root.fill(&WHITE).map_err(text)?;
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FONT, 26))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
            .map_err(text)?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style((FONT, 16))
            .draw()
            .map_err(text)?;
        for Line {
            label,
            points,
            colour,
        } in &self.tracks
        {
            let colour = *colour;
            chart
                .draw_series(LineSeries::new(
                    points.iter().copied(),
                    colour.stroke_width(2),
                ))
                .map_err(text)?
                .label(label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        if let Some(&start) = self.tracks.first().and_then(|t| t.points.first()) {
            chart
                .draw_series(std::iter::once(Circle::new(start, 7, GREEN.filled())))
                .map_err(text)?
                .label("start")
                .legend(|(x, y)| Circle::new((x + 10, y), 5, GREEN.filled()));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 16))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(text)
    }
}

/// Bird's-eye view (x forward, y left of frame 0) of the ground truth and each estimate.
pub fn trajectories(
    stem: &Path,
    title: &str,
    gt: &[Pose],
    estimates: &[Track<'_>],
) -> Result<Vec<PathBuf>> {
    let xy = |poses: &[Pose]| -> Vec<(f64, f64)> {
        poses
            .iter()
            .map(|p| {
                let t = translation(p);
                (t.x, t.y)
            })
            .collect()
    };
    let ground_truth = Line {
        label: "ground truth".to_owned(),
        points: xy(gt),
        colour: BLACK,
    };
    let tracks = std::iter::once(ground_truth)
        .chain(estimates.iter().enumerate().map(|(i, t)| Line {
            label: t.label.to_owned(),
            points: xy(t.poses),
            colour: PALETTE[i % PALETTE.len()],
        }))
        .collect();
    save(
        stem,
        SIZE,
        &TrajectoryFigure {
            title: title.to_owned(),
            tracks,
        },
    )
}

/// One method's errors per segment length.
struct ErrorSeries {
    method: String,
    colour: RGBColor,
    per_length: Vec<LengthResult>,
}

struct ErrorFigure {
    series: Vec<ErrorSeries>,
    lengths: Vec<f64>,
}

impl ErrorFigure {
    fn panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        title: &str,
        y_desc: &str,
        pick: fn(&LengthResult) -> Option<f64>,
    ) -> std::result::Result<(), String> {
        let values: Vec<f64> = self
            .series
            .iter()
            .flat_map(|s| s.per_length.iter().filter_map(pick))
            .collect();
        let y_max = values.iter().copied().fold(0.0, f64::max).max(1e-6) * 1.15;
        let x0 = self.lengths.iter().copied().fold(f64::INFINITY, f64::min);
        let x1 = self.lengths.iter().copied().fold(0.0, f64::max);
        let pad = 0.08 * (x1 - x0).max(1.0);
        let mut chart = ChartBuilder::on(area)
            .caption(title, (FONT, 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(75)
            .build_cartesian_2d((x0 - pad)..(x1 + pad), 0.0..y_max)
            .map_err(text)?;
        chart
            .configure_mesh()
            .x_desc("segment length (m)")
            .y_desc(y_desc)
            .label_style((FONT, 15))
            .draw()
            .map_err(text)?;
        for ErrorSeries {
            method,
            colour,
            per_length,
        } in &self.series
        {
            let colour = *colour;
            let pts: Vec<(f64, f64)> = per_length
                .iter()
                .filter_map(|l| pick(l).map(|v| (l.length_m, v)))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
                .map_err(text)?
                .label(method.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, colour.filled())))
                .map_err(text)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 15))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(text)
    }
}

impl Figure for ErrorFigure {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String> {
        root.fill(&WHITE).map_err(text)?;
        let (left, right) = root.split_horizontally(root.dim_in_pixel().0 / 2);
        self.panel(&left, "translation error", "t_rel (m/m)", |l| l.t_rel)?;
        self.panel(&right, "rotation error", "r_rel (deg/m)", |l| l.r_rel)
    }
}

/// t_rel and r_rel against segment length, pooled over the sequences, one line per method.
pub fn error_vs_length(stem: &Path, rows: &[MethodReport]) -> Result<Vec<PathBuf>> {
    let series = rows
        .iter()
        .enumerate()
        .map(|(i, r)| ErrorSeries {
            method: r.method.clone(),
            colour: PALETTE[i % PALETTE.len()],
            per_length: r.report.per_length.clone(),
        })
        .collect();
    let lengths = rows
        .first()
        .map(|r| r.report.protocol.segment_lengths_m.clone())
        .unwrap_or_default();
    save(stem, (1400, 600), &ErrorFigure { series, lengths })
}
