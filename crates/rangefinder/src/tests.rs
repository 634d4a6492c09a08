//! The rangefinder on frames rendered by the simulator.

use crate::*;
use pose::Pose2;
use world::scene::CastScratch;
use world::{Simulation, ground_truth_range, parse_scenario};

/// A 6 m x 5 m room with a uniform grey floor and red walls, the robot at `(x, y)`.
fn room(model: &str, x: f64, y: f64) -> Simulation {
    let text = format!(
        r#"
[run]
seed = 3
frame_rate_hz = 1.0
[world]
name = "room"
sky_colour = [200, 220, 255]
[world.lighting]
ambient = 1.0
diffuse = 0.0
[world.floor]
texel_m = 0.005
[world.floor.material]
colour = [110, 110, 110]
noise_amplitude = 0.05
[[world.walls]]
points = [[-3.0, -2.5], [3.0, -2.5], [3.0, 2.5], [-3.0, 2.5], [-3.0, -2.5]]
height_m = 2.0
material = {{ colour = [180, 40, 40] }}
[[robots]]
id = "t"
role = "trainer"
start = {{ x_m = {x}, y_m = {y}, yaw_deg = 0.0 }}
route = {{ waypoints = [[{x}, {y}], [{x2}, {y}]], speed_m_s = 0.5 }}
[robots.camera]
model = {model}
width_px = 1024
height_px = 768
viewpoint_height_m = 0.931
rim_beta_deg = 100.0
self_mask_radius_px = 56.0
pixel_noise_sigma = 1.0
[robots.laser]
fov_deg = 360.0
beams = 360
range_noise_sigma_m = 0.0
"#,
        x2 = x + 0.5
    );
    Simulation::new(parse_scenario(&text, "room.toml").expect("room scenario"))
}

const EQUIANGULAR: &str = "{ equiangular = { alpha_px_per_rad = 250.0 } }";
const UNIFIED: &str = "{ unified = { xi = 0.9, gamma_px = 342.0 } }";

struct Frame {
    rgb: Vec<u8>,
    laser: Vec<f64>,
    truth: Vec<f64>,
}

/// Renders frame 0 and returns it with its laser scan (360 beams, beam i at i degrees) and the
/// ground-truth ranges on the same bearings.
fn frame(sim: &mut Simulation) -> Frame {
    let g = sim.robots[0].camera().geometry;
    let mut rgb = vec![0u8; g.packed_frame_bytes()];
    sim.render_frame(0, 0, &mut rgb, g.packed_stride_bytes(), None)
        .expect("render");
    let scan = sim.laser_scan(0, 0).expect("laser");
    let pose: Pose2 = sim.true_pose(0, 0);
    let (mut scratch, mut hits) = (CastScratch::default(), Vec::new());
    let truth = (0..360)
        .map(|i| {
            let b = f64::from(i).to_radians();
            ground_truth_range(&sim.world, pose, b, 30.0, &mut scratch, &mut hits).unwrap_or(f64::INFINITY)
        })
        .collect();
    // Reorder the laser (angle_min = -180 deg) to beam i at i degrees.
    let laser = (0..360)
        .map(|i| {
            let b = f64::from(i).to_radians();
            let k = ((b - scan.angle_min_rad) / scan.angle_increment_rad).round() as usize % 360;
            scan.ranges_m[k]
        })
        .collect();
    Frame { rgb, laser, truth }
}

impl Frame {
    /// The frame's laser sweep (beam i at i degrees, 360 beams) as the rangefinder sees it.
    fn laser_view(&self) -> LaserScanView<'_> {
        LaserScanView {
            angle_min_rad: 0.0,
            angle_increment_rad: 1f64.to_radians(),
            ranges_m: &self.laser,
            max_range_m: 19.8,
        }
    }
}

fn trained_classifier(sim: &Simulation, f: &Frame) -> FreeSpaceClassifier {
    let camera = sim.robots[0].camera();
    let training = TrainingPixels::new(camera, camera.geometry.packed_stride_bytes(), 3.8);
    let view = f.laser_view();
    let mut pixels = Vec::new();
    let n = training.collect(&f.rgb, &view, 0.1, &mut pixels).expect("collect");
    assert!(n > 10_000, "only {n} training pixels");
    let mut histogram = ColourHistogram::new(16).expect("layout");
    histogram.add_pixels(pixels);
    histogram.classifier(0.01).expect("classifier")
}

fn calibration_samples(sim: &Simulation, f: &Frame, classifier: &FreeSpaceClassifier) -> Vec<CalibrationSample> {
    let g = sim.robots[0].camera().geometry;
    let params = ScannerParams {
        rejection_m: None,
        ..ScannerParams::default()
    };
    let scanner = PolarScanner::with_radii(
        g,
        g.packed_stride_bytes(),
        params,
        g.self_mask_radius_px + 2.0,
        g.rim_radius_px,
    )
    .expect("scanner");
    let mut radii = Vec::new();
    scanner.hit_radii(&f.rgb, classifier, &mut radii).expect("radii");
    radii
        .iter()
        .zip(&f.laser)
        .filter_map(|(r, &d)| {
            r.map(|radius_px| CalibrationSample {
                radius_px,
                distance_m: d,
            })
        })
        .filter(|s| s.distance_m < 3.8)
        .collect()
}

#[test]
fn alpha_fit_recovers_an_equiangular_camera_within_half_a_percent() {
    let mut samples = Vec::new();
    let mut sim = room(EQUIANGULAR, 0.0, 0.0);
    let f = frame(&mut sim);
    let classifier = trained_classifier(&sim, &f);
    for (x, y) in [(0.0, 0.0), (1.2, 0.4), (-1.0, -0.8), (1.8, 1.2)] {
        let mut sim = room(EQUIANGULAR, x, y);
        let f = frame(&mut sim);
        samples.extend(calibration_samples(&sim, &f, &classifier));
    }
    assert!(samples.len() > 500, "{} samples", samples.len());
    let fit = fit_alpha(&samples, 0.931).expect("fit");
    let error = (fit.alpha_px_per_rad - 250.0).abs() / 250.0;
    assert!(
        error < 0.005,
        "alpha {:.2} vs 250 ({:.3} %), {fit:?}",
        fit.alpha_px_per_rad,
        100.0 * error
    );
}

#[test]
fn lookup_table_recovers_a_unified_camera_within_a_pixel_of_range() {
    let mut sim = room(UNIFIED, 0.0, 0.0);
    let f0 = frame(&mut sim);
    let classifier = trained_classifier(&sim, &f0);
    let mut samples = Vec::new();
    for (x, y) in [
        (0.0, 0.0),
        (1.2, 0.4),
        (-1.0, -0.8),
        (1.8, 1.2),
        (-2.0, 1.5),
        (0.5, -1.5),
    ] {
        let mut sim = room(UNIFIED, x, y);
        let f = frame(&mut sim);
        samples.extend(calibration_samples(&sim, &f, &classifier));
    }
    let table = LookupTable::fit(&samples, 0.931).expect("table");
    let camera = *sim.robots[0].camera();
    let (lo, hi) = (table.radius_px[0], table.radius_px[table.radius_px.len() - 1]);
    let mut worst = 0.0f64;
    let mut r = lo;
    while r <= hi {
        let truth = camera.floor_distance_m(r).expect("floor");
        let one_px = camera.floor_distance_m(r + 1.0).expect("floor") - truth;
        let err = (table.distance_m(r) - truth).abs() / one_px;
        worst = worst.max(err);
        r += 0.5;
    }
    assert!(
        worst <= 1.0,
        "lookup table off by {worst:.2} px worth of range over {lo:.0}..{hi:.0} px"
    );
    // Eq. 6 cannot do that on a hyperbolic mirror: its model error is several pixels' worth.
    let fit = fit_alpha(&samples, 0.931).expect("fit");
    assert!(
        fit.rms_m > 0.01,
        "eq. 6 fits a hyperbolic mirror suspiciously well: {fit:?}"
    );
}

/// A rendered frame of the room (equiangular mirror, α 250 px/rad), a classifier trained on it
/// and the packed-RGB8 scanner.
struct Setup {
    f: Frame,
    classifier: FreeSpaceClassifier,
    g: omnicam::ImageGeometry,
    model: RangeModel,
    scanner: PolarScanner,
}

fn equiangular_room() -> Setup {
    let mut sim = room(EQUIANGULAR, 0.3, -0.2);
    let f = frame(&mut sim);
    let classifier = trained_classifier(&sim, &f);
    let g = sim.robots[0].camera().geometry;
    let model = RangeModel::Equiangular {
        viewpoint_height_m: 0.931,
        alpha_px_per_rad: 250.0,
    };
    let scanner = PolarScanner::new(g, g.packed_stride_bytes(), &model, ScannerParams::default()).expect("scanner");
    Setup {
        f,
        classifier,
        g,
        model,
        scanner,
    }
}

#[test]
fn scan_of_a_rendered_room_matches_ground_truth_within_the_range_resolution() {
    let Setup {
        f,
        classifier,
        model,
        scanner,
        ..
    } = equiangular_room();
    let (mut radii, mut scan) = (Vec::new(), RangeScan::default());
    scanner
        .scan(&f.rgb, &classifier, &model, &mut radii, &mut scan)
        .expect("scan");
    assert_eq!(scan.len(), 360);
    let mut checked = 0;
    for i in 0..360 {
        let truth = f.truth[i];
        match scan.flag[i] {
            BeamFlag::Hit => {
                let r = model.radius_px(truth);
                let resolution = model.distance_m(r + 1.0) - truth;
                assert!(
                    (scan.range_m[i] - truth).abs() <= resolution,
                    "beam {i}: {:.3} m vs truth {truth:.3} m (resolution {resolution:.3} m)",
                    scan.range_m[i]
                );
                checked += 1;
            }
            BeamFlag::Max => assert!(
                truth > 3.8 - 0.05,
                "beam {i}: max range but the wall is at {truth:.2} m"
            ),
            BeamFlag::Rejected => assert!(truth > 2.0, "beam {i}: a near wall ({truth:.2} m) rejected"),
            BeamFlag::Min => panic!("beam {i}: min range in a 6x5 m room"),
        }
    }
    assert!(checked > 250, "only {checked} hits checked");
}

#[test]
fn a_frame_smaller_than_the_scanned_radius_is_a_typed_error() {
    let sim = room(EQUIANGULAR, 0.0, 0.0);
    let mut g = sim.robots[0].camera().geometry;
    let model = RangeModel::Equiangular {
        viewpoint_height_m: 0.931,
        alpha_px_per_rad: 250.0,
    };
    // 3.8 m is at 250 * atan(3.8 / 0.931) = 332 px: more than half of a 600 px high frame.
    g.height_px = 600;
    g.centre_px = [512.0, 300.0];
    let err = PolarScanner::new(g, g.packed_stride_bytes(), &model, ScannerParams::default()).unwrap_err();
    assert!(matches!(err, ScanError::RadiusOutsideFrame { .. }), "{err}");
    let g = sim.robots[0].camera().geometry;
    let scanner = PolarScanner::new(g, g.packed_stride_bytes(), &model, ScannerParams::default()).expect("scanner");
    let mut h = ColourHistogram::new(8).expect("layout");
    h.add_pixels([[1, 1, 1]]);
    let err = scanner
        .hit_radii(&[0u8; 100], &h.classifier(0.5).expect("c"), &mut Vec::new())
        .unwrap_err();
    assert!(matches!(err, ScanError::FrameSize { actual: 100, .. }), "{err}");
}

#[test]
fn obstacle_pixels_behind_the_laser_returns_show_the_walls_and_train_the_two_class_rule() {
    // The robot near a wall: the floor within 3.8 m reaches past it on that side.
    let mut sim = room(UNIFIED, 1.5, 0.0);
    let f = frame(&mut sim);
    let camera = sim.robots[0].camera();
    let training = TrainingPixels::new(camera, camera.geometry.packed_stride_bytes(), 3.8);
    let view = f.laser_view();
    let (mut floor, mut walls) = (Vec::new(), Vec::new());
    training.collect(&f.rgb, &view, 0.1, &mut floor).expect("floor");
    let n = training
        .collect_obstacles(&f.rgb, &view, 0.1, &mut walls)
        .expect("obstacles");
    assert!(n > 1_000, "only {n} obstacle pixels");
    // The walls are red, the floor grey: most obstacle pixels are red.
    let red = walls.iter().filter(|p| p[0] > 120 && p[1] < 80).count();
    assert!(red * 10 > n * 8, "{red} of {n} obstacle pixels are wall-red");
    let mut free = ColourHistogram::new(16).expect("layout");
    free.add_pixels(floor);
    let mut obstacles = ColourHistogram::new(16).expect("layout");
    obstacles.add_pixels(walls);
    let c = free.two_class_classifier(&obstacles, 1.0, 0.001).expect("classifier");
    assert!(c.is_free(110, 110, 110) && !c.is_free(180, 40, 40));
}

#[test]
fn every_pixel_format_and_padded_stride_gives_the_scan_of_packed_rgb8() {
    let Setup {
        f,
        classifier,
        g,
        model,
        scanner: packed,
    } = equiangular_room();
    let scan_of = |scanner: &PolarScanner, pixels: &[u8]| {
        let (mut radii, mut scan) = (Vec::new(), RangeScan::default());
        scanner
            .scan(pixels, &classifier, &model, &mut radii, &mut scan)
            .expect("scan");
        scan
    };
    let reference = scan_of(&packed, &f.rgb);
    assert!(
        reference.flag.iter().filter(|&&b| b == BeamFlag::Hit).count() > 100,
        "a scan with hits"
    );
    use omnicam::PixelFormat;
    use omnicam::pixel::{from_rgb8, to_rgb8};
    for format in [
        PixelFormat::Rgb8,
        PixelFormat::Bgr8,
        PixelFormat::Rgba8,
        PixelFormat::Bgra8,
        PixelFormat::Yuyv,
    ] {
        // Packed, 64-byte aligned rows, and rows with an odd 7-byte pad.
        let row = format.row_bytes(g.width_px);
        for stride in [row, row.div_ceil(64) * 64, row + 7] {
            let pixels = from_rgb8(&f.rgb, g.width_px, g.height_px, format, stride);
            let scanner = packed.relaid(stride, format).expect("relaid");
            let scan = scan_of(&scanner, &pixels);
            // YUYV shares chroma between two pixels: the same scan as an RGB8 camera sending
            // what the YUYV frame holds.
            let expected = if format == PixelFormat::Yuyv {
                scan_of(&packed, &to_rgb8(&pixels, g.width_px, g.height_px, format, stride))
            } else {
                reference.clone()
            };
            // (Bit for bit: a beam without a hit has a NaN radius, which `==` never equals.)
            let bits = |s: &RangeScan| s.hit_radius_px.iter().map(|r| r.to_bits()).collect::<Vec<_>>();
            assert!(
                scan.range_m == expected.range_m && scan.flag == expected.flag && bits(&scan) == bits(&expected),
                "{format:?}, stride {stride}: the scan differs"
            );
        }
    }
    // A stride shorter than a row, and a frame shorter than its layout needs, are errors that
    // name the format.
    let err = packed.relaid(g.packed_stride_bytes(), PixelFormat::Bgra8).unwrap_err();
    assert!(err.to_string().contains("Bgra8"), "{err}");
    let short = packed
        .relaid(PixelFormat::Bgra8.row_bytes(g.width_px) + 7, PixelFormat::Bgra8)
        .expect("relaid");
    let err = short.scan(&f.rgb, &classifier, &model, &mut Vec::new(), &mut RangeScan::default());
    assert!(
        matches!(
            err,
            Err(ScanError::FrameSize {
                format: PixelFormat::Bgra8,
                ..
            })
        ),
        "{err:?}"
    );
}

#[test]
fn the_bucketed_footprint_table_finds_exactly_the_pixels_a_test_of_every_floor_pixel_finds() {
    use crate::footprint::{FloorPixelTable, FootprintSettings, PathFootprint};
    let Setup { f, g, model, .. } = equiangular_room();
    let max_m = 3.8;
    let table = FloorPixelTable::new(g, g.packed_stride_bytes(), &model, max_m, 2);
    let mut path = PathFootprint::new(FootprintSettings {
        min_age_m: 0.6,
        max_age_m: 8.0,
        radius_m: 0.2,
    });
    // A path that turns, so the footprint is not one straight strip.
    for k in 0..40 {
        let a = f64::from(k) * 0.05;
        path.push([2.0 * a.cos(), 2.0 * a.sin(), a + std::f64::consts::FRAC_PI_2]);
    }
    let (mut fast, mut slow) = (Vec::new(), Vec::new());
    let mask = path.mask(max_m);
    table.collect(&f.rgb, &mask, |_| true, &mut fast).expect("collect");
    assert!(fast.len() > 500, "a footprint in view: {}", fast.len());
    // The same grid drawn a hair wider takes the path that tests every floor pixel.
    let wider = path.mask(max_m + 1e-9);
    table.collect(&f.rgb, &wider, |_| true, &mut slow).expect("collect");
    fast.sort_unstable();
    slow.sort_unstable();
    assert_eq!(fast, slow);
}
