use super::*;

/// Points on the walls of an L-shaped room seen from `pose`, every 2 cm.
pub(crate) fn room_scan(pose: &Pose2) -> Vec<WeightedPoint> {
    let walls: [((f64, f64), (f64, f64)); 6] = [
        ((-2.0, -1.5), (3.0, -1.5)),
        ((3.0, -1.5), (3.0, 2.0)),
        ((3.0, 2.0), (0.5, 2.0)),
        ((0.5, 2.0), (0.5, 1.0)),
        ((0.5, 1.0), (-2.0, 1.0)),
        ((-2.0, 1.0), (-2.0, -1.5)),
    ];
    let inv = pose.inverse();
    let mut out = Vec::new();
    for ((x0, y0), (x1, y1)) in walls {
        let n = ((x1 - x0).hypot(y1 - y0) / 0.02) as usize;
        for i in 0..n {
            let t = i as f64 / n as f64;
            let (x, y) = inv.apply(x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
            out.push(WeightedPoint {
                x_m: x,
                y_m: y,
                weight: 1.0,
            });
        }
    }
    out
}

#[test]
fn recovers_a_known_offset_and_refuses_a_hopeless_seed() {
    let mut matcher = ScanMatcher::new(MatcherConfig::default());
    let first = Pose2::new(0.0, 0.0, 0.0);
    matcher.add(&first, &room_scan(&first));
    let truth = Pose2::new(0.3, -0.2, 10f64.to_radians());
    let scan = room_scan(&truth);
    match matcher.match_scan(&first, &scan) {
        MatchOutcome::Matched {
            pose,
            inlier_fraction,
            information,
        } => {
            // Corners pin every direction.
            assert!(
                information[0][0] > 10.0 && information[1][1] > 10.0 && information[2][2] > 10.0,
                "{information:?}"
            );
            assert!(
                (pose.x_m - truth.x_m).abs() < 0.02 && (pose.y_m - truth.y_m).abs() < 0.02,
                "{pose:?}"
            );
            assert!((pose.yaw_rad - truth.yaw_rad).abs() < 0.5f64.to_radians(), "{pose:?}");
            assert!(inlier_fraction > 0.9);
        }
        other => panic!("expected a match, got {other:?}"),
    }
    let hopeless = Pose2::new(2.0, 1.5, 1.2);
    assert!(matches!(
        matcher.match_scan(&hopeless, &scan),
        MatchOutcome::Poor { .. }
    ));
    assert!(matches!(
        matcher.match_scan(&first, &scan[..5]),
        MatchOutcome::TooFewPoints(5)
    ));
    assert!(matches!(
        ScanMatcher::new(MatcherConfig::default()).match_scan(&first, &scan),
        MatchOutcome::NoMap
    ));
}

/// A wall at `y_m` from x = -3 m, `n` points `step_m` apart, each of `weight`.
pub(crate) fn wall(y_m: f64, n: u32, step_m: f64, weight: f64) -> impl Iterator<Item = WeightedPoint> {
    (0..n).map(move |i| WeightedPoint {
        x_m: -3.0 + step_m * f64::from(i),
        y_m,
        weight,
    })
}

#[test]
fn a_corridor_match_carries_information_across_the_walls_and_almost_none_along_them() {
    let corridor: Vec<WeightedPoint> = wall(0.8, 120, 0.05, 400.0)
        .chain(wall(-0.8, 120, 0.05, 400.0))
        .collect();
    let mut matcher = ScanMatcher::new(MatcherConfig::fusing(RangeSensor::Omnicam));
    let pose = Pose2::new(0.0, 0.0, 0.0);
    matcher.add(&pose, &corridor);
    let MatchOutcome::Matched { information, .. } = matcher.match_scan(&pose, &corridor) else {
        panic!("expected a match");
    };
    assert!(information[1][1] > 1e5, "across: {information:?}");
    assert!(information[0][0] < 1e-3 * information[1][1], "along: {information:?}");
    assert!(information[2][2] > 1e4, "heading: {information:?}");
}

#[test]
fn gaussian_steps_follow_the_direct_exponentials() {
    let mut out = [0.0; 13];
    for d0 in [-0.325, -0.3, -0.27, 0.0, 0.013] {
        gaussian_steps(d0, 0.05, 0.02, &mut out);
        for (k, &v) in out.iter().enumerate() {
            let d = d0 + k as f64 * 0.05;
            let direct = (-(d * d) / 0.02).exp();
            assert!(
                (v - direct).abs() <= 1e-12 * direct.max(1e-300) + 1e-300,
                "d0 {d0} k {k}: {v} vs {direct}"
            );
        }
    }
}

#[test]
fn the_row_of_shifted_sums_is_each_shift_summed_alone() {
    let mut matcher = ScanMatcher::new(MatcherConfig::default());
    let pose = Pose2::new(1.0, 2.0, 0.3);
    matcher.add(&pose, &room_scan(&pose));
    let l = &matcher.likelihood;
    let floored: Vec<(i64, i64, f64)> = room_scan(&Pose2::new(1.1, 1.9, 0.25))
        .iter()
        .map(|p| {
            let (x, y) = pose.apply(p.x_m, p.y_m);
            let (cx, cy) = l.cell_of(x, y);
            (cx, cy, p.weight)
        })
        .collect();
    let (n, step) = (4, 2);
    let mut indexed = Indexed::default();
    assert!(
        linear_cells(l, &floored, n * step, &mut indexed).is_some(),
        "the room is inside its field"
    );
    let mut sums = vec![0.0; (2 * n + 1) as usize];
    for iy in -n..=n {
        row_sums(l, &indexed, iy * step * l.width as i64 - n * step, step, &mut sums);
        for ix in -n..=n {
            let alone: f64 = floored
                .iter()
                .map(|&(x, y, w)| w * f64::from(l.get(x + ix * step, y + iy * step)))
                .sum();
            assert_eq!(sums[(ix + n) as usize], alone, "shift ({ix}, {iy})");
        }
    }
    // A shift that leaves the field: no linear indices (the caller checks bounds instead).
    assert!(linear_cells(l, &floored, 100_000, &mut indexed).is_none());
}
