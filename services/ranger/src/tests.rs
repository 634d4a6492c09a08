//! The ranger in lock step with a simulated camera: the trainer's histogram and calibration
//! arrive over a real zenoh session, frames over real iceoryx2 shared memory, and every scan
//! equals the offline rangefinder's scan of the same frame.

use crate::convert::{update_of, wire_of};
use crate::{RangerCore, Waiting};
use eval::accuracy::{scanner_params, train};
use proto::{CameraCalibration, FrameHeader, HistogramUpdate};
use rangefinder::{PolarScanner, RangeModel, RangeScan};
use std::time::Duration;
use transport::{DecodeStats, FrameBus, FramePublisher, FrameSubscriber, loopback_pair, publish, receive};
use world::{Simulation, parse_scenario};

const ROOM: &str = include_str!("../../../tests/data/small_room.toml");

#[test]
fn lock_step_scans_over_zenoh_and_iceoryx2_equal_the_offline_scans() {
    let scenario = parse_scenario(ROOM, "small_room.toml").expect("scenario");
    let params = scenario.rangefinder.clone();
    let mut sim = Simulation::new(scenario);
    let trained = train(&mut sim, 0, 6, &params).expect("train");
    let model = RangeModel::Lookup(trained.lookup.clone());
    let g = *sim.robots[0].camera();
    let geometry = g.geometry;
    let (w, h) = (geometry.width_px, geometry.height_px);

    // The trainer's messages, through a real zenoh session pair on loopback.
    let histogram = update_of(
        "fleet1",
        "t1",
        &trained.histogram.to_sparse(),
        params.probability_threshold,
        true,
    );
    let calibration = CameraCalibration {
        fleet: "fleet1".into(),
        camera_model_id: "cam640".into(),
        version: 1,
        range_model: wire_of(&model),
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let (got_histogram, got_calibration) = runtime.block_on(async {
        let (trainer, ranger) = loopback_pair().await.expect("loopback sessions");
        let hist_key = proto::keys::histogram("fleet1");
        let cal_key = proto::keys::calibration("fleet1", "cam640");
        let hist_sub = ranger.declare_subscriber(&hist_key).await.expect("sub");
        let cal_sub = ranger.declare_subscriber(&cal_key).await.expect("sub");
        let stats = DecodeStats::default();
        for _ in 0..50 {
            publish(&trainer, &hist_key, &histogram).await.expect("publish");
            if let Ok(Ok((_, got))) = tokio::time::timeout(
                Duration::from_millis(100),
                receive::<HistogramUpdate>(&hist_sub, &stats),
            )
            .await
            {
                publish(&trainer, &cal_key, &calibration).await.expect("publish");
                let (_, cal) =
                    tokio::time::timeout(Duration::from_secs(5), receive::<CameraCalibration>(&cal_sub, &stats))
                        .await
                        .expect("calibration within 5 s")
                        .expect("calibration");
                return (got, cal);
            }
        }
        panic!("no histogram within 5 s");
    });

    let mut ranger = RangerCore::new("r1", geometry, scanner_params(&params));
    let bus = FrameBus::new(&format!("omnirange_test_ranger_{}_", std::process::id())).expect("bus");
    let mut frames = FrameSubscriber::open(&bus, "fleet1", "r1", w, h).expect("subscriber");
    let camera = FramePublisher::open(&bus, "fleet1", "r1", w, h).expect("publisher");
    let offline = PolarScanner::new(geometry, w as usize * 3, &model, scanner_params(&params)).expect("scanner");
    let (mut radii, mut expected) = (Vec::new(), RangeScan::default());
    let mut pixels = vec![0u8; geometry.pixel_count() * 3];
    for k in 0..sim.frame_count {
        if k == 2 {
            // Before the histogram and the calibration, the ranger publishes nothing.
            assert_eq!(ranger.waiting_for(), Some(Waiting::Histogram));
            ranger.on_histogram(&got_histogram).expect("histogram");
            assert_eq!(ranger.waiting_for(), Some(Waiting::Calibration));
            ranger.on_calibration(&got_calibration).expect("calibration");
            assert_eq!(ranger.waiting_for(), None);
        }
        let mut header = FrameHeader::rgb8("r1", k, k * 500_000_000, w, h);
        let pose = sim.true_pose(0, k);
        header.ground_truth_pose = [pose.x_m, pose.y_m, pose.yaw_rad];
        camera
            .publish(header, |out| sim.render_frame(0, k, out, w as usize * 3, None))
            .expect("publish");
        let scan = frames
            .try_receive(|header, pixels| ranger.scan_frame(header, pixels))
            .expect("receive")
            .expect("frame")
            .expect("scan");
        if k < 2 {
            assert!(scan.is_none(), "frame {k}: scanned without a histogram");
            continue;
        }
        let scan = scan.expect("a scan once trained");
        sim.render_frame(0, k, &mut pixels, w as usize * 3, None)
            .expect("render");
        offline
            .scan(&pixels, &trained.classifier, &model, &mut radii, &mut expected)
            .expect("offline scan");
        let offline_ranges: Vec<f32> = expected.range_m.iter().map(|&r| r as f32).collect();
        let offline_flags: Vec<u8> = expected.flag.iter().map(|&f| f as u8).collect();
        assert_eq!(scan.ranges_m, offline_ranges, "frame {k}");
        assert_eq!(scan.flags, offline_flags, "frame {k}");
        assert_eq!(scan.seq, k - 2);
        assert_eq!(scan.histogram_version, trained.histogram.version());
        assert!(scan.ground_truth_pose.is_some());
        assert!(proto::decode::<proto::RangeScan>(&proto::encode(&scan).expect("encode")).is_ok());
    }
}

#[test]
fn increments_before_a_full_histogram_and_invalid_updates_are_refused() {
    let geometry = omnicam::ImageGeometry {
        width_px: 640,
        height_px: 480,
        centre_px: [320.0, 240.0],
        rim_radius_px: 230.0,
        self_mask_radius_px: 30.0,
        flip_lr: false,
    };
    let mut ranger = RangerCore::new("r1", geometry, rangefinder::ScannerParams::default());
    let mut update = HistogramUpdate {
        fleet: "f".into(),
        trainer_id: "t".into(),
        version: 2,
        colour_space: proto::ColourSpace::Rgb,
        bins_per_channel: 8,
        entries: vec![(5, 4)],
        total: 4,
        theta: 0.1,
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
    bad.bins_per_channel = 16;
    assert!(ranger.on_histogram(&bad).is_err());
    assert_eq!(ranger.histogram_version(), 2, "a refused update changes nothing");
    let mut increment = update.clone();
    increment.full = false;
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
        let model = crate::intrinsic_range_model(&camera, 3.8).expect("model");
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
fn the_trainer_refits_its_calibration_and_a_failed_fit_neither_stops_training_nor_drops_the_old_one() {
    use crate::trainer::{TrainerCore, TrainerSettings};
    use rangefinder::LaserScanView;
    let scenario = parse_scenario(ROOM, "small_room.toml").expect("scenario");
    let r = scenario.rangefinder.clone();
    let mut sim = Simulation::new(scenario);
    let camera = *sim.robots[0].camera();
    let settings = TrainerSettings {
        fleet: "f".into(),
        trainer_id: "t1".into(),
        camera_model_id: "cam".into(),
        bins_per_channel: r.bins_per_channel,
        theta: r.probability_threshold,
        margin_m: r.training_margin_m,
        scanner: scanner_params(&r),
        full_every: 100,
        warmup_frames: 2,
        calibration_frames: 2,
        recalibrate_every: 2,
    };
    let mut trainer = TrainerCore::new(settings, camera).expect("trainer");
    let g = camera.geometry;
    let mut frame = vec![0u8; g.pixel_count() * 3];
    let mut versions = Vec::new();
    for k in 0..8u64 {
        sim.render_frame(0, k, &mut frame, g.width_px as usize * 3, None)
            .expect("render");
        let laser = sim.laser_scan(0, k).expect("laser");
        // Frames 4 and 5 come with a sweep that hit nothing: no calibration samples at all.
        let blind = vec![laser.max_range_m; laser.ranges_m.len()];
        let ranges = if (4..6).contains(&k) { &blind } else { &laser.ranges_m };
        let view = LaserScanView {
            angle_min_rad: laser.angle_min_rad,
            angle_increment_rad: laser.angle_increment_rad,
            ranges_m: ranges,
            max_range_m: laser.max_range_m,
        };
        let out = trainer.on_frame(&frame, &view).expect("frame");
        if k >= 2 {
            assert!(out.increment.is_some(), "frame {k}: the histogram kept training");
        }
        if k == 5 {
            assert!(
                out.calibration_error.is_some(),
                "frame 5: a window without samples cannot fit"
            );
            assert_eq!(trainer.calibration().map(|c| c.version), Some(1), "the old fit stays");
        } else {
            assert!(
                out.calibration_error.is_none(),
                "frame {k}: {:?}",
                out.calibration_error
            );
        }
        if let Some(c) = out.calibration {
            versions.push((k, c.version));
        }
    }
    // Published at the end of frame 1; first fit after 2 calibration frames (frame 3), then
    // every 2 frames: frame 5 failed, frame 7 fits version 2 on frames 6–7.
    assert_eq!(versions, vec![(3, 1), (7, 2)]);
}
