//! The plots draw what they are given, with their text, and survive bad numbers.

use crate::plot::{HEIGHT_PX, Labels, LegendAt, PALETTE, Series, WIDTH_PX, XAxis, cdf, heatmap, histogram, lines};
use image::RgbImage;
use plotters::style::RGBColor;

fn labels() -> Labels<'static> {
    Labels {
        title: "A title",
        x: "distance (m)",
        y: "count",
    }
}

fn count_colour(image: &RgbImage, c: RGBColor) -> usize {
    image.pixels().filter(|p| p.0 == [c.0, c.1, c.2]).count()
}

/// Dark pixels (text, axes) in the rows `rows`.
fn dark_in_rows(image: &RgbImage, rows: std::ops::Range<u32>) -> usize {
    rows.flat_map(|y| (0..image.width()).map(move |x| (x, y)))
        .filter(|&(x, y)| image.get_pixel(x, y).0.iter().all(|&v| v < 90))
        .count()
}

#[test]
fn a_line_plot_has_its_title_its_axis_titles_and_one_colour_per_series() {
    let series = vec![
        Series {
            name: "first".into(),
            points: (0..50).map(|i| (f64::from(i), f64::from(i))).collect(),
        },
        Series {
            name: "second".into(),
            points: (0..50).map(|i| (f64::from(i), 50.0 - f64::from(i))).collect(),
        },
    ];
    let image = lines(labels(), &series, XAxis::Linear, None, LegendAt::LowerRight).unwrap();
    assert_eq!(image.dimensions(), (WIDTH_PX, HEIGHT_PX));
    assert!(count_colour(&image, PALETTE[0]) > 200, "first series missing");
    assert!(count_colour(&image, PALETTE[1]) > 200, "second series missing");
    assert_eq!(count_colour(&image, PALETTE[2]), 0, "a third colour without a series");
    // The title is drawn in the band above the chart; without the font it would be empty.
    assert!(dark_in_rows(&image, 0..40) > 100, "no title text");
    // The x axis title sits under the tick labels.
    assert!(dark_in_rows(&image, HEIGHT_PX - 30..HEIGHT_PX) > 50, "no x axis title");
    // A different title draws different pixels.
    let other = lines(
        Labels {
            title: "Another, longer title",
            ..labels()
        },
        &series,
        XAxis::Linear,
        None,
        LegendAt::UpperLeft,
    )
    .unwrap();
    assert_ne!(dark_in_rows(&image, 0..40), dark_in_rows(&other, 0..40));
}

#[test]
fn bad_numbers_and_empty_data_draw_an_empty_plot_without_panicking() {
    let series = vec![Series {
        name: "nan".into(),
        points: vec![(f64::NAN, 1.0), (1.0, f64::INFINITY), (-1.0, 2.0)],
    }];
    lines(labels(), &series, XAxis::Log, None, LegendAt::LowerRight).unwrap();
    lines(labels(), &[], XAxis::Linear, None, LegendAt::LowerRight).unwrap();
    histogram(labels(), &[f64::NAN, 5.0, -0.5], -1.0, 1.0, 0.02).unwrap();
    heatmap(labels(), &[], (0.0, 4.0), (-1.0, 2.5), (0.05, 0.025), "beams").unwrap();
}

#[test]
fn the_histogram_bars_grow_with_their_counts() {
    let few = histogram(labels(), &[0.1; 10], -1.0, 1.0, 0.1).unwrap();
    let many: Vec<f64> = (0..400).map(|i| -0.95 + f64::from(i % 19) * 0.1).collect();
    let spread = histogram(labels(), &many, -1.0, 1.0, 0.1).unwrap();
    // One full-height bar against nineteen full-height bars.
    assert!(count_colour(&spread, PALETTE[0]) > 10 * count_colour(&few, PALETTE[0]) / 2);
}

#[test]
fn the_cdf_climbs_to_one_over_sorted_finite_samples() {
    let points = cdf(vec![3.0, f64::NAN, 1.0, 2.0, 4.0], 100);
    assert_eq!(points, vec![(1.0, 0.25), (2.0, 0.5), (3.0, 0.75), (4.0, 1.0)]);
    let thinned = cdf((0..10_000).map(f64::from).collect(), 100);
    assert!(thinned.len() <= 101, "{}", thinned.len());
    assert_eq!(thinned.last(), Some(&(9999.0, 1.0)));
    assert!(cdf(Vec::new(), 10).is_empty());
}
