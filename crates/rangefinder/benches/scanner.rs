//! Rangefinder benchmarks on a rendered factory frame: the polar scanner, histogram training,
//! and the range-model fits.
#![allow(clippy::expect_used)] // a benchmark of shipped scenarios: failing loudly is right

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rangefinder::{
    CalibrationSample, ColourHistogram, ColourLayout, ColourSpace, LaserScanView, LookupTable, PolarScanner,
    RangeModel, RangeScan, ScannerParams, TrainingPixels, fit_alpha,
};
use std::hint::black_box;
use world::{Simulation, parse_scenario};

const FACTORY: &str = include_str!("../../../scenarios/factory.toml");

fn view(s: &world::LaserScan) -> LaserScanView<'_> {
    LaserScanView {
        angle_min_rad: s.angle_min_rad,
        angle_increment_rad: s.angle_increment_rad,
        ranges_m: &s.ranges_m,
        max_range_m: s.max_range_m,
    }
}

fn benches(c: &mut Criterion) {
    let mut sim = Simulation::new(parse_scenario(FACTORY, "factory.toml").expect("scenario"));
    let camera = *sim.robots[0].camera();
    let g = camera.geometry;
    let stride = g.packed_stride_bytes();
    let mut frames = Vec::new();
    for k in [20u64, 60, 100] {
        let mut frame = vec![0u8; g.packed_frame_bytes()];
        sim.render_frame(0, k, &mut frame, stride, None).expect("render");
        frames.push((frame, sim.laser_scan(0, k).expect("laser")));
    }
    let training = TrainingPixels::new(&camera, stride, 3.8);
    let mut pixels = Vec::new();
    let n = training
        .collect(&frames[0].0, &view(&frames[0].1), 0.1, &mut pixels)
        .expect("collect");
    let mut group = c.benchmark_group("histogram_training");
    group.throughput(Throughput::Elements(n as u64));
    group.bench_function("collect_and_add_one_frame", |b| {
        b.iter(|| {
            let mut h = ColourHistogram::new(16).expect("layout");
            pixels.clear();
            training
                .collect(black_box(&frames[0].0), &view(&frames[0].1), 0.1, &mut pixels)
                .expect("collect");
            h.add_pixels(pixels.iter().copied());
            h
        })
    });
    group.finish();

    let mut histogram = ColourHistogram::new(16).expect("layout");
    histogram.add_pixels(pixels.iter().copied());
    let classifier = histogram.classifier(0.01).expect("classifier");
    let model = RangeModel::Equiangular {
        viewpoint_height_m: 0.931,
        alpha_px_per_rad: 216.0,
    };
    let scanner = PolarScanner::new(g, stride, &model, ScannerParams::default()).expect("scanner");
    let (mut radii, mut scan) = (Vec::new(), RangeScan::default());
    c.bench_function("scanner_1024x768_table1", |b| {
        b.iter(|| {
            scanner
                .scan(black_box(&frames[1].0), &classifier, &model, &mut radii, &mut scan)
                .expect("scan")
        })
    });
    // The same frame in other layouts, read in place (issue 12: within 10 % of packed RGB8).
    for (name, format, pad) in [
        ("bgr8", omnicam::PixelFormat::Bgr8, 0),
        ("rgb8_padded64", omnicam::PixelFormat::Rgb8, 64),
        ("bgr8_padded64", omnicam::PixelFormat::Bgr8, 64),
        ("bgra8", omnicam::PixelFormat::Bgra8, 0),
        ("yuyv", omnicam::PixelFormat::Yuyv, 0),
    ] {
        let stride_in = format.row_bytes(g.width_px) + pad;
        let pixels = omnicam::pixel::from_rgb8(&frames[1].0, g.width_px, g.height_px, format, stride_in);
        let laid = scanner.relaid(stride_in, format).expect("relaid");
        c.bench_function(&format!("scanner_1024x768_table1/{name}"), |b| {
            b.iter(|| {
                laid.scan(black_box(&pixels), &classifier, &model, &mut radii, &mut scan)
                    .expect("scan")
            })
        });
    }
    // What the YUYV frame holds, as packed RGB8: the YUYV figure's cost less the conversion
    // (its chroma sharing moves colours across bins, and with them the filters' work).
    let yuyv_stride = omnicam::PixelFormat::Yuyv.row_bytes(g.width_px);
    let yuyv = omnicam::pixel::from_rgb8(
        &frames[1].0,
        g.width_px,
        g.height_px,
        omnicam::PixelFormat::Yuyv,
        yuyv_stride,
    );
    let held = omnicam::pixel::to_rgb8(&yuyv, g.width_px, g.height_px, omnicam::PixelFormat::Yuyv, yuyv_stride);
    c.bench_function("scanner_1024x768_table1/rgb8_of_yuyv", |b| {
        b.iter(|| {
            scanner
                .scan(black_box(&held), &classifier, &model, &mut radii, &mut scan)
                .expect("scan")
        })
    });
    // The same scan with every other colour space's classifier (a 2^18-entry RGB table).
    for space in [ColourSpace::Chromaticity, ColourSpace::Hsv, ColourSpace::C1c2c3] {
        let mut h = ColourHistogram::with_layout(ColourLayout {
            space,
            bins_per_channel: 8,
        })
        .expect("layout");
        h.add_pixels(pixels.iter().copied());
        let other = h.classifier(0.01).expect("classifier");
        c.bench_function(&format!("scanner_1024x768_table1/{}", space.name()), |b| {
            b.iter(|| {
                scanner
                    .scan(black_box(&frames[1].0), &other, &model, &mut radii, &mut scan)
                    .expect("scan")
            })
        });
        c.bench_function(&format!("classifier_build/{}", space.name()), |b| {
            b.iter(|| h.classifier(black_box(0.01)).expect("classifier"))
        });
    }

    // The paper's defaults (RGB, 8 bins, θ 0.075) against what "auto" chooses in the factory
    // (HSV, two-class, N 20, K 2): the default's scanner cost before and after.
    let mut rgb8 = ColourHistogram::new(8).expect("layout");
    rgb8.add_pixels(pixels.iter().copied());
    let paper = rgb8.classifier(0.075).expect("classifier");
    c.bench_function("scanner_1024x768_default/paper_rgb8", |b| {
        b.iter(|| {
            scanner
                .scan(black_box(&frames[1].0), &paper, &model, &mut radii, &mut scan)
                .expect("scan")
        })
    });
    let layout = ColourLayout {
        space: ColourSpace::Hsv,
        bins_per_channel: 8,
    };
    let mut hsv = rangefinder::ColourModel::new(layout, rangefinder::FreeSpaceRule::two_class(1.0)).expect("layout");
    hsv.floor.add_pixels(pixels.iter().copied());
    let mut obstacles = Vec::new();
    training
        .collect_obstacles(&frames[0].0, &view(&frames[0].1), 0.1, &mut obstacles)
        .expect("collect");
    hsv.obstacles.add_pixels(obstacles.iter().copied());
    let auto_classifier = hsv.classifier().expect("classifier");
    let auto_scanner = PolarScanner::new(g, stride, &model, ScannerParams::default()).expect("scanner");
    c.bench_function("scanner_1024x768_default/auto_factory_hsv_two_class", |b| {
        b.iter(|| {
            auto_scanner
                .scan(black_box(&frames[1].0), &auto_classifier, &model, &mut radii, &mut scan)
                .expect("scan")
        })
    });
    // The same default model on the frame as a YUYV camera sends it, and what its (Y, U, V)
    // table costs to make (once per classifier, on the first YUYV frame after a change).
    let yuyv_scanner = auto_scanner
        .relaid(yuyv_stride, omnicam::PixelFormat::Yuyv)
        .expect("relaid");
    c.bench_function("scanner_1024x768_default/auto_factory_hsv_two_class_yuyv", |b| {
        b.iter(|| {
            yuyv_scanner
                .scan(black_box(&yuyv), &auto_classifier, &model, &mut radii, &mut scan)
                .expect("scan")
        })
    });
    // The first YUYV frame after the classifier changed: the table is made empty and fills
    // the rows this frame's colours need.
    c.bench_function(
        "scanner_1024x768_default/auto_factory_hsv_two_class_yuyv_first_frame",
        |b| {
            b.iter_batched(
                || hsv.classifier().expect("classifier"),
                |fresh| {
                    yuyv_scanner
                        .scan(black_box(&yuyv), &fresh, &model, &mut radii, &mut scan)
                        .expect("scan");
                    fresh
                },
                criterion::BatchSize::SmallInput,
            )
        },
    );

    // Calibration samples from the three frames (scans to the rim, as the trainer does).
    let rim = PolarScanner::with_radii(
        g,
        stride,
        ScannerParams::default(),
        g.self_mask_radius_px + 2.0,
        g.rim_radius_px,
    )
    .expect("scanner");
    let mut samples = Vec::new();
    for (frame, laser) in &frames {
        rim.hit_radii(frame, &classifier, &mut radii).expect("radii");
        for (beam, &d) in laser.ranges_m.iter().enumerate() {
            let line = (laser
                .bearing_rad(beam)
                .rem_euclid(std::f64::consts::TAU)
                .to_degrees()
                .round() as usize)
                % 360;
            if let (Some(radius_px), true) = (radii[line], d < 3.8) {
                samples.push(CalibrationSample {
                    radius_px,
                    distance_m: d,
                });
            }
        }
    }
    c.bench_function(&format!("fit_alpha_{}_samples", samples.len()), |b| {
        b.iter(|| fit_alpha(black_box(&samples), 0.931).expect("fit"))
    });
    c.bench_function(&format!("fit_lookup_table_{}_samples", samples.len()), |b| {
        b.iter(|| LookupTable::fit(black_box(&samples), 0.931).expect("fit"))
    });
}

criterion_group!(rangefinder_benches, benches);
criterion_main!(rangefinder_benches);
