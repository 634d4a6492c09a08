//! Bad input on every key a service subscribes to, and a frame whose header lies: each is
//! rejected with a logged reason and counted, and the services go on (and still accept good
//! input afterwards).

use super::*;
use proto::{FrameHeader, MAX_MESSAGE_BYTES, Pose2D, SensorKind};
use transport::{FrameBus, FramePublisher};

/// Three bad payloads: junk, a valid message with a wrong schema version, too many bytes.
fn bad_payloads(valid: Vec<u8>) -> [Vec<u8>; 3] {
    let mut wrong_version = valid;
    wrong_version[4] = 99;
    [
        b"definitely not an omnirange message".to_vec(),
        wrong_version,
        vec![0u8; MAX_MESSAGE_BYTES + 1],
    ]
}

fn scan_of(robot: &str) -> RangeScan {
    RangeScan {
        robot_id: robot.into(),
        seq: 0,
        stamp_ns: crate::now_ns(),
        sensor: SensorKind::Omnicam,
        bearings_rad: vec![0.0, 1.0],
        ranges_m: vec![1.0, 2.0],
        flags: vec![0, 0],
        odometry_pose: Pose2D::default(),
        ground_truth_pose: Some(Pose2D {
            x_m: 1.0,
            y_m: 2.0,
            yaw_rad: 0.0,
        }),
        histogram_version: 1,
        calibration_version: 0,
        frame_seq: 0,
    }
}

#[test]
fn garbage_on_every_subscribed_key_is_counted_and_a_lying_frame_is_rejected() {
    let mut h = Harness::new("garbage");
    let rt = runtime();
    let tester = h.open_peer(&rt);
    let aggregator = h.aggregator();
    let ranger = h.ranger("r2", CalibrationSource::Intrinsic);
    let s = scenario();
    let fleet = s.fleet.name.clone();
    let camera = config::camera_of(&s.robots[2].camera).expect("camera");
    let model_id = config::camera_model_id(&camera);
    let histogram = HistogramUpdate {
        fleet: fleet.clone(),
        trainer_id: "t1".into(),
        version: 3,
        colour_space: proto::ColourSpace::Rgb,
        bins_per_channel: 16,
        entries: vec![(100, 50), (2000, 50)],
        total: 100,
        obstacle_entries: Vec::new(),
        obstacle_total: 0,
        rule: proto::FreeSpaceRuleWire::OneClass { theta: 0.01 },
        decay: 1.0,
        nonfree_pixels: 20,
        grouped_pixels: 2,
        full: true,
    };
    let calibration = CameraCalibration {
        fleet: fleet.clone(),
        camera_model_id: model_id.clone(),
        version: 1,
        range_model: proto::RangeModelWire::Equiangular {
            viewpoint_height_m: 0.6,
            alpha_px_per_rad: 60.0,
        },
    };
    let keyed: [(String, Vec<u8>); 3] = [
        (keys::histogram(&fleet), proto::encode(&histogram).expect("encode")),
        (
            keys::calibration(&fleet, &model_id),
            proto::encode(&calibration).expect("encode"),
        ),
        (keys::scan(&fleet, "r2"), proto::encode(&scan_of("r2")).expect("encode")),
    ];
    rt.block_on(async {
        for (key, valid) in &keyed {
            for bad in bad_payloads(valid.clone()) {
                transport::publish_bytes(&tester, key, bad).await.expect("put");
            }
        }
        // Then good input on the same keys: one scan, and the histogram the ranger waits for.
        transport::publish(&tester, &keys::scan(&fleet, "r2"), &scan_of("r2"))
            .await
            .expect("scan");
        transport::publish(&tester, &keys::histogram(&fleet), &histogram)
            .await
            .expect("histogram");
    });
    let agg: AggregatorReport = h.wait_status("aggregator", Duration::from_secs(30), |a: &AggregatorReport| {
        a.decode_rejected == 3 && a.scans_merged == 1
    });
    assert_eq!(agg.scans_refused, 0);
    // The merged scan is in the map: a snapshot query answers with it, and tiles were published.
    let stats = DecodeStats::default();
    let snapshot = rt
        .block_on(transport::query::<proto::MapSnapshot>(
            &tester,
            &keys::map_snapshot(&fleet),
            Duration::from_secs(5),
            &stats,
        ))
        .expect("query")
        .expect("a snapshot");
    assert_eq!(snapshot.scans_merged, 1);
    assert!(
        snapshot.tiles.iter().any(|t| t.log_odds_q4.iter().any(|&v| v > 0)),
        "an occupied cell"
    );
    let updates = rt.block_on(async {
        let sub = transport::subscribe(&tester, &keys::map_update(&fleet))
            .await
            .expect("subscribe");
        // One more scan: its tiles go out within the update period (1 s).
        transport::publish(&tester, &keys::scan(&fleet, "r2"), &scan_of("r2"))
            .await
            .expect("scan");
        tokio::time::timeout(
            Duration::from_secs(5),
            transport::receive::<proto::MapUpdate>(&sub, &stats),
        )
        .await
    });
    let (_, update) = updates.expect("a map update within 5 s").expect("decodes");
    assert!(!update.tiles.is_empty());
    let got: RangerReport = h.wait_status("ranger-r2", Duration::from_secs(30), |r: &RangerReport| {
        r.decode_rejected == 6 && r.histogram_updates == 1
    });
    assert_eq!(got.last_histogram_version, 3);

    // A frame whose header claims a longer stride than its payload holds.
    let bus = FrameBus::new(&h.prefix).expect("bus");
    let g = camera.geometry;
    let frames = FramePublisher::open(&bus, &fleet, "r2", g.width_px, g.height_px).expect("publisher");
    let mut header = FrameHeader::rgb8("r2", 0, crate::now_ns(), g.width_px, g.height_px);
    header.stride_bytes += 4;
    frames.update_connections().expect("connections");
    frames
        .publish(header, |_: &mut [u8]| Ok::<(), String>(()))
        .expect("publish");
    let got: RangerReport = h.wait_status("ranger-r2", Duration::from_secs(30), |r: &RangerReport| {
        r.feed.frames_rejected == 1
    });
    assert_eq!(got.scans_published, 0, "nothing scanned from a rejected frame");

    h.shutdown.trigger();
    let ranger = ranger.join().expect("the ranger did not crash");
    let agg = aggregator.join().expect("the aggregator did not crash");
    assert_eq!((ranger.decode_rejected, ranger.feed.frames_rejected), (6, 1));
    assert_eq!((agg.decode_rejected, agg.scans_merged), (3, 2));
    assert!(agg.map_updates_published >= 1 && agg.snapshots_served == 1);
    assert!(h.dir.join("maps/map.png").exists(), "maps written at shutdown");
}

#[test]
fn a_consumer_that_dies_holding_a_frame_gets_it_again_from_a_lock_step_driver() {
    let h = Harness::new("resend");
    let scenario = scenario();
    let robot = scenario.robots.iter().find(|r| r.id == "r2").expect("r2");
    let (w, hgt) = (robot.camera.width_px, robot.camera.height_px);
    let sims = Shutdown::new();
    let driver = h.sim("r2", &sims);
    let bus = FrameBus::new(&h.prefix).expect("bus");
    let mut used = 0u64;
    let mut first = crate::feed::FrameFeed::open(&bus, "small", "r2", w, hgt).expect("first consumer");
    let deadline = Instant::now() + Duration::from_secs(60);
    while used < 5 {
        assert!(Instant::now() < deadline, "no frames");
        if first.poll(|_, _| ()).expect("poll").is_some() {
            used += 1;
        }
    }
    // It acknowledged frame 4, so the driver sends frame 5 (a 320x240 render: milliseconds)
    // into its buffer, and it dies holding it. Had frame 5 gone out after the second consumer
    // connected, the test would see no resend and fail; 300 ms is a wide margin for that.
    std::thread::sleep(Duration::from_millis(300));
    drop(first);
    let mut second = crate::feed::FrameFeed::open(&bus, "small", "r2", w, hgt).expect("second consumer");
    let mut seqs = Vec::new();
    while !driver.is_finished() || seqs.is_empty() {
        assert!(Instant::now() < deadline, "the driver stalled after {seqs:?}");
        if let Some((header, ())) = second.poll(|_, _| ()).expect("poll") {
            seqs.push(header.seq);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let report = driver.join().expect("driver");
    assert!(report.done, "{report:?}");
    assert!(
        report.frames_resent >= 1,
        "the frame it waited on went out again: {report:?}"
    );
    assert_eq!(
        seqs.first(),
        Some(&5),
        "the new consumer starts with the frame the dead one held"
    );
    assert_eq!(
        used + seqs.len() as u64,
        report.frame_count,
        "every frame used exactly once: {seqs:?}"
    );
}
