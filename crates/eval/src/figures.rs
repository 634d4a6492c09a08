//! The paper's figures as images: figure 1 (training data), figure 9 (histogram of
//! differences), figure 10 (difference against reference distance).

use crate::AccuracyReport;
use crate::plot::{Labels, PlotError, heatmap, histogram};
use image::{Rgb, RgbImage};
use omnicam::{BirdsEyeError, BirdsEyeView, Omnicam, birds_eye_view};
use rangefinder::LaserScanView;

/// The three images of figure 1 for one trainer frame: the bird's-eye view cut to the laser's
/// field of view, the laser's free space, and their combination (the training pixels).
#[derive(Debug)]
pub struct Figure1 {
    /// (a) bird's-eye view, black outside the laser's field of view.
    pub birdseye_fov: RgbImage,
    /// (b) laser free space: white free, black occupied or unseen.
    pub laser_free: RgbImage,
    /// (c) the bird's-eye view where the laser says free: the training pixels.
    pub combined: RgbImage,
}

/// Builds figure 1 from a frame (RGB8, `stride` bytes per row) and the laser scan taken with it.
pub fn figure1(
    camera: &Omnicam,
    frame: &[u8],
    stride: usize,
    laser: &LaserScanView<'_>,
    margin_m: f64,
    view: BirdsEyeView,
) -> Result<Figure1, BirdsEyeError> {
    let size = view.size_px;
    let mut bev = vec![0u8; size as usize * size as usize * 3];
    birds_eye_view(camera, frame, stride, view, &mut bev)?;
    let mut birdseye_fov = RgbImage::new(size, size);
    let mut laser_free = RgbImage::new(size, size);
    let mut combined = RgbImage::new(size, size);
    for row in 0..size {
        for col in 0..size {
            let (x, y) = view.floor_point_m(col, row);
            let i = (row as usize * size as usize + col as usize) * 3;
            let colour = Rgb([bev[i], bev[i + 1], bev[i + 2]]);
            match laser.is_free(x.hypot(y), y.atan2(x), margin_m) {
                None => {}
                Some(free) => {
                    birdseye_fov.put_pixel(col, row, colour);
                    if free {
                        laser_free.put_pixel(col, row, Rgb([255, 255, 255]));
                        combined.put_pixel(col, row, colour);
                    }
                }
            }
        }
    }
    Ok(Figure1 {
        birdseye_fov,
        laser_free,
        combined,
    })
}

/// Figure 9: histogram of laser - omnicam differences within ±1 m (2 cm bins).
pub fn figure9(pairs: &[(f64, f64)], model: &str) -> Result<RgbImage, PlotError> {
    let diffs: Vec<f64> = pairs.iter().map(|p| p.1).collect();
    let title = format!("Fig. 9: laser − omnicam distance ({model} range model)");
    histogram(
        Labels {
            title: &title,
            x: "laser − omnicam distance (m)",
            y: "beams per 2 cm bin",
        },
        &diffs,
        -1.0,
        1.0,
        0.02,
    )
}

/// Figure 10: laser - omnicam difference (y, -1..2.5 m) against the laser distance (x, 0..4 m).
pub fn figure10(pairs: &[(f64, f64)], model: &str) -> Result<RgbImage, PlotError> {
    let title = format!("Fig. 10: difference against distance ({model} range model)");
    heatmap(
        Labels {
            title: &title,
            x: "laser distance (m)",
            y: "laser − omnicam distance (m)",
        },
        pairs,
        (0.0, 4.0),
        (-1.0, 2.5),
        (0.05, 0.025),
        "beams",
    )
}

/// Both figures for both range models of a report: (file name, image).
pub fn accuracy_figures(report: &AccuracyReport) -> Result<Vec<(&'static str, RgbImage)>, PlotError> {
    Ok(vec![
        ("fig9_histogram_eq6.png", figure9(&report.eq6_laser_pairs, "eq. 6")?),
        (
            "fig9_histogram_lookup.png",
            figure9(&report.lookup_laser_pairs, "lookup table")?,
        ),
        (
            "fig10_difference_vs_distance_eq6.png",
            figure10(&report.eq6_laser_pairs, "eq. 6")?,
        ),
        (
            "fig10_difference_vs_distance_lookup.png",
            figure10(&report.lookup_laser_pairs, "lookup table")?,
        ),
    ])
}

/// Figure 2b: the omnicam frame with its scanlines (thin, up to the hit), the hits (red), and
/// where the laser's ranges fall under the lookup-table model (green), on the laser's bearings.
pub fn figure2(
    camera: &Omnicam,
    frame: &[u8],
    scan: &rangefinder::RangeScan,
    laser: &LaserScanView<'_>,
    model: &rangefinder::RangeModel,
) -> RgbImage {
    let g = camera.geometry;
    let mut image = RgbImage::from_raw(g.width_px, g.height_px, frame[..g.packed_frame_bytes()].to_vec())
        .unwrap_or_else(|| RgbImage::new(g.width_px, g.height_px));
    let dot = |image: &mut RgbImage, r: f64, bearing: f64, colour: Rgb<u8>, size: i64| {
        let [u, v] = g.polar_to_image(r, bearing);
        for dy in -size..=size {
            for dx in -size..=size {
                let (x, y) = (u as i64 + dx, v as i64 + dy);
                if x >= 0 && y >= 0 && (x as u32) < g.width_px && (y as u32) < g.height_px {
                    image.put_pixel(x as u32, y as u32, colour);
                }
            }
        }
    };
    for i in 0..scan.len() {
        let end = if scan.hit_radius_px[i].is_nan() {
            model.radius_px(scan.range_m[i])
        } else {
            scan.hit_radius_px[i]
        };
        let mut r = g.self_mask_radius_px;
        while r < end {
            if i % 4 == 0 {
                dot(&mut image, r, scan.bearing_rad[i], Rgb([255, 255, 0]), 0);
            }
            r += 1.0;
        }
        let colour = match scan.flag[i] {
            rangefinder::BeamFlag::Hit => Rgb([255, 0, 0]),
            rangefinder::BeamFlag::Rejected => Rgb([255, 0, 255]),
            _ => continue,
        };
        dot(&mut image, scan.hit_radius_px[i], scan.bearing_rad[i], colour, 1);
    }
    for (beam, &d) in laser.ranges_m.iter().enumerate() {
        if d < 3.9 {
            let bearing = laser.angle_min_rad + beam as f64 * laser.angle_increment_rad;
            dot(&mut image, model.radius_px(d), bearing, Rgb([0, 255, 0]), 1);
        }
    }
    image
}
