//! The cores on rendered frames and hand-made messages, without any middleware.

use crate::convert::{laser_scan_message, wire_of};
use crate::{RangerCore, TrainerCore, TrainerSettings, Waiting, intrinsic_range_model};
use proto::{CameraCalibration, FrameHeader, HistogramUpdate, LaserHeader};
use rangefinder::{LaserScanView, PolarScanner, RangeScan};
use world::{Simulation, parse_scenario};

pub(crate) const ROOM: &str = include_str!("../../../tests/data/small_room.toml");

/// The small room's trainer settings for a test.
pub(crate) fn settings(r: &config::RangefinderConfig, warmup_frames: u32, recalibrate_every: u32) -> TrainerSettings {
    TrainerSettings {
        fleet: "f".into(),
        trainer_id: "t1".into(),
        camera_model_id: "cam".into(),
        colour_layout: r.colour_layout(),
        rule: r.rule(),
        min_obstacle_pixels: r.min_obstacle_pixels,
        fallback_theta: r.theta(),
        auto: None,
        decay_per_frame: 1.0,
        margin_m: r.training_margin_m,
        scanner: r.scanner_params(),
        full_every: 100,
        warmup_frames,
        provisional_frames: 0,
        calibration_frames: 2,
        recalibrate_every,
        select_beside: false,
    }
}

/// The simulated stamp of frame `k`, nanoseconds.
pub(crate) fn stamp_ns(sim: &world::Simulation, k: u64) -> u64 {
    (sim.frame_time_s(k) * 1e9).round() as u64
}

pub(crate) fn view(laser: &world::LaserScan) -> LaserScanView<'_> {
    LaserScanView {
        angle_min_rad: laser.angle_min_rad,
        angle_increment_rad: laser.angle_increment_rad,
        ranges_m: &laser.ranges_m,
        max_range_m: laser.max_range_m,
    }
}

#[test]
fn a_ranger_fed_the_trainers_messages_scans_like_the_offline_rangefinder_at_any_row_stride() {
    let scenario = parse_scenario(ROOM, "small_room.toml").expect("scenario");
    let r = scenario.rangefinder.clone();
    let mut sim = Simulation::new(scenario);
    let camera = *sim.robots[0].camera();
    let g = camera.geometry;
    let mut trainer = TrainerCore::new(settings(&r, 4, 0), camera).expect("trainer");
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let mut full = None;
    for k in 0..4 {
        sim.render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        let laser = sim.laser_scan(0, k).expect("laser");
        full = trainer
            .on_frame(&frame, &view(&laser), stamp_ns(&sim, k))
            .expect("train")
            .full
            .or(full);
    }
    let full = full.expect("a full histogram after the warm-up");
    let model = intrinsic_range_model(&camera, r.max_range_m).expect("model");
    let calibration = CameraCalibration {
        fleet: "f".into(),
        camera_model_id: "cam".into(),
        version: 1,
        range_model: wire_of(&model),
    };
    let mut ranger = RangerCore::new("r1", g, r.scanner_params());
    let header = |k: u64, stride: u32| {
        let mut h = FrameHeader::rgb8("r1", k, k, g.width_px, g.height_px);
        h.stride_bytes = stride;
        h
    };
    let packed = g.packed_stride_bytes() as u32;
    assert_eq!(
        ranger
            .scan_frame(&header(0, packed), &frame)
            .expect("frame")
            .map(|_| ()),
        None
    );
    assert_eq!(ranger.waiting_for(), Some(Waiting::Histogram));
    ranger.on_histogram(&full).expect("histogram");
    ranger.on_calibration(&calibration).expect("calibration");
    assert_eq!(ranger.waiting_for(), None);

    let classifier = trainer.histogram().classifier(r.theta()).expect("classifier");
    let offline = PolarScanner::new(g, g.packed_stride_bytes(), &model, r.scanner_params()).expect("scanner");
    let (mut radii, mut expected) = (Vec::new(), RangeScan::default());
    for k in 4..6u64 {
        sim.render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        offline
            .scan(&frame, &classifier, &model, &mut radii, &mut expected)
            .expect("offline scan");
        let want: Vec<f32> = expected.range_m.iter().map(|&v| v as f32).collect();
        assert!(
            expected.flag.contains(&rangefinder::BeamFlag::Hit),
            "frame {k}: no hits"
        );
        let scan = ranger
            .scan_frame(&header(k, packed), &frame)
            .expect("scan")
            .expect("a scan");
        assert_eq!(scan.ranges_m, want, "frame {k}, packed rows");
        assert_eq!(scan.histogram_version, full.version);
        // The same image with 64 bytes of padding after every row (a foreign camera driver).
        let padded_stride = g.packed_stride_bytes() + 64;
        let mut padded = vec![0u8; g.frame_bytes(padded_stride)];
        for (row, src) in frame.chunks(g.packed_stride_bytes()).enumerate() {
            padded[row * padded_stride..row * padded_stride + src.len()].copy_from_slice(src);
        }
        let scan = ranger
            .scan_frame(&header(k, padded_stride as u32), &padded)
            .expect("padded scan")
            .expect("a scan");
        assert_eq!(scan.ranges_m, want, "frame {k}, padded rows");
        // A header that claims more padding than the payload has is refused, not read past.
        assert!(
            ranger
                .scan_frame(&header(k, padded_stride as u32 + 8), &padded)
                .is_err()
        );
        // OpenCV's BGR8 with 64-byte aligned rows, and BGRA8: read in place, the same scan.
        for (code, format) in [
            (proto::PIXEL_FORMAT_BGR8, omnicam::PixelFormat::Bgr8),
            (proto::PIXEL_FORMAT_BGRA8, omnicam::PixelFormat::Bgra8),
        ] {
            let stride = format.row_bytes(g.width_px).div_ceil(64) * 64;
            let pixels = omnicam::pixel::from_rgb8(&frame, g.width_px, g.height_px, format, stride);
            let h = FrameHeader {
                pixel_format: code,
                ..header(k, stride as u32)
            };
            let scan = ranger.scan_frame(&h, &pixels).expect("scan").expect("a scan");
            assert_eq!(scan.ranges_m, want, "frame {k}, {format:?} stride {stride}");
        }
    }
    // An unknown pixel format is refused with its code.
    let h = FrameHeader {
        pixel_format: 9,
        ..header(6, packed)
    };
    assert!(ranger.scan_frame(&h, &frame).is_err());
}

#[test]
fn a_laser_sweep_becomes_a_scan_with_hits_below_the_maximum_range() {
    let header = LaserHeader {
        seq: 7,
        stamp_ns: 99,
        angle_min_rad: -1.0,
        angle_increment_rad: 0.5,
        max_range_m: 10.0,
        odometry_pose: [1.0, 2.0, 0.3],
        ground_truth_pose: [f64::NAN; 3],
        ..LaserHeader::default()
    };
    let scan = laser_scan_message("t1", 3, &header, &[2.0, 10.0, 9.5], 12);
    assert_eq!(scan.bearings_rad, vec![-1.0, -0.5, 0.0]);
    assert_eq!(
        scan.flags,
        vec![
            proto::messages::FLAG_HIT,
            proto::messages::FLAG_MAX,
            proto::messages::FLAG_HIT
        ]
    );
    assert_eq!(
        (scan.seq, scan.frame_seq, scan.stamp_ns, scan.histogram_version),
        (3, 7, 99, 12)
    );
    assert_eq!(scan.sensor, proto::SensorKind::Laser);
    assert!(
        scan.ground_truth_pose.is_none(),
        "a NaN truth (a real robot) is no truth"
    );
    assert_eq!(pose::Pose2::from(scan.odometry_pose), pose::Pose2::new(1.0, 2.0, 0.3));
    // Whatever a laser driver sends, the message is valid (a NaN range used to fail the encode
    // and end the trainer): no measurement is rejected at 0, past the maximum is no return.
    let odd = laser_scan_message("t1", 4, &header, &[f64::NAN, -2.0, 0.0, f64::INFINITY, 40.0], 12);
    use proto::messages::{FLAG_MAX, FLAG_REJECTED};
    assert_eq!(odd.ranges_m, vec![0.0, 0.0, 0.0, 10.0, 10.0]);
    assert_eq!(
        odd.flags,
        vec![FLAG_REJECTED, FLAG_REJECTED, FLAG_REJECTED, FLAG_MAX, FLAG_MAX]
    );
    proto::encode(&odd).expect("a valid message");
}

/// A 640×480 camera geometry for rangers that scan nothing.
fn small_geometry() -> omnicam::ImageGeometry {
    omnicam::ImageGeometry {
        width_px: 640,
        height_px: 480,
        centre_px: [320.0, 240.0],
        rim_radius_px: 230.0,
        self_mask_radius_px: 30.0,
        flip_lr: false,
    }
}

#[test]
fn increments_before_a_full_histogram_and_invalid_updates_are_refused() {
    let geometry = small_geometry();
    let mut ranger = RangerCore::new("r1", geometry, rangefinder::ScannerParams::default());
    let mut update = HistogramUpdate {
        fleet: "f".into(),
        trainer_id: "t".into(),
        version: 2,
        colour_space: proto::ColourSpace::Rgb,
        bins_per_channel: 8,
        entries: vec![(5, 4)],
        total: 4,
        obstacle_entries: Vec::new(),
        obstacle_total: 0,
        rule: proto::FreeSpaceRuleWire::OneClass { theta: 0.1 },
        decay: 1.0,
        nonfree_pixels: 20,
        grouped_pixels: 2,
        full: false,
    };
    assert!(matches!(
        ranger.on_histogram(&update),
        Err(crate::RangerError::IncrementFirst(2))
    ));
    update.full = true;
    ranger.on_histogram(&update).expect("full");
    assert_eq!(ranger.histogram_version(), 2);
    let mut bad = update.clone();
    bad.full = false;
    bad.version = 3;
    bad.bins_per_channel = 16;
    assert!(ranger.on_histogram(&bad).is_err());
    assert_eq!(ranger.histogram_version(), 2, "a refused update changes nothing");
    let mut increment = update.clone();
    increment.full = false;
    assert!(ranger.on_histogram(&increment).is_ok(), "a repeat of version 2");
    assert_eq!(ranger.histogram_version(), 2, "a repeat changes nothing");
    increment.version = 3;
    ranger.on_histogram(&increment).expect("increment");
    assert_eq!(ranger.histogram_version(), 3);

    // Calibrations: the newest version wins; an older one (a late query reply) changes nothing.
    let calibration = |version: u64, alpha_px_per_rad: f64| CameraCalibration {
        fleet: "f".into(),
        camera_model_id: "cam".into(),
        version,
        range_model: proto::RangeModelWire::Equiangular {
            viewpoint_height_m: 0.6,
            alpha_px_per_rad,
        },
    };
    assert!(ranger.on_calibration(&calibration(2, 60.0)).expect("v2"));
    let radius_v2 = ranger.max_range_radius_px();
    assert!(!ranger.on_calibration(&calibration(1, 90.0)).expect("v1"));
    assert!(!ranger.on_calibration(&calibration(2, 90.0)).expect("v2 again"));
    assert_eq!(
        (ranger.calibration_version(), ranger.max_range_radius_px()),
        (2, radius_v2)
    );
    assert!(ranger.on_calibration(&calibration(3, 90.0)).expect("v3"));
    assert_eq!(ranger.calibration_version(), 3);
    assert_ne!(ranger.max_range_radius_px(), radius_v2);
}

#[test]
fn the_intrinsic_calibration_follows_the_mirror_model_to_the_maximum_range() {
    for (xi, gamma_px, h, w, hh) in [
        (1.0, 100.0, 0.6, 320, 240),
        (0.8, 170.0, 0.6, 640, 480),
        (0.9, 342.0, 0.931, 1024, 768),
    ] {
        let geometry = omnicam::ImageGeometry {
            width_px: w,
            height_px: hh,
            centre_px: [f64::from(w) / 2.0, f64::from(hh) / 2.0],
            rim_radius_px: f64::from(hh) / 2.0,
            self_mask_radius_px: 20.0,
            flip_lr: false,
        };
        let camera = omnicam::Omnicam::new(
            omnicam::CameraModel::Unified(omnicam::UnifiedModel { xi, gamma_px }),
            geometry,
            h,
        )
        .expect("camera");
        let model = intrinsic_range_model(&camera, 3.8).expect("model");
        let mut r = 25.0;
        while let Some(d) = camera.floor_distance_m(r).filter(|&d| d <= 3.8) {
            let got = model.distance_m(r);
            assert!(
                (got - d).abs() < 0.01 + 0.005 * d,
                "xi {xi}: radius {r} px: {got} m vs {d} m"
            );
            r += 3.0;
        }
        assert!(r > 60.0, "xi {xi}: checked out to {r} px");
    }
}

#[test]
fn the_trainer_refits_its_calibration_when_due_and_blind_sweeps_neither_stop_training_nor_drop_the_fit() {
    let scenario = parse_scenario(ROOM, "small_room.toml").expect("scenario");
    let r = scenario.rangefinder.clone();
    let mut sim = Simulation::new(scenario);
    let camera = *sim.robots[0].camera();
    let mut trainer = TrainerCore::new(settings(&r, 2, 2), camera).expect("trainer");
    let g = camera.geometry;
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let mut versions = Vec::new();
    let mut version_at = Vec::new();
    for k in 0..16u64 {
        sim.render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        let laser = sim.laser_scan(0, k).expect("laser");
        // Frames 4 to 7 come with a sweep that hit nothing: no calibration samples at all.
        let blind = vec![laser.max_range_m; laser.ranges_m.len()];
        let ranges = if (4..8).contains(&k) { &blind } else { &laser.ranges_m };
        let view = LaserScanView {
            angle_min_rad: laser.angle_min_rad,
            angle_increment_rad: laser.angle_increment_rad,
            ranges_m: ranges,
            max_range_m: laser.max_range_m,
        };
        let out = trainer.on_frame(&frame, &view, stamp_ns(&sim, k)).expect("frame");
        if k >= 2 {
            assert!(out.increment.is_some(), "frame {k}: the histogram kept training");
        }
        assert!(
            out.calibration_error.is_none(),
            "frame {k}: {:?}",
            out.calibration_error
        );
        if let Some(c) = out.calibration {
            versions.push((k, c.version));
        }
        version_at.push(trainer.calibration().map(|c| c.version));
    }
    let (first_k, first_version) = versions[0];
    assert_eq!(first_version, 1);
    assert!(
        first_k <= 3,
        "the first fit once 2 calibration frames are in: {versions:?}"
    );
    // The blind sweeps add nothing: no re-fit is due, and the fit in use stays.
    assert!(
        versions.iter().all(|&(k, _)| !(4..8).contains(&k)),
        "no re-fit on blind sweeps: {versions:?}"
    );
    assert!(
        version_at[4..8].iter().all(|v| v.is_some()),
        "the fit stays: {version_at:?}"
    );
    // Fresh samples after them turn the bins over: a re-fit, at most every 2 calibration frames.
    assert!(
        versions.iter().any(|&(k, _)| k >= 8),
        "a re-fit after the blind sweeps: {versions:?}"
    );
    for pair in versions.windows(2) {
        assert_eq!(pair[1].1, pair[0].1 + 1, "{versions:?}");
        assert!(
            pair[1].0 >= pair[0].0 + 2,
            "at least 2 calibration frames apart: {versions:?}"
        );
    }
}

#[test]
fn the_wire_and_the_rangefinder_agree_on_every_layout_and_an_update_in_any_space_applies() {
    use rangefinder::{ColourHistogram, ColourLayout, ColourSpace};
    for space in ColourSpace::ALL {
        for bins_per_channel in [2, 8, 64] {
            let layout = ColourLayout {
                space,
                bins_per_channel,
            };
            let mut h = ColourHistogram::with_layout(layout).expect("layout");
            // Colours spread over the whole cube, so that the highest bins are used too.
            h.add_pixels((0..4096u32).map(|i| [(i * 37 % 256) as u8, (i * 101 % 256) as u8, (i * 13 % 256) as u8]));
            let meta = crate::convert::UpdateMeta {
                fleet: "f",
                trainer_id: "t1",
                rule: rangefinder::FreeSpaceRule::two_class(1.0),
                decay: 1.0,
                nonfree_grouped: (20, 2),
                full: true,
            };
            let update = crate::convert::update_of(meta, &h.to_sparse(), &h.to_sparse());
            assert_eq!(
                update.colour_space.bins(bins_per_channel),
                layout.bins() as u64,
                "{space:?}/{bins_per_channel}"
            );
            let bytes = proto::encode(&update).expect("a valid update encodes");
            let back: HistogramUpdate = proto::decode(&bytes).expect("decodes");
            let g = omnicam::ImageGeometry {
                width_px: 64,
                height_px: 64,
                centre_px: [32.0, 32.0],
                rim_radius_px: 30.0,
                self_mask_radius_px: 4.0,
                flip_lr: false,
            };
            let mut ranger = RangerCore::new("r1", g, rangefinder::ScannerParams::default());
            ranger.on_histogram(&back).expect("a ranger applies it");
            assert_eq!(ranger.histogram_version(), h.version());
        }
    }
}

#[test]
fn an_automatic_forgetting_trainer_and_a_ranger_that_applies_its_updates_hold_the_same_model() {
    let scenario = parse_scenario(ROOM, "small_room.toml").expect("scenario");
    let mut r = scenario.rangefinder.clone();
    r.probability_threshold = config::Threshold::Auto;
    r.min_obstacle_pixels = 1000;
    let mut sim = Simulation::new(scenario);
    let camera = *sim.robots[0].camera();
    let g = camera.geometry;
    let mut s = settings(&r, 8, 3);
    s.auto = Some(r.selection_settings());
    s.decay_per_frame = rangefinder::decay_per_frame(2.0);
    let mut trainer = TrainerCore::new(s, camera).expect("trainer");
    let mut ranger = RangerCore::new("r1", g, r.scanner_params());
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let (mut increments, mut decays, mut sent_total) = (0, Vec::new(), 0u64);
    for k in 0..14 {
        sim.render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        let mut laser = sim.laser_scan(0, k).expect("laser");
        if k == 2 || k == 5 {
            // Sweeps that see nothing free (a door in its face): these frames train nothing, so
            // the selection has trained fewer than warmup_frames frames when it publishes.
            laser.ranges_m.iter_mut().for_each(|r| *r = 0.0);
        }
        let out = trainer
            .on_frame(&frame, &view(&laser), stamp_ns(&sim, k))
            .expect("train");
        if k < 7 {
            assert!(
                out.full.is_none() && out.selection.is_none(),
                "frame {k}: still keeping frames"
            );
            continue;
        }
        if k == 7 {
            let selection = out.selection.as_ref().expect("the selection runs on the 8th frame");
            let chosen = selection.as_ref().expect("a choice");
            assert_eq!(trainer.model().rule, chosen.chosen.rule);
            assert_eq!(trainer.model().layout().space, chosen.chosen.colour_space);
            assert!(out.full.is_some(), "the chosen model goes out at once");
            assert_eq!(
                out.calibration.as_ref().map(|c| c.version),
                Some(1),
                "and its calibration"
            );
        }
        for update in out.increment.iter().chain(&out.full) {
            let back: HistogramUpdate = proto::decode(&proto::encode(update).expect("encode")).expect("decode");
            if !back.full {
                increments += 1;
                decays.push(back.decay);
                sent_total += back.total;
            } else if k == 7 {
                sent_total += back.total;
            }
            ranger.on_histogram(&back).expect("applies");
        }
        let (mine, theirs) = (trainer.model(), ranger.model().expect("a model"));
        assert_eq!(
            mine.floor.to_sparse().entries,
            theirs.floor.to_sparse().entries,
            "frame {k}"
        );
        assert_eq!(mine.floor.total(), theirs.floor.total(), "frame {k}");
        assert_eq!(
            mine.obstacles.to_sparse().entries,
            theirs.obstacles.to_sparse().entries,
            "frame {k}"
        );
        assert_eq!(trainer.rule_published(), theirs.rule, "frame {k}");
        assert_eq!(ranger.histogram_version(), trainer.histogram().version(), "frame {k}");
        assert_eq!(
            ranger.scanner_params(),
            trainer.scanner_params(),
            "N and K follow the trainer"
        );
    }
    assert_eq!(increments, 6, "frames 8..14");
    let half = 0.5f64.powf(0.5);
    assert!(decays.iter().all(|&d| (d - half).abs() < 1e-12), "{decays:?}");
    // Forgetting is real: without it the total would be every count ever sent.
    assert!(
        (trainer.histogram().total() as f64) < 0.6 * sent_total as f64,
        "total {} of {sent_total} sent",
        trainer.histogram().total()
    );
}

/// The room's trainer after `frames` frames, its full model and a calibration from its mirror.
pub(crate) fn trained_room(frames: u64) -> (RangerInputs, Simulation) {
    let scenario = parse_scenario(ROOM, "small_room.toml").expect("scenario");
    let r = scenario.rangefinder.clone();
    let mut sim = Simulation::new(scenario);
    let camera = *sim.robots[0].camera();
    let g = camera.geometry;
    let mut trainer = TrainerCore::new(settings(&r, frames as u32, 0), camera).expect("trainer");
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    for k in 0..frames {
        sim.render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        let laser = sim.laser_scan(0, k).expect("laser");
        trainer
            .on_frame(&frame, &view(&laser), stamp_ns(&sim, k))
            .expect("train");
    }
    let model = intrinsic_range_model(&camera, r.max_range_m).expect("model");
    let inputs = RangerInputs {
        full: trainer.latest_full().expect("a full model"),
        calibration: CameraCalibration {
            fleet: "f".into(),
            camera_model_id: "cam".into(),
            version: 1,
            range_model: wire_of(&model),
        },
        params: r.scanner_params(),
        rangefinder: r,
    };
    (inputs, sim)
}

pub(crate) struct RangerInputs {
    pub(crate) full: HistogramUpdate,
    pub(crate) calibration: CameraCalibration,
    pub(crate) params: rangefinder::ScannerParams,
    pub(crate) rangefinder: config::RangefinderConfig,
}

impl RangerInputs {
    pub(crate) fn ranger(&self, g: omnicam::ImageGeometry) -> RangerCore {
        let mut ranger = RangerCore::new("r1", g, self.params);
        ranger.on_histogram(&self.full).expect("histogram");
        ranger.on_calibration(&self.calibration).expect("calibration");
        ranger
    }

    /// [`RangerInputs::ranger`] learning from its own path with `r`'s settings.
    pub(crate) fn self_supervised(&self, g: omnicam::ImageGeometry, r: &config::RangefinderConfig) -> RangerCore {
        let mut ranger = self.ranger(g);
        ranger
            .enable_self_supervision(r.self_supervision().expect("on"))
            .expect("on");
        ranger
    }
}

/// Hit ranges of one scan (NaN where not a hit).
pub(crate) fn hit_ranges(scan: &proto::RangeScan) -> Vec<f32> {
    scan.ranges_m
        .iter()
        .zip(&scan.flags)
        .map(|(&r, &f)| if f == proto::messages::FLAG_HIT { r } else { f32::NAN })
        .collect()
}

#[test]
fn a_colour_transfer_makes_another_cameras_frames_classify_like_the_trainers() {
    let (inputs, mut neutral_sim) = trained_room(4);
    let warm_response = omnicam::ColourResponse {
        gain: 1.35,
        white_balance: [1.15, 1.0, 0.75],
        gamma: 1.3,
    };
    let warm_text = ROOM.replacen(
        "pixel_noise_sigma = 2.0",
        "pixel_noise_sigma = 2.0\ncolour_response = { gain = 1.35, white_balance = [1.15, 1.0, 0.75], gamma = 1.3 }",
        1,
    );
    let mut warm_sim = Simulation::new(parse_scenario(&warm_text, "warm.toml").expect("warm"));
    let g = warm_sim.robots[0].camera().geometry;
    let mut plain = inputs.ranger(g);
    let mut transferred = inputs.ranger(g);
    transferred
        .set_colour_transfer(rangefinder::channel_transfer(
            &warm_response,
            &omnicam::ColourResponse::NEUTRAL,
        ))
        .expect("transfer");
    let mut reference = inputs.ranger(g);
    let (mut frame, mut warm) = (vec![0u8; g.packed_frame_bytes()], vec![0u8; g.packed_frame_bytes()]);
    let (mut agree_plain, mut agree_transferred, mut lines) = (0usize, 0usize, 0usize);
    for k in 4..10u64 {
        neutral_sim
            .render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        warm_sim
            .render_frame(0, k, &mut warm, g.packed_stride_bytes(), None)
            .expect("render");
        assert_ne!(frame, warm, "the warm camera records other colours");
        let header = FrameHeader::rgb8("r1", k, stamp_ns(&neutral_sim, k), g.width_px, g.height_px);
        let want = hit_ranges(&reference.scan_frame(&header, &frame).expect("scan").expect("a scan"));
        let got_plain = hit_ranges(&plain.scan_frame(&header, &warm).expect("scan").expect("a scan"));
        let got_t = hit_ranges(&transferred.scan_frame(&header, &warm).expect("scan").expect("a scan"));
        let same = |a: f32, b: f32| (a.is_nan() && b.is_nan()) || (a - b).abs() < 0.1;
        for i in 0..want.len() {
            lines += 1;
            agree_plain += usize::from(same(want[i], got_plain[i]));
            agree_transferred += usize::from(same(want[i], got_t[i]));
        }
    }
    let (p, t) = (
        agree_plain as f64 / lines as f64,
        agree_transferred as f64 / lines as f64,
    );
    assert!(
        t > 0.9,
        "with the transfer {t:.3} of scanlines agree with the trainer's camera"
    );
    assert!(t > p + 0.05, "the transfer helps: {t:.3} against {p:.3} without");
}

#[test]
fn self_supervision_learns_only_after_driving_and_a_zero_share_changes_no_scan() {
    let (inputs, mut sim) = trained_room(4);
    let g = sim.robots[0].camera().geometry;
    let mut r = inputs.rangefinder.clone();
    r.self_supervised = true;
    let mut learning = inputs.self_supervised(g, &r);
    r.self_supervision_max_share = 0.0;
    let mut capped = inputs.self_supervised(g, &r);
    let mut plain = inputs.ranger(g);
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let mut learned_at = None;
    for k in 0..12u64 {
        sim.render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        let pose = sim.true_pose(0, k);
        let mut header = FrameHeader::rgb8("r1", k, stamp_ns(&sim, k), g.width_px, g.height_px);
        header.odometry_pose = [pose.x_m, pose.y_m, pose.yaw_rad];
        learning.scan_frame(&header, &frame).expect("scan");
        let a = capped.scan_frame(&header, &frame).expect("scan").expect("a scan");
        let b = plain.scan_frame(&header, &frame).expect("scan").expect("a scan");
        assert_eq!(a.ranges_m, b.ranges_m, "frame {k}: a zero local share changes nothing");
        let start = sim.true_pose(0, 0);
        let driven_m = (pose.x_m - start.x_m).hypot(pose.y_m - start.y_m);
        if learning.pixels_self_learned() > 0 && learned_at.is_none() {
            learned_at = Some(driven_m);
        }
    }
    let at = learned_at.expect("it learned once it had driven");
    assert!(at >= r.self_supervision_min_age_m, "learned after {at} m");
    assert_eq!(learning.learn_failures, 0);
}

#[test]
fn self_supervision_and_the_trainer_read_any_pixel_format_and_stride_as_packed_rgb8() {
    use omnicam::pixel::{PixelFormat, from_rgb8};
    let (inputs, mut sim) = trained_room(4);
    let g = sim.robots[0].camera().geometry;
    let mut r = inputs.rangefinder.clone();
    r.self_supervised = true;
    let mut packed = inputs.self_supervised(g, &r);
    let mut bgr = inputs.self_supervised(g, &r);
    let stride = (g.width_px as usize * 3).div_ceil(64) * 64 + 64;
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let mut scratch = Vec::new();
    for k in 0..12u64 {
        sim.render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        let pose = sim.true_pose(0, k);
        let mut header = FrameHeader::rgb8("r1", k, stamp_ns(&sim, k), g.width_px, g.height_px);
        header.odometry_pose = [pose.x_m, pose.y_m, pose.yaw_rad];
        let a = packed.scan_frame(&header, &frame).expect("scan").expect("a scan");
        let padded_bgr = from_rgb8(&frame, g.width_px, g.height_px, PixelFormat::Bgr8, stride);
        let mut h2 = header;
        h2.stride_bytes = stride as u32;
        h2.pixel_format = proto::PIXEL_FORMAT_BGR8;
        // What the trainer and self-supervision read: the packed RGB8 frame, byte for byte.
        let rgb = crate::convert::packed_rgb8(&h2, &padded_bgr, &mut scratch).expect("convert");
        assert_eq!(rgb, frame.as_slice(), "frame {k}");
        let b = bgr.scan_frame(&h2, &padded_bgr).expect("scan").expect("a scan");
        assert_eq!(a.ranges_m, b.ranges_m, "frame {k}: same scan from padded BGR8");
    }
    assert!(packed.pixels_self_learned() > 0, "it learned");
    assert_eq!(bgr.pixels_self_learned(), packed.pixels_self_learned());
    assert_eq!((bgr.learn_failures, packed.learn_failures), (0, 0));
}

#[test]
fn a_restored_trainer_publishes_what_the_one_it_replaces_would_have() {
    let scenario = parse_scenario(ROOM, "small_room.toml").expect("scenario");
    let r = scenario.rangefinder.clone();
    let mut sim = Simulation::new(scenario);
    let camera = *sim.robots[0].camera();
    let g = camera.geometry;
    let mut original = TrainerCore::new(settings(&r, 3, 2), camera).expect("trainer");
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let render = |sim: &mut Simulation, k: u64, frame: &mut Vec<u8>| {
        sim.render_frame(0, k, frame, g.packed_stride_bytes(), None)
            .expect("render");
        sim.laser_scan(0, k).expect("laser")
    };
    for k in 0..6 {
        let laser = render(&mut sim, k, &mut frame);
        original
            .on_frame(&frame, &view(&laser), stamp_ns(&sim, k))
            .expect("train");
    }
    let state = original.saved_state().expect("published by now");
    let mut restored = TrainerCore::new(settings(&r, 3, 2), camera).expect("trainer");
    restored.restore(&state).expect("restore");
    assert_eq!(restored.latest_full(), original.latest_full());
    assert_eq!(restored.calibration(), original.calibration());
    // The histogram goes on exactly. The calibration's sample window is not saved: the restored
    // trainer refits once it has a new window, with the next version number.
    let saved_calibration = state.calibration.as_ref().map_or(0, |c| c.version);
    let mut refitted = None;
    for k in 6..14 {
        let laser = render(&mut sim, k, &mut frame);
        let a = original
            .on_frame(&frame, &view(&laser), stamp_ns(&sim, k))
            .expect("train");
        let b = restored
            .on_frame(&frame, &view(&laser), stamp_ns(&sim, k))
            .expect("train");
        assert_eq!(a.increment, b.increment, "frame {k}");
        assert_eq!(a.full, b.full, "frame {k}");
        refitted = refitted.or(b.calibration.map(|c| c.version));
    }
    assert!(restored.histogram().version() > state.published.version);
    assert_eq!(
        refitted,
        Some(saved_calibration + 1),
        "the restored trainer refits, numbering on"
    );
}

/// Issue 30: increments are applied in place and the classifier made once before the next
/// frame; what it decides is what a classifier made from scratch of the same counts decides,
/// through a colour transfer and outside RGB too, and a refused increment changes nothing.
#[test]
fn increments_applied_in_place_classify_as_a_model_made_from_scratch() {
    let geometry = small_geometry();
    let mut transfer = [[0u8; 256]; 3];
    for (c, row) in transfer.iter_mut().enumerate() {
        for (v, out) in row.iter_mut().enumerate() {
            *out = ((v as f64) * [1.2, 1.0, 0.8][c]).min(255.0) as u8;
        }
    }
    let mut ranger = RangerCore::new("r1", geometry, rangefinder::ScannerParams::default());
    ranger.set_colour_transfer(Some(transfer)).expect("transfer");
    let bins = rangefinder::ColourLayout {
        space: rangefinder::ColourSpace::Hsv,
        bins_per_channel: 8,
    }
    .bins() as u32;
    let entries = |k: u32| -> Vec<(u32, u64)> {
        (0..12)
            .map(|i| ((i * 37 + k * 11) % bins, u64::from(1 + (i + k) % 5)))
            .collect()
    };
    let update = |version: u64, k: u32, full: bool| {
        let (floor, obstacles) = (entries(k), entries(k + 100));
        HistogramUpdate {
            fleet: "f".into(),
            trainer_id: "t".into(),
            version,
            colour_space: proto::ColourSpace::Hsv,
            bins_per_channel: 8,
            total: floor.iter().map(|e| e.1).sum(),
            entries: floor,
            obstacle_total: obstacles.iter().map(|e| e.1).sum(),
            obstacle_entries: obstacles,
            rule: proto::FreeSpaceRuleWire::TwoClass {
                prior_ratio: 1.0,
                min_free_share: 0.001,
            },
            decay: 0.93,
            nonfree_pixels: 20,
            grouped_pixels: 2,
            full,
        }
    };
    ranger.on_histogram(&update(2, 0, true)).expect("full");
    // The same counts the old way: each increment on a copy, decayed, added.
    let (floor, obstacles) = crate::convert::sparse_of(&update(2, 0, true));
    let mut expected = rangefinder::ColourModel {
        floor: rangefinder::ColourHistogram::from_sparse(&floor).expect("floor"),
        obstacles: rangefinder::ColourHistogram::from_sparse(&obstacles).expect("obstacles"),
        rule: crate::convert::rule_of(update(2, 0, true).rule),
    };
    for version in 3..15 {
        let u = update(version, version as u32, false);
        ranger.on_histogram(&u).expect("increment");
        let (floor, obstacles) = crate::convert::sparse_of(&u);
        expected.decay(u.decay);
        expected.floor.apply_update(&floor).expect("floor");
        expected.obstacles.apply_update(&obstacles).expect("obstacles");
    }
    // Refused, changing nothing: a NaN forgetting factor (it used to zero every count), a
    // NaN prior, a bin out of range.
    let mut nan_decay = update(15, 15, false);
    nan_decay.decay = f64::NAN;
    let mut nan_rule = update(15, 15, false);
    nan_rule.rule = proto::FreeSpaceRuleWire::TwoClass {
        prior_ratio: f64::NAN,
        min_free_share: 0.001,
    };
    let mut out_of_range = update(15, 15, false);
    out_of_range.entries[0].0 = bins;
    for bad in [nan_decay, nan_rule, out_of_range] {
        assert!(ranger.on_histogram(&bad).is_err());
    }
    let counts = |m: &rangefinder::ColourModel| (m.floor.to_sparse().entries, m.obstacles.to_sparse().entries, m.rule);
    assert_eq!(ranger.model().map(counts), Some(counts(&expected)));
    assert_eq!(ranger.histogram_version(), 14, "the sender's numbering, one apart");
    let want = expected.classifier_through(Some(&transfer)).expect("from scratch");
    let got = ranger.current_classifier().expect("a classifier").clone();
    assert_eq!(got, want);
    // The decisions are not all alike (the comparison means something).
    let free = got.free_bins();
    assert!(free > 100 && free < (1 << 18) - 100, "{free} free cells");
    assert_eq!(ranger.classifier_failures, 0);
}

/// Competence and the untrusted flag of each scan of `ranger` over frames `frames` of `sim`
/// (the robot's own odometry-free path: true poses).
fn competence_over(
    ranger: &mut RangerCore,
    sim: &mut Simulation,
    frames: std::ops::Range<u64>,
) -> Vec<(Option<f64>, bool, bool)> {
    let g = sim.robots[0].camera().geometry;
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let mut out = Vec::new();
    for k in frames {
        sim.render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        let pose = sim.true_pose(0, k);
        let mut header = FrameHeader::rgb8("r1", k, stamp_ns(sim, k), g.width_px, g.height_px);
        header.odometry_pose = [pose.x_m, pose.y_m, pose.yaw_rad];
        let scan = ranger.scan_frame(&header, &frame).expect("scan").expect("a scan");
        let untrusted = scan.flags.contains(&proto::messages::FLAG_HIT_UNTRUSTED);
        let trusted = scan.flags.contains(&proto::messages::FLAG_HIT);
        assert!(
            !(untrusted && trusted),
            "frame {k}: a scan's hits are trusted or not, all alike"
        );
        out.push((ranger.competence(), untrusted, trusted));
    }
    out
}

#[test]
fn a_ranger_on_a_floor_its_model_never_saw_sends_no_walls_learns_the_floor_and_trusts_itself_again() {
    let (inputs, mut concrete) = trained_room(4);
    let coated_text = ROOM.replacen("colour = [128, 127, 123]", "colour = [96, 128, 112]", 1);
    assert_ne!(coated_text, ROOM);
    let mut coated = Simulation::new(parse_scenario(&coated_text, "coated.toml").expect("coated"));
    let g = concrete.robots[0].camera().geometry;
    let frames = 0..coated.frame_count.min(20);
    let mut r = inputs.rangefinder.clone();
    r.competence_threshold = 0.5;
    r.self_supervised = true;
    let ranger = |r: &config::RangefinderConfig| {
        let mut ranger = inputs.self_supervised(g, r);
        ranger.set_competence_threshold(r.competence_threshold);
        ranger
    };
    // The floor the model was trained on: known competence is high, every scan trusted.
    let on_concrete = competence_over(&mut ranger(&r), &mut concrete, frames.clone());
    let known: Vec<f64> = on_concrete.iter().filter_map(|c| c.0).collect();
    assert!(
        known.len() >= 5,
        "competence known once the robot has driven: {on_concrete:?}"
    );
    assert!(
        known.iter().all(|&c| c > 0.8),
        "the model applies on its own floor: {known:?}"
    );
    assert!(
        on_concrete.iter().all(|c| !c.1),
        "no scan untrusted on the trained floor"
    );
    // A coated floor: the first known competence is low and those scans send no walls …
    let mut learning = ranger(&r);
    let on_coated = competence_over(&mut learning, &mut coated, frames.clone());
    let first = on_coated.iter().position(|c| c.0.is_some()).expect("known");
    assert!(on_coated[first].0.expect("known") < 0.5, "{on_coated:?}");
    assert!(
        on_coated[first].1 || !on_coated[first].2,
        "no trusted wall from a model that does not apply"
    );
    // … until the ranger has learned the coating from its own path and trusts itself again.
    let last = on_coated.last().expect("frames");
    assert!(last.0.expect("known") > 0.5 && !last.1, "{on_coated:?}");
    assert!(learning.pixels_self_learned() > 0);
    // Without learning the footprint only checks: the coating stays unknown to the model.
    r.self_supervised = false;
    let mut checking = ranger(&r);
    let unlearned = competence_over(&mut checking, &mut coated, frames);
    assert!(unlearned.iter().filter_map(|c| c.0).all(|c| c < 0.5), "{unlearned:?}");
    assert_eq!(checking.pixels_self_learned(), 0);
    assert!(checking.scans_untrusted > 0);
}
