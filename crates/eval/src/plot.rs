//! Small PNG plots (figures 9 and 10) drawn without a plotting library: bars, a 2-D histogram,
//! axes and numeric tick labels in a built-in 5x7 font. Titles and axis names go in the report.

use image::{Rgb, RgbImage};

const WIDTH: u32 = 720;
const HEIGHT: u32 = 440;
const LEFT: u32 = 70;
const RIGHT: u32 = 20;
const TOP: u32 = 20;
const BOTTOM: u32 = 50;

fn glyph(c: char) -> [u8; 7] {
    match c {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        'm' => [0, 0, 0x1A, 0x15, 0x15, 0x11, 0x11],
        _ => [0; 7],
    }
}

/// Draws `text` with its top-left corner at (x, y), `scale` pixels per font pixel.
pub fn draw_text(image: &mut RgbImage, x: i64, y: i64, text: &str, scale: u32, colour: Rgb<u8>) {
    for (k, c) in text.chars().enumerate() {
        let rows = glyph(c);
        for (row, bits) in rows.iter().enumerate() {
            for col in 0..5 {
                if bits & (0x10 >> col) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let px = x + (k as i64 * 6 + col) * i64::from(scale) + i64::from(dx);
                        let py = y + row as i64 * i64::from(scale) + i64::from(dy);
                        if px >= 0 && py >= 0 && (px as u32) < image.width() && (py as u32) < image.height() {
                            image.put_pixel(px as u32, py as u32, colour);
                        }
                    }
                }
            }
        }
    }
}

struct Frame {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Frame {
    fn px(&self, x: f64) -> f64 {
        f64::from(LEFT) + (x - self.x0) / (self.x1 - self.x0) * f64::from(WIDTH - LEFT - RIGHT)
    }
    fn py(&self, y: f64) -> f64 {
        f64::from(HEIGHT - BOTTOM) - (y - self.y0) / (self.y1 - self.y0) * f64::from(HEIGHT - TOP - BOTTOM)
    }
}

fn label(value: f64) -> String {
    if value.abs() >= 100.0 || value.fract() == 0.0 {
        format!("{value:.0}")
    } else {
        format!("{value:.2}")
    }
}

fn axes(image: &mut RgbImage, f: &Frame, x_ticks: &[f64], y_ticks: &[f64]) {
    let black = Rgb([0, 0, 0]);
    let grey = Rgb([215, 215, 215]);
    for &t in y_ticks {
        let y = f.py(t).round() as u32;
        for x in LEFT..WIDTH - RIGHT {
            image.put_pixel(x, y.min(HEIGHT - 1), grey);
        }
        let text = label(t);
        draw_text(
            image,
            i64::from(LEFT) - 8 - 12 * text.len() as i64,
            i64::from(y) - 7,
            &text,
            2,
            black,
        );
    }
    for &t in x_ticks {
        let x = f.px(t).round() as u32;
        for y in TOP..HEIGHT - BOTTOM {
            image.put_pixel(x.min(WIDTH - 1), y, grey);
        }
        let text = label(t);
        draw_text(
            image,
            i64::from(x) - 6 * text.len() as i64,
            i64::from(HEIGHT - BOTTOM) + 10,
            &text,
            2,
            black,
        );
    }
    for x in LEFT..WIDTH - RIGHT {
        image.put_pixel(x, HEIGHT - BOTTOM, black);
    }
    for y in TOP..=HEIGHT - BOTTOM {
        image.put_pixel(LEFT, y, black);
    }
}

fn ticks(lo: f64, hi: f64, count: usize) -> Vec<f64> {
    let raw = (hi - lo) / count as f64;
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * magnitude)
        .find(|s| *s >= raw)
        .unwrap_or(raw);
    let mut t = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while t <= hi + 1e-9 {
        out.push(if t.abs() < 1e-12 { 0.0 } else { t });
        t += step;
    }
    out
}

/// Figure 9: a histogram of `values` over [lo, hi) in bins of `bin_width` (values outside are
/// left out, as the paper does beyond ±1 m).
pub fn histogram(values: &[f64], lo: f64, hi: f64, bin_width: f64) -> RgbImage {
    let bins = ((hi - lo) / bin_width).round().max(1.0) as usize;
    let mut counts = vec![0u64; bins];
    for v in values {
        if *v >= lo && *v < hi {
            counts[(((v - lo) / bin_width) as usize).min(bins - 1)] += 1;
        }
    }
    let max = counts.iter().copied().max().unwrap_or(0).max(1) as f64;
    let f = Frame {
        x0: lo,
        x1: hi,
        y0: 0.0,
        y1: max * 1.05,
    };
    let mut image = RgbImage::from_pixel(WIDTH, HEIGHT, Rgb([255, 255, 255]));
    axes(&mut image, &f, &ticks(lo, hi, 8), &ticks(0.0, max * 1.05, 5));
    for (i, &c) in counts.iter().enumerate() {
        let (x0, x1) = (f.px(lo + i as f64 * bin_width), f.px(lo + (i + 1) as f64 * bin_width));
        let y = f.py(c as f64);
        for x in (x0.round() as u32 + 1)..(x1.round() as u32).max(x0.round() as u32 + 2) {
            for yy in (y.round() as u32)..(HEIGHT - BOTTOM) {
                image.put_pixel(x.min(WIDTH - 1), yy, Rgb([40, 90, 180]));
            }
        }
    }
    image
}

/// Figure 10: a 2-D histogram of points (x, y), darker = more (log scale).
pub fn heatmap(points: &[(f64, f64)], x_range: (f64, f64), y_range: (f64, f64), cell: (f64, f64)) -> RgbImage {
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
    let max = (counts.iter().copied().max().unwrap_or(0) as f64 + 1.0).ln().max(1e-9);
    let f = Frame {
        x0: x_range.0,
        x1: x_range.1,
        y0: y_range.0,
        y1: y_range.1,
    };
    let mut image = RgbImage::from_pixel(WIDTH, HEIGHT, Rgb([255, 255, 255]));
    axes(
        &mut image,
        &f,
        &ticks(x_range.0, x_range.1, 8),
        &ticks(y_range.0, y_range.1, 6),
    );
    for j in 0..ny {
        for i in 0..nx {
            let c = counts[j * nx + i];
            if c == 0 {
                continue;
            }
            let t = (c as f64 + 1.0).ln() / max;
            let colour = Rgb([
                (230.0 * (1.0 - t)) as u8,
                (230.0 * (1.0 - t) + 10.0) as u8,
                (255.0 - 120.0 * t) as u8,
            ]);
            let (x0, x1) = (
                f.px(x_range.0 + i as f64 * cell.0),
                f.px(x_range.0 + (i + 1) as f64 * cell.0),
            );
            let (y1, y0) = (
                f.py(y_range.0 + j as f64 * cell.1),
                f.py(y_range.0 + (j + 1) as f64 * cell.1),
            );
            for x in x0.round() as u32..x1.round() as u32 {
                for y in y0.round() as u32..y1.round() as u32 {
                    image.put_pixel(x.min(WIDTH - 1), y.min(HEIGHT - 1), colour);
                }
            }
        }
    }
    image
}
