//! Services in lock step produce exactly the offline rangefinder's scans, and a late joiner
//! gets the latest histogram at once.

use super::*;
use rangefinder::{ColourHistogram, ColourModel, PolarScanner};
use service_cores::convert::{range_model_of, rule_of, sparse_of};
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

#[derive(Default)]
struct Seen {
    histograms: Vec<HistogramUpdate>,
    calibrations: Vec<CameraCalibration>,
    scans: Vec<RangeScan>,
}

#[test]
fn a_lock_step_ranger_scans_exactly_like_the_offline_rangefinder() {
    let mut h = Harness::new("lockstep");
    let rt = runtime();
    // The observer: the first peer, so that every service connects to it.
    let session = h.open_peer(&rt);
    let seen = Arc::new(Mutex::new(Seen::default()));
    let fleet = scenario().fleet.name;
    let subscribe = |key: String| rt.block_on(transport::subscribe(&session, &key)).expect("subscribe");
    let hist_sub = subscribe(keys::histogram(&fleet));
    let cal_sub = subscribe(keys::all_calibrations(&fleet));
    let scan_sub = subscribe(keys::scan(&fleet, "r1"));
    let stats = Arc::new(DecodeStats::default());
    {
        let (seen, stats) = (seen.clone(), stats.clone());
        rt.spawn(async move {
            loop {
                tokio::select! {
                    Ok(s) = hist_sub.recv() => {
                        if let Some((_, m)) = decode_sample::<HistogramUpdate>(&s, &stats) { seen.lock().expect("lock").histograms.push(m); }
                    }
                    Ok(s) = cal_sub.recv() => {
                        if let Some((_, m)) = decode_sample::<CameraCalibration>(&s, &stats) { seen.lock().expect("lock").calibrations.push(m); }
                    }
                    Ok(s) = scan_sub.recv() => {
                        if let Some((_, m)) = decode_sample::<RangeScan>(&s, &stats) { seen.lock().expect("lock").scans.push(m); }
                    }
                }
            }
        });
    }
    let trainer = h.trainer("t1");
    // The paper's ranger: no footprint (self-supervision fuses its own counts, which the
    // offline rangefinder below does not have).
    let ranger = h.ranger_with("r1", CalibrationSource::Published, |r| {
        r.self_supervised = false;
        r.competence_threshold = 0.0;
    });
    let sims = Shutdown::new();
    let drivers = [h.sim("t1", &sims), h.sim("r1", &sims)];
    let driven: Vec<_> = drivers.into_iter().map(|d| d.join().expect("driver")).collect();
    assert!(driven.iter().all(|d| d.done), "{driven:?}");
    h.shutdown.trigger();
    let (trainer, ranger) = (trainer.join().expect("trainer"), ranger.join().expect("ranger"));
    // The subscriber may still be taking the last scans: wait for the count, with a deadline.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while (seen.lock().expect("lock").scans.len() as u64) < ranger.scans_published
        && std::time::Instant::now() < deadline
    {
        std::thread::sleep(Duration::from_millis(10));
    }
    let seen = seen.lock().expect("lock");
    assert_eq!(stats.rejected(), 0);
    assert_eq!(ranger.scans_published, seen.scans.len() as u64, "{ranger:?}");
    assert!(ranger.scans_published > 10, "{ranger:?}");
    // Lock step: the ranger held its frames until it had both, so it scanned every frame.
    assert_eq!(ranger.feed.frames_used, driven[1].frame_count);
    assert_eq!(ranger.frames_waiting, 0);
    assert_eq!(trainer.scans_published, driven[0].frame_count);
    // The small fleet re-fits its calibration: versions 1, 2, … each published once.
    let versions_seen: Vec<u64> = seen.calibrations.iter().map(|c| c.version).collect();
    assert_eq!(
        versions_seen,
        (1..=trainer.calibration_version).collect::<Vec<_>>(),
        "every calibration once, in order"
    );
    assert!(trainer.calibration_version >= 2, "re-fitted: {trainer:?}");

    // Offline: the same frames rendered here, the histogram rebuilt from the updates seen.
    // An increment: every count decays, then its counts are added (proto's HistogramUpdate).
    let mut versions: BTreeMap<u64, ColourModel> = BTreeMap::new();
    let mut current: Option<ColourModel> = None;
    for u in &seen.histograms {
        let (floor, obstacles) = sparse_of(u);
        let rule = rule_of(u.rule);
        let next = if u.full {
            ColourModel {
                floor: ColourHistogram::from_sparse(&floor).expect("full"),
                obstacles: ColourHistogram::from_sparse(&obstacles).expect("full"),
                rule,
            }
        } else {
            let mut next = current.clone().expect("full before increments");
            next.decay(u.decay);
            next.floor.apply_update(&floor).expect("increment");
            next.obstacles.apply_update(&obstacles).expect("increment");
            next.rule = rule;
            next
        };
        versions.insert(next.floor.version(), next.clone());
        current = Some(next);
    }
    let s = scenario();
    let params = s.rangefinder.scanner_params();
    let mut sim = world::Simulation::new(s);
    let index = sim.robot_index("r1").expect("r1");
    let g = sim.robots[index].camera().geometry;
    let calibrations: BTreeMap<u64, _> = seen
        .calibrations
        .iter()
        .map(|c| {
            let model = range_model_of(&c.range_model);
            let scanner = PolarScanner::new(g, g.packed_stride_bytes(), &model, params).expect("scanner");
            (c.version, (model, scanner))
        })
        .collect();
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let (mut radii, mut expected) = (Vec::new(), rangefinder::RangeScan::default());
    for scan in &seen.scans {
        let histogram = &versions[&scan.histogram_version];
        let classifier = histogram.classifier().expect("classifier");
        let (model, scanner) = &calibrations[&scan.calibration_version];
        sim.render_frame(index, scan.frame_seq, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        scanner
            .scan(&frame, &classifier, model, &mut radii, &mut expected)
            .expect("offline scan");
        let ranges: Vec<f32> = expected.range_m.iter().map(|&r| r as f32).collect();
        let flags: Vec<u8> = expected.flag.iter().map(|&f| f as u8).collect();
        assert_eq!(scan.ranges_m, ranges, "frame {}", scan.frame_seq);
        assert_eq!(scan.flags, flags, "frame {}", scan.frame_seq);
        let truth = sim.true_pose(index, scan.frame_seq);
        let got = scan.ground_truth_pose.expect("truth pose");
        assert_eq!((got.x_m, got.y_m, got.yaw_rad), (truth.x_m, truth.y_m, truth.yaw_rad));
    }
    let frame_seqs: Vec<u64> = seen.scans.iter().map(|s| s.frame_seq).collect();
    assert_eq!(
        frame_seqs,
        (0..driven[1].frame_count).collect::<Vec<_>>(),
        "every frame, in order"
    );
}

#[test]
fn a_ranger_started_after_the_trainer_gets_the_latest_histogram_from_its_queryable() {
    let mut h = Harness::new("latejoin");
    let trainer = h.trainer("t1");
    let sims = Shutdown::new();
    // Drive the trainer through its whole route: it publishes its last update and stops.
    let driven = h.sim("t1", &sims).join().expect("driver");
    let trained: TrainerReport = h.wait_status("trainer-t1", Duration::from_secs(30), |t: &TrainerReport| {
        t.feed.frames_used == driven.frame_count
    });
    assert!(trained.histogram_version > 0);
    // Nothing is published any more: only the trainer's queryables can serve the newcomers.
    let ranger = h.ranger("r2", CalibrationSource::Intrinsic);
    let same_rig = h.ranger("r1", CalibrationSource::Published);
    let status: RangerReport = h.wait_status("ranger-r2", Duration::from_secs(10), |r: &RangerReport| {
        r.first_histogram_after_ms.is_some()
    });
    let r1: RangerReport = h.wait_status("ranger-r1", Duration::from_secs(10), |r: &RangerReport| {
        r.calibration_version > 0
    });
    h.shutdown.trigger();
    let (ranger, trainer) = (ranger.join().expect("ranger"), trainer.join().expect("trainer"));
    let same_rig = same_rig.join().expect("ranger r1");
    // The trainer's rig: its published calibration, from the calibration queryable.
    assert_eq!(r1.calibration_version, trainer.calibration_version);
    assert_eq!(same_rig.last_histogram_version, trainer.histogram_version);
    // No timing bound (speed lives in benchmarks): nothing is published any more, so the
    // histogram it has came from the trainer's queryable.
    assert!(status.first_histogram_after_ms.is_some());
    assert_eq!(
        ranger.last_histogram_version, trainer.histogram_version,
        "the latest version"
    );
    assert!(trainer.queries_answered >= 1);
}
