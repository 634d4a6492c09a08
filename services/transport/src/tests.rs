//! Real iceoryx2 and zenoh, started by the tests themselves (isolated prefix, loopback only).

use crate::*;
use proto::{ColourSpace, FrameError, FrameHeader, HistogramUpdate};
use std::time::Duration;
use world::{Simulation, parse_scenario};

fn unique(name: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!("omnirange_test_{name}_{}_{nanos}_", std::process::id())
}

/// A two-thread tokio runtime for the zenoh tests.
fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime")
}

const ROOM: &str = include_str!("../../../tests/data/small_room.toml");

#[test]
fn frames_travel_zero_copy_and_a_lying_header_is_rejected() {
    let mut sim = Simulation::new(parse_scenario(ROOM, "small_room.toml").expect("scenario"));
    let g = sim.robots[0].camera().geometry;
    let (w, h) = (g.width_px, g.height_px);
    let bus = FrameBus::new(&unique("frames")).expect("bus");
    let mut subscriber = FrameSubscriber::open(&bus, "fleet1", "t1", w, h).expect("subscriber");
    let publisher = FramePublisher::open(&bus, "fleet1", "t1", w, h).expect("publisher");
    for k in 0..3u64 {
        let header = FrameHeader::rgb8("t1", k, k * 500_000_000, w, h);
        // The renderer writes straight into the shared-memory loan.
        publisher
            .publish(header, |pixels| sim.render_frame(0, k, pixels, w as usize * 3, None))
            .expect("publish");
        let mut offline = vec![0u8; g.packed_frame_bytes()];
        sim.render_frame(0, k, &mut offline, w as usize * 3, None)
            .expect("render");
        let same = subscriber
            .try_receive(|header, pixels| (header.seq, pixels == offline.as_slice()))
            .expect("receive")
            .expect("a frame");
        assert_eq!(same, (k, true), "frame {k} differs from the offline render");
    }
    assert!(subscriber.try_receive(|_, _| ()).expect("receive").is_none());
    // A header that claims another camera size is rejected, counted, and not handed out.
    let lying = FrameHeader::rgb8("t1", 9, 0, w / 2, h);
    publisher.publish(lying, |_| Ok::<(), String>(())).expect("publish");
    match subscriber.try_receive(|_, _| ()) {
        Err(TransportError::Frame {
            seq: 9,
            source: FrameError::Geometry { .. },
            ..
        }) => {}
        other => panic!("expected a rejected frame, got {other:?}"),
    }
    assert_eq!(subscriber.rejected, 1);
}

#[test]
fn a_waiting_consumer_is_woken_by_the_frame_and_polls_when_no_driver_notifies() {
    let (w, h) = (8, 6);
    let prefix = unique("ready");
    let bus = FrameBus::new(&prefix).expect("bus");
    let mut subscriber = FrameSubscriber::open(&bus, "fleet1", "r1", w, h).expect("subscriber");
    // No driver yet: nothing to wait for, the consumer polls.
    assert_eq!(
        subscriber.wait(Duration::from_secs(5)).expect("wait"),
        Woken::NoNotifier
    );
    let publisher = FramePublisher::open(&bus, "fleet1", "r1", w, h).expect("publisher");
    // A driver, no frame: the wait times out.
    assert_eq!(
        subscriber.wait(Duration::from_millis(20)).expect("wait"),
        Woken::TimedOut
    );
    drop(publisher);
    assert_eq!(
        subscriber.wait(Duration::from_secs(5)).expect("wait"),
        Woken::NoNotifier
    );
    // A driver in another thread (its own node: iceoryx2 ports stay in their thread) sends a
    // frame 30 ms after it connected.
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let driver = std::thread::spawn(move || {
        let bus = FrameBus::new(&prefix).expect("driver bus");
        let publisher = FramePublisher::open(&bus, "fleet1", "r1", w, h).expect("publisher");
        ready_tx.send(()).expect("ready");
        std::thread::sleep(Duration::from_millis(30));
        let pixels = vec![7u8; (w * h * 3) as usize];
        let sent = publisher.publish_copy(FrameHeader::rgb8("r1", 0, 1, w, h), &pixels);
        let failures = publisher.notify_failures();
        let _ = done_rx.recv_timeout(Duration::from_secs(30));
        (sent, failures)
    });
    ready_rx
        .recv_timeout(Duration::from_secs(30))
        .expect("driver connected");
    // Woken by the frame long before the 30 s timeout.
    assert_eq!(subscriber.wait(Duration::from_secs(30)).expect("wait"), Woken::Notified);
    assert_eq!(
        subscriber.try_receive(|header, _| header.seq).expect("receive"),
        Some(0)
    );
    // The notification was taken by the wait: the next one times out again.
    assert_eq!(
        subscriber.wait(Duration::from_millis(20)).expect("wait"),
        Woken::TimedOut
    );
    done_tx.send(()).expect("done");
    let (sent, failures) = driver.join().expect("driver");
    sent.expect("publish");
    assert_eq!(failures, 0);
}

#[test]
fn a_histogram_crosses_zenoh_and_malformed_bytes_are_counted_not_fatal() {
    let runtime = runtime();
    runtime.block_on(async {
        let (a, b) = loopback_pair().await.expect("loopback sessions");
        let key = proto::keys::histogram("fleet1");
        let subscriber = subscribe(&b, &key).await.expect("subscriber");
        let stats = DecodeStats::default();
        let update = HistogramUpdate {
            fleet: "fleet1".into(),
            trainer_id: "t1".into(),
            version: 1,
            colour_space: ColourSpace::Rgb,
            bins_per_channel: 8,
            entries: vec![(73, 10)],
            total: 10,
            obstacle_entries: Vec::new(),
            obstacle_total: 0,
            rule: proto::FreeSpaceRuleWire::OneClass { theta: 0.075 },
            decay: 1.0,
            nonfree_pixels: 20,
            grouped_pixels: 2,
            full: true,
        };
        // Until the sessions have met, puts go nowhere: retry the pair until one arrives.
        let mut received = None;
        for _ in 0..50 {
            publish_bytes(&a, &key, vec![1u8, 2, 3]).await.expect("put garbage");
            publish(&a, &key, &update).await.expect("publish");
            if let Ok(Ok(got)) = tokio::time::timeout(
                Duration::from_millis(100),
                receive::<HistogramUpdate>(&subscriber, &stats),
            )
            .await
            {
                received = Some(got);
                break;
            }
        }
        let (got_key, got) = received.expect("no histogram within 5 s");
        assert_eq!(got_key, key);
        assert_eq!(got, update);
        // Now that the sessions have met, garbage then a good message: in order on one key,
        // so the garbage was seen (and counted) before the good message arrives. One CI run
        // (stop 23, a loaded 2-core machine) saw a sample not arrive within 5 s on the linked
        // pair; what is checked here is our decoding and counting, so a lost pair is sent
        // again (bounded) and the attempts are printed.
        let rejected_before = stats.rejected();
        let mut again = None;
        for attempt in 1..=10 {
            publish_bytes(&a, &key, vec![1u8, 2, 3]).await.expect("put garbage");
            publish(&a, &key, &update).await.expect("publish");
            match tokio::time::timeout(Duration::from_secs(1), receive::<HistogramUpdate>(&subscriber, &stats)).await {
                Ok(got) => {
                    again = Some(got.expect("decodes").1);
                    break;
                }
                Err(_) => eprintln!("attempt {attempt}: no histogram within 1 s on a linked pair"),
            }
        }
        let again = again.expect("the good message within 10 attempts of 1 s");
        assert_eq!(again, update);
        assert!(stats.rejected() > rejected_before, "the garbage was not counted");
    });
}

#[test]
fn the_deploy_iceoryx2_config_loads_and_laser_sweeps_are_checked() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let config = root.join("deploy/iceoryx2/iceoryx2.toml");
    let bus = FrameBus::from_config_file(&config, &unique("cfg")).expect("the shipped config loads");
    let missing = FrameBus::from_config_file(&root.join("deploy/iceoryx2/missing.toml"), &unique("cfg2"));
    let err = missing.expect_err("a missing file is an error").to_string();
    assert!(err.contains("missing.toml"), "{err}");
    // A laser sweep over the configured node: its header is checked against the payload.
    let mut subscriber = LaserSubscriber::open(&bus, "fleet1", "t1").expect("subscriber");
    let publisher = LaserPublisher::open(&bus, "fleet1", "t1", 181).expect("publisher");
    let header = proto::LaserHeader {
        seq: 7,
        angle_min_rad: -1.5,
        angle_increment_rad: 0.0175,
        max_range_m: 19.8,
        ..proto::LaserHeader::default()
    };
    publisher.publish(header, &[1.0, 2.5, 19.8]).expect("publish");
    let (got, ranges) = subscriber.try_receive().expect("receive").expect("a sweep");
    assert_eq!((got.seq, got.beams), (7, 3));
    assert_eq!(ranges, vec![1.0, 2.5, 19.8]);
    let bad = proto::LaserHeader {
        max_range_m: f64::NAN,
        ..header
    };
    publisher.publish(bad, &[1.0]).expect("publish");
    assert!(matches!(
        subscriber.try_receive(),
        Err(TransportError::Laser { seq: 7, .. })
    ));
    assert_eq!(subscriber.rejected, 1);
    // Issue 29: NaN, negative and infinite ranges are no measurement or no return, and a pose
    // that is not finite rejects the sweep (they used to reach the trainer's scan and end it).
    let nan_beams = [f64::NAN, -1.0, f64::NEG_INFINITY, f64::INFINITY, 25.0, 3.0];
    publisher.publish(header, &nan_beams).expect("publish");
    let (_, ranges) = subscriber.try_receive().expect("receive").expect("a sweep");
    assert_eq!(ranges, vec![0.0, 0.0, 0.0, 19.8, 19.8, 3.0]);
    assert_eq!(subscriber.invalid_beams, 3);
    let nan_pose = proto::LaserHeader {
        odometry_pose: [f64::NAN, 2.5, 0.0],
        ..header
    };
    publisher.publish(nan_pose, &[1.0]).expect("publish");
    let err = subscriber
        .try_receive()
        .expect_err("a NaN pose is rejected")
        .to_string();
    assert!(err.contains("odometry_pose") && err.contains("not finite"), "{err}");
    assert_eq!(subscriber.rejected, 2);
}

#[test]
fn a_listen_port_taken_by_another_process_is_replaced_by_a_free_one() {
    let runtime = runtime();
    // Another process holds the first port the picker offers (as when an outgoing connection
    // or another run takes a port between the pick and zenoh's bind).
    let squatter = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    let taken = squatter.local_addr().expect("addr").port();
    let mut offered = Vec::new();
    let mut picks = 0;
    let mut pick = |host: &str| {
        picks += 1;
        let port = if picks == 1 {
            taken
        } else {
            std::net::TcpListener::bind((host, 0))
                .expect("bind")
                .local_addr()
                .expect("addr")
                .port()
        };
        offered.push(port);
        Ok(port)
    };
    let config = ZenohConfig {
        mode: "peer".into(),
        listen: vec!["tcp/127.0.0.1:0".into()],
        connect: vec![],
        security: None,
    };
    let (session, listen) = runtime
        .block_on(zenoh_bus::open_listening_with(&config, &mut pick))
        .expect("session");
    assert_eq!(offered.len(), 2, "one retry after the taken port: {offered:?}");
    assert_eq!(offered[0], taken);
    assert_eq!(listen, vec![format!("tcp/127.0.0.1:{}", offered[1])]);
    // An explicit port that is taken stays an error (a deployment's choice must not move).
    let explicit = ZenohConfig {
        listen: vec![format!("tcp/127.0.0.1:{taken}")],
        ..config
    };
    match runtime.block_on(open_session_listening(&explicit)) {
        Err(
            e @ TransportError::Zenoh {
                op: Operation::Open, ..
            },
        ) => {
            // The operation is typed, zenoh's error kept as the source, and the message names both.
            let source = std::error::Error::source(&e).expect("zenoh's error as the source");
            assert!(source.to_string().contains("in use"), "{source}");
            assert!(e.to_string().starts_with("zenoh: cannot open a session: "), "{e}");
        }
        Ok(_) => panic!("an explicit port in use was accepted"),
        Err(other) => panic!("unexpected error {other}"),
    }
    drop(session);
    drop(squatter);
}

#[test]
fn a_frame_service_created_first_by_a_foreign_process_with_other_settings_is_used_as_it_is() {
    use iceoryx2::prelude::*;
    let prefix = unique("foreign");
    let bus = FrameBus::new(&prefix).expect("bus");
    // A camera driver's own node creates the service first: buffer 2 (< omnirange's 4), two
    // publishers, a history of 1.
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes()).expect("prefix");
    let driver = NodeBuilder::new()
        .config(&config)
        .create::<ipc::Service>()
        .expect("node");
    let name = proto::keys::frame_service("fleet1", "r9");
    let service_name: ServiceName = name.as_str().try_into().expect("name");
    let service = driver
        .service_builder(&service_name)
        .publish_subscribe::<[u8]>()
        .user_header::<FrameHeader>()
        .subscriber_max_buffer_size(2)
        .max_publishers(2)
        .history_size(1)
        .create()
        .expect("foreign service");
    let (w, h) = (8, 4);
    let mut subscriber = FrameSubscriber::open(&bus, "fleet1", "r9", w, h).expect("subscriber on the foreign service");
    assert_eq!(subscriber.publishers(), 0);
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(w as usize * h as usize * 3)
        .create()
        .expect("foreign publisher");
    assert_eq!(subscriber.publishers(), 1, "the foreign publisher is seen");
    let mut sample = publisher.loan_slice(w as usize * h as usize * 3).expect("loan");
    *sample.user_header_mut() = FrameHeader::rgb8("r9", 0, 1, w, h);
    sample.send().expect("send");
    let seq = subscriber.try_receive(|header, _| header.seq).expect("receive");
    assert_eq!(seq, Some(0));
    assert_eq!(subscriber.service_name(), name);
}

#[test]
fn a_session_that_reaches_none_of_its_endpoints_is_not_ready() {
    runtime().block_on(async {
        let unused = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
        let port = unused.local_addr().expect("port").port();
        drop(unused);
        let nowhere = vec![format!("tcp/127.0.0.1:{port}")];
        let config = ZenohConfig {
            mode: "peer".into(),
            listen: vec![],
            connect: nowhere.clone(),
            security: None,
        };
        let lonely = open_session(&config).await.expect("open");
        let e = wait_connected(&lonely, &nowhere, Duration::from_millis(300))
            .await
            .expect_err("nobody there");
        assert!(e.to_string().contains(&nowhere[0]), "{e}");
        let (a, b) = loopback_pair().await.expect("pair");
        wait_connected(&b, &["the pair".into()], Duration::from_secs(10))
            .await
            .expect("linked");
        for s in [lonely, a, b] {
            close(&s).await.expect("close");
        }
    });
}

/// deploy/zenoh's router and robot configs, on a free loopback port, in a fresh folder.
fn deploy_zenoh_configs(name: &str) -> (std::path::PathBuf, std::path::PathBuf, std::path::PathBuf) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("port")
        .port();
    let dir = std::env::temp_dir().join(unique(name));
    std::fs::create_dir_all(&dir).expect("dir");
    let write = |file: &str, from: &str, to: &str| {
        let text = std::fs::read_to_string(root.join("deploy/zenoh").join(file)).expect(file);
        assert!(text.contains(from), "{file} names {from}");
        let path = dir.join(file);
        std::fs::write(&path, text.replace(from, to)).expect("write");
        path
    };
    let router = write("router.json5", "tcp/0.0.0.0:7447", &format!("tcp/127.0.0.1:{port}"));
    let robot = write("robot.json5", "BASE_STATION:7447", &format!("127.0.0.1:{port}"));
    (router, robot, dir)
}

#[test]
fn the_deploy_zenoh_configs_route_every_robot_through_the_router_only() {
    let (router, robot, dir) = deploy_zenoh_configs("zenoh-deploy");
    runtime().block_on(async {
        let router = ZenohSetup::File(router).open().await.expect("router");
        let a = ZenohSetup::File(robot.clone())
            .open()
            .await
            .expect("robot a: ready means linked");
        let b = ZenohSetup::File(robot).open().await.expect("robot b");
        let sub = subscribe(&b, "omnirange/f/robot/r1/scan").await.expect("subscribe");
        tokio::time::sleep(Duration::from_millis(300)).await;
        publish_bytes(&a, "omnirange/f/robot/r1/scan", b"x".to_vec())
            .await
            .expect("put");
        let got = tokio::time::timeout(Duration::from_secs(5), sub.recv()).await;
        assert!(
            got.is_ok_and(|s| s.is_ok()),
            "a robot's message reaches the other through the router"
        );
        for s in [&a, &b] {
            assert_eq!(s.peers().await, 0, "no direct robot-to-robot link");
            assert_eq!(s.routers().await, 1, "one link: the router");
        }
        for s in [a, b, router] {
            close(&s).await.expect("close");
        }
    });
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_aggregator_started_late_behind_the_router_gets_every_cached_scan() {
    use proto::{Pose2D, RangeScan, SensorKind};
    let (router, robot, dir) = deploy_zenoh_configs("zenoh-recover");
    runtime().block_on(async {
        let router = ZenohSetup::File(router).open().await.expect("router");
        let ranger = ZenohSetup::File(robot.clone()).open().await.expect("ranger");
        let key = "omnirange/f/robot/r1/scan";
        let publisher = reliable::declare_cached_publisher(&ranger, key)
            .await
            .expect("publisher");
        for seq in 0..5u64 {
            let scan = RangeScan {
                robot_id: "r1".into(),
                seq,
                stamp_ns: seq,
                sensor: SensorKind::Omnicam,
                bearings_rad: vec![0.0],
                ranges_m: vec![1.0],
                flags: vec![0],
                odometry_pose: Pose2D {
                    x_m: 0.0,
                    y_m: 0.0,
                    yaw_rad: 0.0,
                },
                ground_truth_pose: None,
                histogram_version: 1,
                calibration_version: 0,
                frame_seq: seq,
            };
            reliable::publish_cached(&publisher, &scan).await.expect("publish");
        }
        // Nobody listened. The aggregator (a client too) starts now and asks for the cache.
        let aggregator = ZenohSetup::File(robot).open().await.expect("aggregator");
        let scans = reliable::subscribe_recovering(&aggregator, "omnirange/f/robot/*/scan")
            .await
            .expect("subscribe");
        let stats = DecodeStats::default();
        let mut seqs = Vec::new();
        while seqs.len() < 5 {
            match tokio::time::timeout(Duration::from_secs(10), receive::<RangeScan>(&scans, &stats)).await {
                Ok(Ok((_, scan))) => seqs.push(scan.seq),
                other => panic!("after {seqs:?}: {other:?}"),
            }
        }
        assert_eq!(seqs, vec![0, 1, 2, 3, 4], "the cache, in order");
        for s in [ranger, aggregator, router] {
            close(&s).await.expect("close");
        }
    });
    let _ = std::fs::remove_dir_all(&dir);
}
