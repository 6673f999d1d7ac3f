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

/// A white figure split into a left and a right panel (translation, rotation).
type Panels<DB> = (DrawingArea<DB, Shift>, DrawingArea<DB, Shift>);

fn two_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
) -> std::result::Result<Panels<DB>, String> {
    root.fill(&WHITE).map_err(text)?;
    Ok(root.split_horizontally(root.dim_in_pixel().0 / 2))
}

/// The series labels of a chart in a framed, nearly opaque box.
fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    font_size: u32,
    position: SeriesLabelPosition,
) -> std::result::Result<(), String> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, font_size))
        .position(position)
        .draw()
        .map_err(text)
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
        legend(&mut chart, 16, SeriesLabelPosition::UpperLeft)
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
        legend(&mut chart, 15, SeriesLabelPosition::UpperRight)
    }
}

impl Figure for ErrorFigure {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String> {
        let (left, right) = two_panels(root)?;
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

/// One run's learning curves: t_rel / r_rel against training pairs seen.
#[derive(Debug, Clone, Default)]
pub struct Curve {
    /// The run's name in the legend.
    pub label: String,
    /// (pairs seen, t_rel, r_rel) on the validation sequences.
    pub validation: Vec<(f64, f64, f64)>,
    /// The same on the training-fit sequences (inference mode).
    pub fit: Vec<(f64, f64, f64)>,
}

/// A classical method's score on the validation or the fit sequences: a horizontal line.
#[derive(Debug, Clone)]
pub struct CurveLevel {
    /// The method (one colour per method).
    pub method: String,
    /// The legend's text, e.g. `icp-po2po (validation)`.
    pub label: String,
    /// True for the fit sequences (drawn dashed, as the fit curves).
    pub fit: bool,
    pub t_rel: f64,
    pub r_rel: f64,
}

struct CurveFigure {
    curves: Vec<Curve>,
    levels: Vec<CurveLevel>,
}

/// The level colours follow the methods (grey shades after the run palette's colours).
const LEVEL_PALETTE: [RGBColor; 4] = [
    RGBColor(90, 90, 90),
    RGBColor(0, 0, 128),
    RGBColor(170, 110, 40),
    RGBColor(0, 128, 128),
];

impl CurveFigure {
    fn panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        title: &str,
        y_desc: &str,
        pick: fn(&(f64, f64, f64)) -> f64,
        level: fn(&CurveLevel) -> f64,
    ) -> std::result::Result<(), String> {
        let points = || {
            self.curves
                .iter()
                .flat_map(|c| c.validation.iter().chain(&c.fit))
        };
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let xs: Vec<f64> = points().map(|p| p.0).filter(|&x| positive(x)).collect();
        let ys: Vec<f64> = points()
            .map(pick)
            .chain(self.levels.iter().map(level))
            .filter(|&y| positive(y))
            .collect();
        let min_max = |v: &[f64], lo: f64, hi: f64| {
            let (a, b) = v
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
            if a.is_finite() { (a, b) } else { (lo, hi) }
        };
        let (x0, x1) = min_max(&xs, 100.0, 1e5);
        let (y0, y1) = min_max(&ys, 0.01, 1.0);
        let x_range = (x0 / 1.3)..(x1.max(x0 * 2.0) * 1.3);
        let y_range = (y0 / 1.3)..(y1 * 1.5);
        // Labels at 1, 2 and 5 of each decade (plotters' own skip the decade below the first
        // power of ten in range).
        let ticks = |r: &std::ops::Range<f64>| -> Vec<f64> {
            let first = r.start.log10().floor() as i32;
            let last = r.end.log10().ceil() as i32;
            (first..=last)
                .flat_map(|e| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(e)))
                .filter(|v| r.contains(v))
                .collect()
        };
        let mut chart = ChartBuilder::on(area)
            .caption(title, (FONT, 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(75)
            .build_cartesian_2d(
                x_range.clone().log_scale().with_key_points(ticks(&x_range)),
                y_range.clone().log_scale().with_key_points(ticks(&y_range)),
            )
            .map_err(text)?;
        chart
            .configure_mesh()
            .x_desc("training pairs seen")
            .y_desc(y_desc)
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.3}"))
            .light_line_style(WHITE)
            .label_style((FONT, 15))
            .draw()
            .map_err(text)?;
        let ends = [x_range.start, x_range.end];
        let mut methods: Vec<&str> = Vec::new();
        for l in &self.levels {
            if !methods.contains(&l.method.as_str()) {
                methods.push(&l.method);
            }
        }
        for l in &self.levels {
            let m = methods.iter().position(|m| *m == l.method).unwrap_or(0);
            let colour = LEVEL_PALETTE[m % LEVEL_PALETTE.len()];
            let y = level(l);
            if !positive(y) {
                continue;
            }
            let line = ends.map(|x| (x, y));
            let style = colour.stroke_width(1);
            let series = chart
                .draw_series(DashedLineSeries::new(
                    line,
                    if l.fit { 4 } else { 14 },
                    6,
                    style,
                ))
                .map_err(text)?;
            series.label(l.label.as_str()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(1))
            });
        }
        for (i, c) in self.curves.iter().enumerate() {
            let colour = PALETTE[i % PALETTE.len()];
            for (fit, pts) in [(false, &c.validation), (true, &c.fit)] {
                let pts: Vec<(f64, f64)> = pts
                    .iter()
                    .map(|p| (p.0, pick(p)))
                    .filter(|&(x, y)| positive(x) && positive(y))
                    .collect();
                if pts.is_empty() {
                    continue;
                }
                let label = format!("{} ({})", c.label, if fit { "fit" } else { "validation" });
                let width = if fit { 1 } else { 2 };
                let series = if fit {
                    chart.draw_series(DashedLineSeries::new(
                        pts.iter().copied(),
                        5,
                        4,
                        colour.stroke_width(width),
                    ))
                } else {
                    chart.draw_series(LineSeries::new(
                        pts.iter().copied(),
                        colour.stroke_width(width),
                    ))
                }
                .map_err(text)?;
                series.label(label).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(width))
                });
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                    .map_err(text)?;
            }
        }
        legend(&mut chart, 13, SeriesLabelPosition::UpperRight)
    }
}

impl Figure for CurveFigure {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String> {
        let (left, right) = two_panels(root)?;
        self.panel(
            &left,
            "translation drift",
            "t_rel (m/m)",
            |p| p.1,
            |l| l.t_rel,
        )?;
        self.panel(
            &right,
            "rotation drift",
            "r_rel (deg/m)",
            |p| p.2,
            |l| l.r_rel,
        )
    }
}

/// Learning curves on log axes: each run's validation (solid) and training fit (dashed) against
/// pairs seen, the classical levels as horizontal dashed lines (long dashes: validation, short:
/// fit). Writes `<stem>.svg` and `<stem>.png`.
pub fn learning_curves(
    stem: &Path,
    curves: &[Curve],
    levels: &[CurveLevel],
) -> Result<Vec<PathBuf>> {
    save(
        stem,
        (1400, 650),
        &CurveFigure {
            curves: curves.to_vec(),
            levels: levels.to_vec(),
        },
    )
}
