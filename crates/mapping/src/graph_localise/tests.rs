use super::*;

/// A 14 × 10 m hall with a 6 × 2 m block in the middle and boxes along the walls.
fn hall() -> Vec<[(f64, f64); 2]> {
    let rect = |x0: f64, y0: f64, x1: f64, y1: f64| {
        [
            [(x0, y0), (x1, y0)],
            [(x1, y0), (x1, y1)],
            [(x1, y1), (x0, y1)],
            [(x0, y1), (x0, y0)],
        ]
    };
    let mut walls = Vec::new();
    walls.extend(rect(0.0, 0.0, 14.0, 10.0));
    walls.extend(rect(4.0, 4.0, 10.0, 6.0));
    for (x, y) in [
        (2.0, 0.6),
        (7.0, 0.4),
        (12.5, 1.2),
        (13.2, 5.0),
        (11.0, 9.3),
        (6.0, 9.5),
        (1.5, 8.8),
        (0.5, 5.5),
    ] {
        walls.extend(rect(x - 0.3, y - 0.3, x + 0.3, y + 0.3));
    }
    walls
}

/// 180 beams to 3.5 m, hits only, in the robot's frame (σ 5 cm: weight 400).
fn scan(walls: &[[(f64, f64); 2]], pose: &Pose2) -> Vec<WeightedPoint> {
    let mut points = Vec::new();
    for i in 0..180 {
        let bearing = f64::from(i) * 2f64.to_radians();
        let (dy, dx) = (pose.yaw_rad + bearing).sin_cos();
        let mut nearest = 3.5f64;
        for [(ax, ay), (bx, by)] in walls {
            let (ex, ey) = (bx - ax, by - ay);
            let det = dx * (-ey) - dy * (-ex);
            if det.abs() < 1e-12 {
                continue;
            }
            let (rx, ry) = (ax - pose.x_m, ay - pose.y_m);
            let t = (rx * (-ey) - ry * (-ex)) / det;
            let u = (dx * ry - dy * rx) / det;
            if t > 0.0 && (0.0..=1.0).contains(&u) {
                nearest = nearest.min(t);
            }
        }
        if nearest < 3.5 {
            let (x_m, y_m) = (nearest * bearing.cos(), nearest * bearing.sin());
            points.push(WeightedPoint {
                x_m,
                y_m,
                weight: 400.0,
            });
        }
    }
    points
}

/// Two laps around the block at 0.1 m per step (true poses), and the odometry that drifts
/// 0.4° per metre to the left and overestimates distance by 1 %.
fn laps() -> (Vec<Pose2>, Vec<Pose2>) {
    laps_of(2)
}

/// `laps` laps of [`laps`].
fn laps_of(laps: usize) -> (Vec<Pose2>, Vec<Pose2>) {
    let corners: [(f64, f64); 4] = [(2.0, 2.0), (12.0, 2.0), (12.0, 8.0), (2.0, 8.0)];
    let mut truth = Vec::new();
    for _lap in 0..laps {
        for i in 0..4 {
            let (a, b) = (corners[i], corners[(i + 1) % 4]);
            let yaw = (b.1 - a.1).atan2(b.0 - a.0);
            let n = ((b.0 - a.0).hypot(b.1 - a.1) / 0.1).round() as usize;
            for k in 0..n {
                let t = k as f64 / n as f64;
                truth.push(Pose2::new(a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t, yaw));
            }
        }
    }
    let mut odometry = vec![truth[0]];
    for w in truth.windows(2) {
        let step = w[0].between(&w[1]);
        let d = step.x_m.hypot(step.y_m);
        let noisy = Pose2::new(step.x_m * 1.01, step.y_m, step.yaw_rad + 0.4f64.to_radians() * d);
        let last = *odometry.last().expect("non-empty");
        odometry.push(last.compose(&noisy));
    }
    (truth, odometry)
}

fn rms_m(a: &[Pose2], b: &[Pose2]) -> f64 {
    crate::trajectory_metrics(a, b).ate_rmse_m
}

#[test]
fn revisits_close_loops_and_the_corrected_trajectory_beats_the_front_end_alone() {
    let walls = hall();
    let (truth, odometry) = laps();
    let config = MatcherConfig::fusing(crate::RangeSensor::Laser);
    let noise = OdometryNoise::default();
    let mut front = ScanLocaliser::fusing(config, noise, Some(truth[0]));
    let mut graph = GraphLocaliser::new(config, noise, GraphConfig::default(), Some(truth[0]), None);
    let mut front_poses = Vec::new();
    for (t, o) in truth.iter().zip(&odometry) {
        let points = scan(&walls, t);
        front_poses.push(front.localise(*o, &points));
        graph.localise_and_close(*o, &points, None);
    }
    let (odo, alone, with_graph) = (
        rms_m(&odometry, &truth),
        rms_m(&front_poses, &truth),
        rms_m(&graph.poses(), &truth),
    );
    eprintln!(
        "odometry {odo:.3} m, front end {alone:.3} m, graph {with_graph:.3} m, {:?}",
        graph.closures
    );
    assert!(graph.closures.accepted >= 1, "{:?}", graph.closures);
    // The front end estimates the odometry's heading bias since issue 32 (0.507 m → 0.208 m
    // here; the graph 0.110 → 0.109 m): the graph still halves what is left, and holds its
    // own figure.
    assert!(
        with_graph < 0.6 * alone && with_graph < 0.12,
        "odometry {odo:.3} m, front end {alone:.3} m, graph {with_graph:.3} m"
    );
}

#[test]
fn a_long_run_freezes_its_old_submaps_keeps_a_bounded_window_and_still_closes_against_them() {
    let walls = hall();
    let (truth, odometry) = laps_of(6);
    let config = MatcherConfig::fusing(crate::RangeSensor::Laser);
    let noise = OdometryNoise::default();
    // 20 live submaps: 200 scans, under two thirds of a 320-scan lap.
    let graph_config = GraphConfig {
        live_submaps: 20,
        ..GraphConfig::default()
    };
    let mut front = ScanLocaliser::fusing(config, noise, Some(truth[0]));
    let mut graph = GraphLocaliser::new(config, noise, graph_config, Some(truth[0]), None);
    let (mut front_poses, mut poses) = (Vec::new(), Vec::new());
    let mut most_live_scans = 0;
    for (t, o) in truth.iter().zip(&odometry) {
        let points = scan(&walls, t);
        front_poses.push(front.localise(*o, &points));
        let (pose, moved) = graph.localise_and_close(*o, &points, None);
        poses.push(pose);
        if moved {
            graph.write_live_poses(&mut poses);
        }
        most_live_scans = most_live_scans.max(graph.scans.len());
        assert_eq!(graph.frozen_scans() + graph.scans.len(), poses.len());
    }
    let (alone, with_graph) = (rms_m(&front_poses, &truth), rms_m(&poses, &truth));
    // The laps after the first come back to frozen submaps only: closing there needs the
    // frozen map.
    eprintln!(
        "front end {alone:.3} m, frozen graph {with_graph:.3} m, {:?}",
        graph.closures
    );
    let window = (graph_config.live_submaps + FREEZE_BATCH_SUBMAPS) * graph_config.submap_scans;
    assert!(
        most_live_scans <= window,
        "{most_live_scans} scans live at most, the window is {window}"
    );
    assert!(
        graph.frozen_scans() >= truth.len() - window,
        "{} frozen",
        graph.frozen_scans()
    );
    assert!(
        graph.graph.free_nodes() <= graph_config.live_submaps + FREEZE_BATCH_SUBMAPS + 1,
        "{} nodes free",
        graph.graph.free_nodes()
    );
    assert!(graph.closures.accepted >= 4, "{:?}", graph.closures);
    // With the front end's heading-bias state (issue 32) the front end alone is 0.216 m (1.501
    // before) and the graph 0.131 m (0.152 before).
    assert!(
        with_graph < 0.7 * alone && with_graph < 0.16,
        "front end {alone:.3} m, graph with frozen submaps {with_graph:.3} m"
    );
}

#[test]
fn a_closure_result_applied_scans_later_corrects_as_much_as_one_applied_at_once() {
    // As in the aggregator: the search runs while the robot drives on; its result is applied
    // seven scans after its snapshot, and the scans localised meanwhile follow the correction.
    let walls = hall();
    let (truth, odometry) = laps();
    let config = MatcherConfig::fusing(crate::RangeSensor::Laser);
    let noise = OdometryNoise::default();
    let mut at_once = GraphLocaliser::new(config, noise, GraphConfig::default(), Some(truth[0]), None);
    let mut later = GraphLocaliser::new(config, noise, GraphConfig::default(), Some(truth[0]), None);
    let mut running: Option<(usize, ClosureJob)> = None;
    for (k, (t, o)) in truth.iter().zip(&odometry).enumerate() {
        let points = scan(&walls, t);
        at_once.localise_and_close(*o, &points, None);
        later.localise(*o, &points);
        if running.as_ref().is_some_and(|(started, _)| k >= started + 7) {
            let (_, job) = running.take().expect("a job runs");
            later.apply(job.run());
        }
        if running.is_none() {
            running = later.closure_job(|| None).map(|job| (k, job));
        }
    }
    if let Some((_, job)) = running {
        later.apply(job.run());
    }
    let (a, l) = (rms_m(&at_once.poses(), &truth), rms_m(&later.poses(), &truth));
    assert!(later.closures.accepted >= 1, "{:?}", later.closures);
    assert!(
        l < 0.15 && l < 2.0 * a.max(0.02),
        "applied later {l:.3} m, at once {a:.3} m"
    );
    // No scan jumps against its neighbours: consecutive poses stay within a step of each other.
    let poses = later.poses();
    for w in poses.windows(2) {
        let step = w[0].between(&w[1]);
        assert!(step.x_m.hypot(step.y_m) < 0.3, "a jump of {step:?}");
    }
}

#[test]
fn a_closed_submaps_matcher_is_built_by_the_first_search_that_needs_it_not_by_the_merge() {
    let walls = hall();
    let (truth, odometry) = laps();
    let config = MatcherConfig::fusing(crate::RangeSensor::Laser);
    let mut graph = GraphLocaliser::new(
        config,
        OdometryNoise::default(),
        GraphConfig::default(),
        Some(truth[0]),
        None,
    );
    for (t, o) in truth.iter().zip(&odometry) {
        graph.localise(*o, &scan(&walls, t));
    }
    let closed: Vec<_> = graph.submaps.iter().filter_map(|s| s.closed.clone()).collect();
    assert!(closed.len() > 10, "two laps close many submaps: {}", closed.len());
    assert!(
        closed.iter().all(|m| !m.is_built()),
        "localising built a submap matcher"
    );
    // A job searches the oldest few closed submaps: the first lap's have no older neighbours.
    let (job, wanted) = loop {
        let job = graph.closure_job(|| None).expect("closed submaps to search");
        let wanted: Vec<usize> = (job.closing.iter())
            .flat_map(|c| c.candidates.iter().map(|(node, _)| *node))
            .collect();
        if !wanted.is_empty() {
            break (job, wanted);
        }
        graph.apply(job.run());
        assert!(
            closed.iter().all(|m| !m.is_built()),
            "a search with no candidates built a matcher"
        );
    };
    graph.apply(job.run());
    let closed_by_node: Vec<(usize, &std::sync::Arc<super::LazyMatcher>)> =
        (graph.submaps.iter()).zip(&closed).map(|(s, m)| (s.node, m)).collect();
    let mut distinct = wanted.clone();
    distinct.sort_unstable();
    distinct.dedup();
    let kept = graph.config.built_submap_matchers;
    let built: Vec<usize> = (closed_by_node.iter())
        .filter(|(_, m)| m.is_built())
        .map(|(n, _)| *n)
        .collect();
    assert!(
        built.iter().all(|n| wanted.contains(n)),
        "built only if a search needed it"
    );
    assert_eq!(
        built.len(),
        distinct.len().min(kept),
        "the latest used are kept, at most {kept}"
    );
    for (_, matcher) in &closed_by_node {
        // Built or dropped, it is the eager matcher when asked for.
        let mut eager = ScanMatcher::new(graph.closure_config());
        eager.add(&Pose2::new(0.0, 0.0, 0.0), matcher.points());
        if wanted.is_empty() || matcher.is_built() {
            assert!(*matcher.get() == eager, "the lazy matcher differs from the eager one");
        }
    }
    // A dropped matcher is built again, the same.
    if let Some((_, dropped)) = closed_by_node.iter().find(|(n, m)| wanted.contains(n) && !m.is_built()) {
        let mut eager = ScanMatcher::new(graph.closure_config());
        eager.add(&Pose2::new(0.0, 0.0, 0.0), dropped.points());
        assert!(*dropped.get() == eager, "rebuilt differs");
    }
}

#[test]
fn a_submap_covers_the_same_time_at_any_scan_rate() {
    let default = GraphConfig::default();
    assert_eq!(GraphConfig::at_scan_rate(REFERENCE_SCAN_RATE_HZ), default);
    assert_eq!(GraphConfig::at_scan_rate(10.0).submap_scans, 5 * default.submap_scans);
    assert_eq!(GraphConfig::at_scan_rate(1.0).submap_scans, default.submap_scans / 2);
    assert_eq!(GraphConfig::at_scan_rate(0.01).submap_scans, 1, "at least one scan");
    for bad in [f64::NAN, 0.0, -3.0, f64::INFINITY] {
        assert_eq!(GraphConfig::at_scan_rate(bad), default, "{bad}");
    }
    let fast = GraphConfig::at_scan_rate(10.0);
    assert_eq!(
        (fast.live_submaps, fast.closure_min_gap),
        (default.live_submaps, default.closure_min_gap)
    );
}
