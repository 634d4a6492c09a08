//! PNG plots drawn with `plotters` (bitmap backend) in DejaVu Sans, shipped in `assets/` so a
//! machine without fonts draws the same text. Every plot carries a title, axis titles with
//! units and, where colours mean something, a legend.

use image::RgbImage;
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::prelude::*;
use std::ops::Range;
use std::sync::OnceLock;

/// Width of every plot, pixels.
pub const WIDTH_PX: u32 = 900;
/// Height of every plot, pixels.
pub const HEIGHT_PX: u32 = 540;

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Ten distinguishable colours (matplotlib's "tab10"), series `i` takes `PALETTE[i % 10]`.
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// A plot could not be drawn.
#[derive(Debug, Clone, thiserror::Error)]
#[error("plot `{title}`: {message}")]
pub struct PlotError {
    /// The plot's title.
    pub title: String,
    /// What went wrong.
    pub message: String,
}

/// Title and axis titles (with units) of a plot.
#[derive(Debug, Clone, Copy)]
pub struct Labels<'a> {
    /// Above the plot.
    pub title: &'a str,
    /// Under the x axis, with its unit: "time since the first merge (s)".
    pub x: &'a str,
    /// Beside the y axis, with its unit.
    pub y: &'a str,
}

/// One named line.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Its legend entry.
    pub name: String,
    /// (x, y) in drawing order.
    pub points: Vec<(f64, f64)>,
}

/// The x axis of a line plot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum XAxis {
    /// Linear over the data.
    Linear,
    /// Logarithmic over the data (values ≤ 0 are left out).
    Log,
}

fn font_ready() -> Result<(), String> {
    static READY: OnceLock<Result<(), String>> = OnceLock::new();
    READY
        .get_or_init(|| {
            // Registered as the default family, so every text plotters draws uses it.
            plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
                .map_err(|_| "the shipped DejaVu Sans does not load".to_owned())
        })
        .clone()
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Draws into a white RGB canvas of the plot size.
fn canvas(title: &str, draw: impl FnOnce(&Area<'_>) -> Result<(), String>) -> Result<RgbImage, PlotError> {
    let error = |message: String| PlotError {
        title: title.to_owned(),
        message,
    };
    font_ready().map_err(error)?;
    let mut pixels = vec![255u8; WIDTH_PX as usize * HEIGHT_PX as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (WIDTH_PX, HEIGHT_PX)).into_drawing_area();
        draw(&root).map_err(error)?;
        root.present().map_err(|e| error(e.to_string()))?;
    }
    RgbImage::from_raw(WIDTH_PX, HEIGHT_PX, pixels).ok_or_else(|| error("canvas size".to_owned()))
}

fn text<T, E: std::fmt::Display>(r: Result<T, E>) -> Result<T, String> {
    r.map_err(|e| e.to_string())
}

/// The range of `values` widened by 5 % (and to a unit span if they are all equal).
fn padded(lo: f64, hi: f64) -> Range<f64> {
    if !(lo.is_finite() && hi.is_finite()) {
        return 0.0..1.0;
    }
    let span = if hi > lo { hi - lo } else { 1.0 };
    (lo - 0.05 * span)..(hi + 0.05 * span)
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
}

/// Where a line plot's legend goes: the corner its data leaves emptiest.
pub use plotters::chart::SeriesLabelPosition as LegendAt;

/// A chart on `DB` with x and y coordinates `X`, `Y`.
type Chart<'a, DB, X, Y> = ChartContext<'a, DB, Cartesian2d<X, Y>>;

/// A white canvas with the title, the axes, their titles and tick labels.
fn framed_chart<'a, DB, X, Y>(
    root: &'a DrawingArea<DB, Shift>,
    labels: Labels<'_>,
    x: X,
    y: Y,
) -> Result<Chart<'a, DB, X::CoordDescType, Y::CoordDescType>, String>
where
    DB: DrawingBackend + 'a,
    X: AsRangedCoord,
    Y: AsRangedCoord,
    X::CoordDescType: ValueFormatter<X::Value>,
    Y::CoordDescType: ValueFormatter<Y::Value>,
{
    text(root.fill(&WHITE))?;
    let mut chart = text(
        ChartBuilder::on(root)
            .caption(labels.title, ("sans-serif", 22))
            .margin(14)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(x, y),
    )?;
    text(
        chart
            .configure_mesh()
            .x_desc(labels.x)
            .y_desc(labels.y)
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw(),
    )?;
    Ok(chart)
}

/// The legend box of the series drawn so far.
fn draw_legend<'a, DB, X, Y>(chart: &mut Chart<'a, DB, X, Y>, at: LegendAt) -> Result<(), String>
where
    DB: DrawingBackend + 'a,
    X: Ranged,
    Y: Ranged,
{
    text(
        chart
            .configure_series_labels()
            .position(at)
            .background_style(WHITE.mix(0.88))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw(),
    )
}

/// Lines, one colour and legend entry per series. `y_range`: `None` for the data's.
pub fn lines(
    labels: Labels<'_>,
    series: &[Series],
    x_axis: XAxis,
    y_range: Option<Range<f64>>,
    legend: LegendAt,
) -> Result<RgbImage, PlotError> {
    let finite = |s: &Series| -> Vec<(f64, f64)> {
        s.points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite() && (x_axis == XAxis::Linear || *x > 0.0))
            .collect()
    };
    let kept: Vec<(String, Vec<(f64, f64)>)> = series.iter().map(|s| (s.name.clone(), finite(s))).collect();
    let (x_lo, x_hi) = bounds(kept.iter().flat_map(|s| s.1.iter().map(|p| p.0)));
    let y = y_range.unwrap_or_else(|| {
        let (lo, hi) = bounds(kept.iter().flat_map(|s| s.1.iter().map(|p| p.1)));
        padded(lo.min(0.0), hi)
    });
    canvas(labels.title, |root| match x_axis {
        XAxis::Linear => line_chart(root, labels, padded(x_lo, x_hi), y, &kept, legend),
        XAxis::Log => {
            let (lo, hi) = if x_lo.is_finite() {
                (x_lo, x_hi.max(x_lo * 10.0))
            } else {
                (0.1, 10.0)
            };
            line_chart(root, labels, (lo / 1.2..hi * 1.2).log_scale(), y, &kept, legend)
        }
    })
}

fn line_chart<X>(
    root: &Area<'_>,
    labels: Labels<'_>,
    x: X,
    y: Range<f64>,
    series: &[(String, Vec<(f64, f64)>)],
    legend: LegendAt,
) -> Result<(), String>
where
    X: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
{
    let mut chart = framed_chart(root, labels, x, y)?;
    for (i, (name, points)) in series.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        text(chart.draw_series(LineSeries::new(points.iter().copied(), colour.stroke_width(2))))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], colour.stroke_width(3)));
    }
    if !series.is_empty() {
        draw_legend(&mut chart, legend)?;
    }
    Ok(())
}

/// A histogram of `values` over [lo, hi) in bins of `bin_width` (values outside are left out
/// and counted in the legend).
pub fn histogram(labels: Labels<'_>, values: &[f64], lo: f64, hi: f64, bin_width: f64) -> Result<RgbImage, PlotError> {
    let bins = ((hi - lo) / bin_width).round().max(1.0) as usize;
    let mut counts = vec![0u64; bins];
    for v in values.iter().filter(|v| **v >= lo && **v < hi) {
        counts[(((v - lo) / bin_width) as usize).min(bins - 1)] += 1;
    }
    let inside: u64 = counts.iter().sum();
    let max = counts.iter().copied().max().unwrap_or(0).max(1) as f64;
    let legend = format!("{inside} of {} within [{lo}, {hi}), bins of {bin_width}", values.len());
    canvas(labels.title, |root| {
        let mut chart = framed_chart(root, labels, lo..hi, 0.0..max * 1.08)?;
        let colour = PALETTE[0];
        let bars = counts.iter().enumerate().map(|(i, &c)| {
            let x0 = lo + i as f64 * bin_width;
            Rectangle::new([(x0, 0.0), (x0 + bin_width, c as f64)], colour.filled())
        });
        text(chart.draw_series(bars))?
            .label(legend.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], colour.filled()));
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight)
    })
}

/// The colour of a heat-map cell holding `count` of at most `max` points (log scale).
fn heat(count: u64, max: u64) -> RGBColor {
    let t = ((count as f64).ln_1p() / (max as f64).ln_1p().max(1e-9)).clamp(0.0, 1.0);
    RGBColor(
        (230.0 * (1.0 - t)) as u8,
        (230.0 * (1.0 - t) + 10.0) as u8,
        (255.0 - 120.0 * t) as u8,
    )
}

/// A 2-D histogram of points (x, y) in cells of `cell`: darker = more, on a log scale whose
/// key is the legend (`unit`: what a cell counts, "pairs").
pub fn heatmap(
    labels: Labels<'_>,
    points: &[(f64, f64)],
    x_range: (f64, f64),
    y_range: (f64, f64),
    cell: (f64, f64),
    unit: &str,
) -> Result<RgbImage, PlotError> {
    let nx = ((x_range.1 - x_range.0) / cell.0).round().max(1.0) as usize;
    let ny = ((y_range.1 - y_range.0) / cell.1).round().max(1.0) as usize;
    let mut counts = vec![0u64; nx * ny];
    for &(x, y) in points {
        if x >= x_range.0 && x < x_range.1 && y >= y_range.0 && y < y_range.1 {
            let i = (((x - x_range.0) / cell.0) as usize).min(nx - 1);
            let j = (((y - y_range.0) / cell.1) as usize).min(ny - 1);
            counts[j * nx + i] += 1;
        }
    }
    let max = counts.iter().copied().max().unwrap_or(0).max(1);
    let mut keys: Vec<u64> = [1, 10, 100, 1000, 10_000].into_iter().filter(|k| *k < max).collect();
    keys.push(max);
    canvas(labels.title, |root| {
        let mut chart = framed_chart(root, labels, x_range.0..x_range.1, y_range.0..y_range.1)?;
        let cells = (0..ny).flat_map(|j| (0..nx).map(move |i| (i, j))).filter_map(|(i, j)| {
            let c = counts[j * nx + i];
            let x0 = x_range.0 + i as f64 * cell.0;
            let y0 = y_range.0 + j as f64 * cell.1;
            (c > 0).then(|| Rectangle::new([(x0, y0), (x0 + cell.0, y0 + cell.1)], heat(c, max).filled()))
        });
        text(chart.draw_series(cells))?;
        for key in keys {
            let colour = heat(key, max);
            let name = format!("{unit} per cell: {key}");
            text(chart.draw_series(std::iter::empty::<Rectangle<(f64, f64)>>()))?
                .label(name)
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], colour.filled()));
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight)
    })
}

/// The empirical CDF of `samples` (non-finite ones left out): (value, fraction ≤ value), at
/// most `max_points` points plus the last.
pub fn cdf(mut samples: Vec<f64>, max_points: usize) -> Vec<(f64, f64)> {
    samples.retain(|v| v.is_finite());
    samples.sort_unstable_by(f64::total_cmp);
    let n = samples.len();
    let step = n.div_ceil(max_points.max(1)).max(1);
    let mut out: Vec<(f64, f64)> = (0..n)
        .step_by(step)
        .map(|i| (samples[i], (i + 1) as f64 / n as f64))
        .collect();
    if let Some(&last) = samples.last()
        && out.last().map(|p| p.1) != Some(1.0)
    {
        out.push((last, 1.0));
    }
    out
}
