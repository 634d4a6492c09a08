//! Seeded fuzzing of the consumers, not only the decoders (issue 29): messages that pass the
//! wire's checks but carry extreme values, fed to the aggregator and a ranger as their services
//! would. A panic is a failure, and so is an input that grows the aggregator's map past the
//! fleet's area: every input must end merged, refused with a typed error, or ignored. A CI-sized
//! run is a unit test; `omnirange fuzz` the long one.

use crate::{AggregatorState, ExpectedModels, Plausibility, RangerCore};
use config::Localisation;
use proto::fuzz::{FuzzCounts, Rng};
use proto::{CameraCalibration, FrameHeader, HistogramUpdate, RangeModelWire, RangeScan, SensorKind};

/// A float that is often an edge case: 0, ±tiny, ±huge, a wire or fleet bound, else a
/// plausible value.
fn edgy_f64(rng: &mut Rng, plausible: f64) -> f64 {
    const EDGES: [f64; 10] = [0.0, -0.0, 1e-300, -1e-9, 1e5, -1e5, 1e6, -1e6, 99.99, 100.01];
    match rng.below(4) {
        0 => EDGES[rng.below(EDGES.len())],
        1 => (rng.next_u64() as f64 / u64::MAX as f64 - 0.5) * 2.0 * plausible * 10.0,
        _ => rng.next_u64() as f64 / u64::MAX as f64 * plausible,
    }
}

/// The fleet's area used by the aggregator target, metres.
const AREA_HALF_EXTENT_M: f64 = 100.0;

/// A valid (per the wire) scan with extreme values: poses anywhere the wire allows, stamps far
/// in the past or future, ranges past any sensor, zero to many beams.
fn extreme_scan(rng: &mut Rng, clock_ns: u64, seq: u64) -> RangeScan {
    let robots = ["t1", "r1", "r2", "x9"];
    let beams = match rng.below(4) {
        0 => rng.below(4),
        1 => 20_000 + rng.below(100),
        _ => 1 + rng.below(400),
    };
    let sensor = if rng.below(3) == 0 {
        SensorKind::Laser
    } else {
        SensorKind::Omnicam
    };
    let max_range = if sensor == SensorKind::Laser { 19.8 } else { 3.8 };
    let pose = |rng: &mut Rng| proto::Pose2D {
        x_m: edgy_f64(rng, 30.0),
        y_m: edgy_f64(rng, 30.0),
        yaw_rad: edgy_f64(rng, 7.0),
    };
    let stamp_ns = match rng.below(4) {
        0 => rng.edgy_u64(),
        _ => clock_ns - rng.below(1_000_000_000) as u64,
    };
    RangeScan {
        robot_id: robots[rng.below(robots.len())].to_owned(),
        seq,
        stamp_ns,
        sensor,
        bearings_rad: (0..beams).map(|_| edgy_f64(rng, 7.0) as f32).collect(),
        ranges_m: (0..beams)
            .map(|_| match rng.below(50) {
                0 => edgy_f64(rng, max_range * 10.0).abs() as f32,
                _ => (rng.below(1000) as f64 / 1000.0 * max_range) as f32,
            })
            .collect(),
        flags: (0..beams).map(|_| rng.below(4) as u8).collect(),
        odometry_pose: pose(rng),
        ground_truth_pose: (rng.below(4) == 0).then(|| pose(rng)),
        histogram_version: rng.edgy_u64(),
        calibration_version: rng.edgy_u64(),
        frame_seq: if rng.below(8) == 0 { rng.edgy_u64() } else { seq },
    }
}

/// `AggregatorState` (odometry localisation: the pose is the message's, so nothing but the
/// checks stands between a far pose and the map) with valid but extreme scans of three fleet
/// robots and a stranger. Panics if the merged map ever grows past the fleet's area.
pub fn fuzz_aggregator(seed: u64, inputs: u64) -> FuzzCounts {
    let mut rng = Rng::new(seed);
    let mut counts = FuzzCounts::default();
    let now_ns = 1_800_000_000_000_000_000;
    let mut plausibility = Plausibility {
        area_half_extent_m: AREA_HALF_EXTENT_M,
        max_beams: 1000,
        ..Plausibility::default()
    };
    plausibility.laser_max_range_m.insert("t1".into(), 19.8);
    let fresh = || {
        AggregatorState::new(Localisation::Odometry, 3.8)
            .with_fleet_robots(["t1", "r1", "r2"].map(String::from))
            .with_plausibility(plausibility.clone())
    };
    let mut state = fresh();
    // The map may reach past the area by the longest sensor plus the grid's 4 m margin.
    let reach_m = AREA_HALF_EXTENT_M + 19.8 + 5.0;
    let max_cells = (2.0 * reach_m / 0.05).ceil() as usize;
    for i in 0..inputs {
        let clock_ns = now_ns + i * 100_000_000;
        let scan = extreme_scan(&mut rng, clock_ns, i % 500);
        if proto::encode(&scan).is_err() {
            counts.add(false); // the wire refuses it before any consumer sees it
            continue;
        }
        let key = if rng.below(16) == 0 {
            "r2"
        } else {
            scan.robot_id.as_str()
        }
        .to_owned();
        let merged = state.merge(&key, &scan, clock_ns).is_ok();
        counts.add(merged);
        let (w, h, _, _) = state.merged.extent();
        assert!(
            w <= max_cells && h <= max_cells,
            "input {i}: the map grew to {w} x {h} cells (seed {seed})"
        );
        if i % 500 == 499 {
            state = fresh(); // a fresh fleet now and then: first scans are checked too
        }
    }
    counts
}

fn small_geometry() -> omnicam::ImageGeometry {
    omnicam::ImageGeometry {
        width_px: 64,
        height_px: 48,
        centre_px: [32.0, 24.0],
        rim_radius_px: 22.0,
        self_mask_radius_px: 3.0,
        flip_lr: false,
    }
}

fn extreme_update(rng: &mut Rng) -> HistogramUpdate {
    let spaces = [
        proto::ColourSpace::Rgb,
        proto::ColourSpace::Chromaticity,
        proto::ColourSpace::Hsv,
        proto::ColourSpace::C1c2c3,
    ];
    let colour_space = spaces[rng.below(spaces.len())];
    let bins_per_channel = [2, 4, 8, 8, 8, 16, 64, 256, 3, 0][rng.below(10)];
    let bins = colour_space.bins(bins_per_channel).max(1);
    let mut entries: Vec<(u32, u64)> = (0..rng.below(20))
        .map(|_| (rng.below(bins as usize + 2) as u32, rng.edgy_u64() % 1000))
        .collect();
    entries.sort_unstable();
    entries.dedup_by_key(|e| e.0);
    let total = entries.iter().map(|e| e.1).sum();
    HistogramUpdate {
        fleet: "f".into(),
        trainer_id: ["t1", "r2", "t1"][rng.below(3)].into(),
        version: (rng.edgy_u64() % 4).wrapping_add(if rng.below(3) == 0 { rng.edgy_u64() } else { 0 }),
        colour_space,
        bins_per_channel,
        entries,
        total,
        obstacle_entries: Vec::new(),
        obstacle_total: 0,
        rule: proto::FreeSpaceRuleWire::OneClass {
            theta: rng.below(100) as f64 / 100.0,
        },
        decay: [1.0, 0.5, 1e-9, 0.0][rng.below(4)],
        nonfree_pixels: rng.below(40) as u32,
        grouped_pixels: rng.below(5) as u32,
        full: rng.below(2) == 0,
    }
}

fn extreme_calibration(rng: &mut Rng) -> CameraCalibration {
    let knots = rng.below(6);
    let mut radius_px: Vec<f64> = (0..knots).map(|_| edgy_f64(rng, 30.0).abs()).collect();
    radius_px.sort_by(f64::total_cmp);
    let mut distance_m: Vec<f64> = (0..knots).map(|_| edgy_f64(rng, 4.0).abs()).collect();
    distance_m.sort_by(f64::total_cmp);
    let range_model = if rng.below(2) == 0 {
        RangeModelWire::Equiangular {
            viewpoint_height_m: edgy_f64(rng, 1.0),
            alpha_px_per_rad: edgy_f64(rng, 30.0),
        }
    } else {
        RangeModelWire::Lookup {
            radius_px,
            distance_m,
            viewpoint_height_m: edgy_f64(rng, 1.0),
            alpha_px_per_rad: edgy_f64(rng, 30.0),
        }
    };
    CameraCalibration {
        fleet: "f".into(),
        camera_model_id: "cam".into(),
        version: rng.edgy_u64(),
        range_model,
    }
}

/// `RangerCore` (a 64 × 48 camera, the fleet's expected models) with arbitrary histogram
/// updates, calibrations, frame headers and payloads, in any order.
pub fn fuzz_ranger(seed: u64, inputs: u64) -> FuzzCounts {
    let mut rng = Rng::new(seed);
    let mut counts = FuzzCounts::default();
    let g = small_geometry();
    let fresh = || {
        let mut ranger = RangerCore::new("r1", g, rangefinder::ScannerParams::default());
        ranger.expect_models(ExpectedModels {
            trainers: Some(["t1".to_owned()].into()),
            bins_per_channel: Some(8),
            colour_spaces: Some(vec![proto::ColourSpace::Rgb, proto::ColourSpace::Hsv]),
        });
        ranger
    };
    let mut ranger = fresh();
    let mut payload = Vec::new();
    for i in 0..inputs {
        let ok = match rng.below(3) {
            0 => {
                let update = extreme_update(&mut rng);
                proto::encode(&update).is_ok() && ranger.on_histogram(&update).is_ok()
            }
            1 => {
                let c = extreme_calibration(&mut rng);
                proto::encode(&c).is_ok() && ranger.on_calibration(&c).is_ok()
            }
            _ => {
                let formats = [1, 2, 3, 4, 5, 0, 9];
                let mut header = FrameHeader::rgb8("r1", rng.edgy_u64(), rng.edgy_u64(), 64, 48);
                if rng.below(4) == 0 {
                    header.width_px = [63, 64, 0, u32::MAX][rng.below(4)];
                    header.height_px = [48, 1, 0, u32::MAX][rng.below(4)];
                }
                header.pixel_format = formats[rng.below(formats.len())];
                header.stride_bytes = [192, 128, 256, 0, u32::MAX][rng.below(5)];
                header.odometry_pose = [edgy_f64(&mut rng, 10.0), edgy_f64(&mut rng, 10.0), 0.0];
                if rng.below(8) == 0 {
                    header.odometry_pose[0] = f64::NAN;
                }
                payload.resize([64 * 48 * 3, 64 * 48 * 4, 100, 0][rng.below(4)], 0);
                for b in payload.iter_mut().step_by(7) {
                    *b = rng.next_u64() as u8;
                }
                ranger.scan_frame(&header, &payload).is_ok()
            }
        };
        counts.add(ok);
        assert!(
            ranger.histogram_version() <= crate::version_gate::MAX_VERSION,
            "input {i}: version {} (seed {seed})",
            ranger.histogram_version()
        );
        if i % 300 == 299 {
            ranger = fresh();
        }
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extreme_scans_never_panic_the_aggregator_nor_grow_its_map_past_the_area() {
        let counts = fuzz_aggregator(5, 4_000);
        assert_eq!(counts.inputs, 4_000);
        assert!(counts.accepted > 50 && counts.refused > 1_000, "{counts:?}");
    }

    #[test]
    fn arbitrary_models_and_frames_never_panic_a_ranger() {
        let counts = fuzz_ranger(6, 3_000);
        assert_eq!(counts.inputs, 3_000);
        assert!(counts.accepted > 100 && counts.refused > 500, "{counts:?}");
    }
}
