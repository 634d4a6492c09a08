//! The grid's tests.
use super::*;

fn count(grid: &OccupancyGrid, state: CellState) -> usize {
    let (w, h, _, _) = grid.extent();
    (0..h as i64)
        .flat_map(|y| (0..w as i64).map(move |x| (x, y)))
        .filter(|&(x, y)| grid.state(x, y) == state)
        .count()
}

/// No cleared zone, no robot disc: one beam changes exactly the cells it crosses.
fn exact_config() -> GridConfig {
    GridConfig {
        cleared_range_m: 0.0,
        robot_radius_m: 0.0,
        occupied_threshold: 0.5,
        free_threshold: -0.3,
        ..GridConfig::default()
    }
}

#[test]
fn a_hit_beam_frees_its_cells_and_occupies_its_end() {
    let config = exact_config();
    let mut grid = OccupancyGrid::new(config);
    // From the centre of a cell, straight along +x for 1.0 m: cells x+0 .. x+19 free, x+20 hit.
    let pose = Pose2::new(0.025, 0.025, 0.0);
    let used = grid.insert(
        &pose,
        &[Beam {
            bearing_rad: 0.0,
            range_m: 1.0,
            kind: BeamKind::Hit,
            laser: false,
        }],
    );
    assert_eq!(used, 1);
    for i in 0..20 {
        assert_eq!(
            grid.state_at(0.025 + 0.05 * f64::from(i), 0.025),
            CellState::Free,
            "cell {i}"
        );
    }
    assert_eq!(grid.state_at(1.025, 0.025), CellState::Occupied);
    assert_eq!(grid.state_at(1.075, 0.025), CellState::Unknown);
    assert_eq!(grid.state_at(0.025, 0.075), CellState::Unknown);
    assert_eq!(count(&grid, CellState::Free), 20);
    assert_eq!(count(&grid, CellState::Occupied), 1);
}

#[test]
fn an_untrusted_hit_frees_its_cells_and_leaves_its_end_and_an_earlier_wall_alone() {
    let config = exact_config();
    let mut grid = OccupancyGrid::new(config);
    let pose = Pose2::new(0.025, 0.025, 0.0);
    let beam = |range_m, kind| Beam {
        bearing_rad: 0.0,
        range_m,
        kind,
        laser: false,
    };
    grid.insert(&pose, &[beam(1.0, BeamKind::Hit)]);
    for _ in 0..5 {
        assert_eq!(grid.insert(&pose, &[beam(1.0, BeamKind::FreeTo)]), 1);
    }
    assert_eq!(grid.state_at(0.525, 0.025), CellState::Free);
    assert_eq!(grid.state_at(1.025, 0.025), CellState::Occupied, "its end unchanged");
    let mut fresh = OccupancyGrid::new(config);
    fresh.insert(&pose, &[beam(1.0, BeamKind::FreeTo)]);
    assert_eq!(
        fresh.state_at(1.025, 0.025),
        CellState::Unknown,
        "no wall where it ends"
    );
    assert_eq!(count(&fresh, CellState::Occupied), 0);
    assert_eq!(count(&fresh, CellState::Free), 20);
}

#[test]
fn max_range_beams_clear_and_mark_nothing_ignored_beams_change_nothing() {
    let config = GridConfig {
        cleared_range_m: 0.0,
        robot_radius_m: 0.0,
        free_threshold: -0.3,
        ..GridConfig::default()
    };
    let mut grid = OccupancyGrid::new(config);
    let pose = Pose2::new(0.025, 0.025, std::f64::consts::FRAC_PI_2);
    let used = grid.insert(
        &pose,
        &[
            Beam {
                bearing_rad: 0.0,
                range_m: 0.5,
                kind: BeamKind::Max,
                laser: false,
            },
            Beam {
                bearing_rad: std::f64::consts::PI,
                range_m: 0.5,
                kind: BeamKind::Ignore,
                laser: false,
            },
        ],
    );
    assert_eq!(used, 1);
    // Heading +y: 10 cells along +y free (the end cell too), nothing occupied, nothing along -y.
    assert_eq!(count(&grid, CellState::Free), 11);
    assert_eq!(count(&grid, CellState::Occupied), 0);
    assert_eq!(grid.state_at(0.025, -0.2), CellState::Unknown);
    assert_eq!(grid.state_at(0.025, 0.525), CellState::Free);
}

#[test]
fn the_robot_footprint_and_close_free_space_are_cleared() {
    let mut grid = OccupancyGrid::new(GridConfig::default());
    for _ in 0..2 {
        grid.insert(
            &Pose2::new(0.0, 0.0, 0.0),
            &[Beam {
                bearing_rad: 0.0,
                range_m: 3.0,
                kind: BeamKind::Hit,
                laser: false,
            }],
        );
    }
    assert_eq!(grid.state_at(0.0, 0.1), CellState::Cleared);
    assert_eq!(grid.state_at(0.8, 0.0), CellState::Cleared);
    assert_eq!(grid.state_at(2.02, 0.0), CellState::Free);
    assert_eq!(grid.state_at(3.0, 0.0), CellState::Occupied);
    assert_eq!(grid.insert(&Pose2::new(f64::NAN, 0.0, 0.0), &[]), 0);
}

#[test]
fn a_growing_grid_copies_its_layers_rarely_and_shows_the_same_cells_as_its_compact_clone() {
    let mut grid = OccupancyGrid::new(GridConfig::default());
    let (mut shape_growths, mut layer_growths) = (0, 0);
    let beams: Vec<Beam> = (0..36)
        .map(|i| Beam {
            bearing_rad: f64::from(i) * 10f64.to_radians(),
            range_m: 2.0 + f64::from(i % 5),
            kind: if i % 3 == 0 { BeamKind::Max } else { BeamKind::Hit },
            laser: false,
        })
        .collect();
    for k in 0..400 {
        let (x, y) = (
            0.1 * f64::from(k),
            3.0 * (0.05 * f64::from(k)).sin() - 0.02 * f64::from(k),
        );
        let (extent, layers) = (grid.extent(), (grid.log_odds.width, grid.log_odds.height));
        grid.insert(&Pose2::new(x, y, 0.01 * f64::from(k)), &beams);
        shape_growths += usize::from(grid.extent() != extent);
        layer_growths += usize::from((grid.log_odds.width, grid.log_odds.height) != layers);
    }
    assert!(
        shape_growths >= 8,
        "the path should outgrow the 4 m margin often: {shape_growths}"
    );
    assert!(
        layer_growths * 2 <= shape_growths,
        "layers copied {layer_growths} times for {shape_growths} growths"
    );
    // Nothing is written outside the shape: the layers there hold the fill values.
    let (w, h, _, _) = grid.extent();
    let (ox, oy) = grid.offset;
    for (i, (&l, &c)) in grid.log_odds.cells.iter().zip(&grid.cleared.cells).enumerate() {
        let (cx, cy) = (
            (i % grid.log_odds.width) as i64 - ox,
            (i / grid.log_odds.width) as i64 - oy,
        );
        if !(0..w as i64).contains(&cx) || !(0..h as i64).contains(&cy) {
            assert!(l == 0.0 && !c, "cell ({cx}, {cy}) outside the shape was written");
        }
    }
    let copy = grid.clone();
    assert_eq!(copy.extent(), grid.extent());
    assert_eq!(
        (copy.log_odds.width, copy.log_odds.height),
        (w, h),
        "the clone holds the shape only"
    );
    for cy in -3..h as i64 + 3 {
        for cx in -3..w as i64 + 3 {
            assert_eq!(copy.state(cx, cy), grid.state(cx, cy), "cell ({cx}, {cy})");
        }
    }
    assert!(count(&grid, CellState::Occupied) > 100 && count(&grid, CellState::Cleared) > 100);
    // The clone goes on growing like the original.
    let mut copy = copy;
    let far = Pose2::new(60.0, -20.0, 0.0);
    grid.insert(&far, &beams);
    copy.insert(&far, &beams);
    assert_eq!(copy.extent(), grid.extent());
    assert_eq!(copy.state_at(61.5, -20.0), grid.state_at(61.5, -20.0));
    assert_eq!(count(&copy, CellState::Occupied), count(&grid, CellState::Occupied));
    // A copy into an existing grid's layers (the map files' reused copy) equals the clone,
    // whether that grid was larger or smaller.
    let mut small = OccupancyGrid::new(GridConfig::default());
    small.insert(&Pose2::new(1.0, 1.0, 0.0), &beams);
    for mut target in [small, copy] {
        target.clone_from(&grid);
        let clone = grid.clone();
        assert_eq!(target.extent(), clone.extent());
        assert_eq!(target.offset, clone.offset);
        assert!(target.log_odds == clone.log_odds && target.cleared == clone.cleared);
    }
}

/// A beam straight ahead of a pose at the centre of cell (0, 0), through cell centres.
fn ahead(range_m: f64, kind: BeamKind, laser: bool) -> Beam {
    Beam {
        bearing_rad: 0.0,
        range_m,
        kind,
        laser,
    }
}

/// A grid whose floor out to 3 m ahead of (0.025, 0.025) was seen free twenty times (log-odds
/// at the clamp), by a laser or not.
fn floor_seen_free(config: GridConfig, laser: bool) -> OccupancyGrid {
    let mut grid = OccupancyGrid::new(config);
    for _ in 0..20 {
        grid.insert(&Pose2::new(0.025, 0.025, 0.0), &[ahead(3.0, BeamKind::Max, laser)]);
    }
    grid
}

#[test]
fn tentative_hits_leave_a_passing_trail_free_and_draw_what_stays_after_a_few_scans() {
    // Cell centres on the beam, as the test above.
    let pose = Pose2::new(0.025, 0.025, 0.0);
    let beam = |range_m, kind| ahead(range_m, kind, false);
    // The floor ahead seen free twenty times (log-odds at the clamp).
    let mut grid = floor_seen_free(GridConfig::default(), false);
    assert_eq!(grid.state_at(1.025, 0.025), CellState::Free);
    // Something at 1 m, once: still free.
    grid.insert(&pose, &[beam(1.0, BeamKind::TentativeHit)]);
    assert_eq!(grid.state_at(1.025, 0.025), CellState::Free);
    // It stays: a few more tentative hits, then (its cell positive) full hits draw it.
    let mut scans = 1;
    while grid.state_at(1.025, 0.025) != CellState::Occupied {
        let (cx, cy) = grid.log_odds().cell_of(1.025, 0.025);
        let l = grid.log_odds().get(cx, cy);
        let kind = if l > 0.0 { BeamKind::Hit } else { BeamKind::TentativeHit };
        grid.insert(&pose, &[beam(1.0, kind)]);
        scans += 1;
        assert!(scans <= 8, "drawn within eight scans");
    }
    assert!(scans >= 4, "not after one or two: {scans}");
}

/// Beams over ±0.2 rad ending at `range_m`, from a laser or a camera, 5 cm apart 1 m away
/// (one beam a cell where they end).
fn fan(range_m: f64, kind: BeamKind, laser: bool) -> Vec<Beam> {
    (-4..=4)
        .map(|i| Beam {
            bearing_rad: f64::from(i) * 0.05,
            range_m,
            kind,
            laser,
        })
        .collect()
}

#[test]
fn a_sensor_that_sees_through_what_it_hit_solidly_drops_it_within_two_scans() {
    let pose = Pose2::new(0.0, 0.0, 0.0);
    for (config, laser) in [
        (GridConfig::default().forgetting_by_sight(), true),
        (GridConfig::default().forgetting_by_sight(), false),
        (GridConfig::default().forgetting_by_laser(), false),
    ] {
        let mut grid = OccupancyGrid::new(config);
        // A pallet 2 m ahead, seen for ten scans (its cells clamp at +4).
        for _ in 0..10 {
            grid.insert(&pose, &fan(2.02, BeamKind::Hit, laser));
        }
        assert_eq!(grid.state_at(2.02, 0.0), CellState::Occupied);
        // It is taken away: the beams reach the wall at 4 m.
        for _ in 0..2 {
            grid.insert(&pose, &fan(4.02, BeamKind::Hit, laser));
        }
        let state = grid.state_at(2.02, 0.0);
        let (dropped, other) = if laser {
            (grid.laser_changes, grid.camera_changes)
        } else {
            (grid.camera_changes, grid.laser_changes)
        };
        assert_eq!(other, 0, "the other sensor dropped nothing");
        if config.forgets_by(laser) {
            assert_ne!(state, CellState::Occupied, "the sensor proved it left (laser: {laser})");
            assert!(dropped > 0);
        } else {
            // Without the cameras' memory, their two passes are ordinary evidence: eight more
            // are needed.
            assert_eq!(state, CellState::Occupied);
            assert_eq!(dropped, 0);
        }
        assert_eq!(grid.state_at(4.02, 0.0), CellState::Occupied, "the wall behind stays");
    }
    // A robot's own map does not forget by laser: its two passes are ordinary evidence.
    let mut own = OccupancyGrid::new(GridConfig::default());
    for _ in 0..10 {
        own.insert(&pose, &fan(2.02, BeamKind::Hit, true));
    }
    for _ in 0..2 {
        own.insert(&pose, &fan(4.02, BeamKind::Hit, true));
    }
    assert_eq!(own.state_at(2.02, 0.0), CellState::Occupied);
    assert_eq!(own.laser_changes, 0);
}

#[test]
fn what_only_one_sensor_saw_and_the_other_sees_through_is_kept() {
    let pose = Pose2::new(0.0, 0.0, 0.0);
    // Glass: cameras hit it, the laser passes; as many laser passes as camera hits. Then a
    // floor-coloured crate: the laser hits it, the cameras see the floor beyond.
    for glass in [true, false] {
        let mut grid = OccupancyGrid::new(GridConfig::default().forgetting_by_sight());
        for _ in 0..10 {
            grid.insert(&pose, &fan(2.02, BeamKind::Hit, !glass));
            grid.insert(&pose, &fan(4.02, BeamKind::Hit, glass));
        }
        assert_eq!((grid.laser_changes, grid.camera_changes), (0, 0), "glass: {glass}");
        assert_eq!(grid.state_at(2.02, 0.0), CellState::Occupied, "glass: {glass}");
    }
}

#[test]
fn a_camera_whose_colours_miss_a_wall_now_and_then_does_not_drop_it() {
    // A camera that sees through a wall 2 m ahead once in four frames (a false negative), the
    // floor beyond to 3.8 m: porous for the cameras, so kept.
    let pose = Pose2::new(0.0, 0.0, 0.0);
    let mut grid = OccupancyGrid::new(GridConfig::default().forgetting_by_sight());
    for k in 0..40 {
        let range_m = if k % 4 == 3 { 3.8 } else { 2.02 };
        grid.insert(&pose, &fan(range_m, BeamKind::Hit, false));
    }
    assert_eq!(grid.camera_changes, 0);
    assert_eq!(grid.state_at(2.02, 0.0), CellState::Occupied);
}

#[test]
fn the_lasers_memory_comes_back_from_the_parts() {
    let pose = Pose2::new(0.0, 0.0, 0.0);
    let mut grid = OccupancyGrid::new(GridConfig::default().forgetting_by_laser());
    for _ in 0..5 {
        grid.insert(&pose, &fan(2.02, BeamKind::Hit, true));
    }
    let mut back = OccupancyGrid::from_parts(grid.to_parts()).expect("parts");
    // One pass before the snapshot, one after: the memory carried over proves the change.
    grid.insert(&pose, &fan(4.02, BeamKind::Hit, true));
    back.insert(&pose, &fan(4.02, BeamKind::Hit, true));
    let mut back2 = OccupancyGrid::from_parts(back.to_parts()).expect("parts");
    back2.insert(&pose, &fan(4.02, BeamKind::Hit, true));
    assert!(back2.laser_changes > 0);
    assert_ne!(back2.state_at(2.02, 0.0), CellState::Occupied);
    // A robot's own map keeps no memory, in memory or in its parts.
    let mut own = OccupancyGrid::new(GridConfig::default());
    own.insert(&pose, &fan(2.02, BeamKind::Hit, true));
    assert!(own.memory.cells.is_empty() && own.to_parts().laser.is_empty() && own.to_parts().camera.is_empty());
}

/// Occupied cells of `grid` at (x0 + 5 cm · k, y), k < n.
fn occupied_along_x(grid: &OccupancyGrid, x0: f64, y: f64, n: u32) -> usize {
    (0..n)
        .filter(|k| grid.state_at(x0 + 0.05 * f64::from(*k), y) == CellState::Occupied)
        .count()
}

#[test]
fn a_laser_grazing_a_wall_it_hit_solidly_does_not_drop_it() {
    // A wall along y = 1 m, hit head on from below by a laser, twenty scans 10 cm apart (its
    // cells clamp at +4), then grazed by six scans of one beam each (it passes through its
    // cells by a few millimetres of error): with the laser's memory, as without it.
    let wall_cells = |grid: &OccupancyGrid| occupied_along_x(grid, 0.5, 1.02, 40);
    let wall_then_grazed = |grazing_laser: bool| {
        let mut grid = OccupancyGrid::new(GridConfig::default().forgetting_by_laser());
        for k in 0..20 {
            let pose = Pose2::new(0.5 + 0.1 * f64::from(k), 0.0, std::f64::consts::FRAC_PI_2);
            let beams: Vec<Beam> = (-6..=6)
                .map(|i| {
                    let b = f64::from(i) * 0.1;
                    Beam {
                        bearing_rad: b,
                        range_m: 1.02 / b.cos(),
                        kind: BeamKind::Hit,
                        laser: true,
                    }
                })
                .collect();
            grid.insert(&pose, &beams);
        }
        let before = wall_cells(&grid);
        for k in 0..6 {
            let pose = Pose2::new(-1.0, 1.0 + 0.002 * f64::from(k), 0.0);
            let beam = Beam {
                bearing_rad: 0.004 * f64::from(k),
                range_m: 4.0,
                kind: BeamKind::Max,
                laser: grazing_laser,
            };
            grid.insert(&pose, &[beam]);
        }
        let after = wall_cells(&grid);
        (before, after, grid.laser_changes)
    };
    let (before, with_memory, changes) = wall_then_grazed(true);
    let (_, without, _) = wall_then_grazed(false);
    assert!(before > 30, "{before} wall cells");
    assert!(
        without > 30,
        "six grazing passes leave a wall hit twenty times: {without}"
    );
    println!(
        "wall cells occupied: {before} before, {with_memory} after grazing ({changes} dropped), {without} without the memory"
    );
    assert_eq!(
        with_memory, without,
        "grazing passes prove nothing ({changes} cells dropped)"
    );
}

#[test]
fn a_laser_seeing_through_an_old_face_at_twenty_degrees_drops_it() {
    // A pallet's face along y = 2.02 m, x 0–1.2 m, hit head on by a laser from below; after it
    // was moved, a laser 6 m away sees through the face at 20° to a wall 10 m on, twice (the
    // rearranged plant's old south face, seen from the trainer's east and west legs).
    let face = |grid: &OccupancyGrid| occupied_along_x(grid, 0.025, 2.025, 24);
    let seen_through = |config: GridConfig| {
        let mut grid = OccupancyGrid::new(config);
        for k in 0..24 {
            let pose = Pose2::new(0.05 * f64::from(k), 0.0, std::f64::consts::FRAC_PI_2);
            grid.insert(&pose, &fan(2.02, BeamKind::Hit, true));
        }
        let before = face(&grid);
        let angle = 20f64.to_radians();
        for pass in 0..2 {
            // Aimed through every third cell of the face from 6 m before it (a beam at 20°
            // crosses about three cells of a row).
            for k in (0..24).step_by(3) {
                let (x, y) = (
                    0.025 + 0.05 * f64::from(k) - 6.0 * angle.cos(),
                    2.025 - 6.0 * angle.sin(),
                );
                let pose = Pose2::new(x, y + 0.001 * f64::from(pass), angle);
                let beam = Beam {
                    bearing_rad: 0.0,
                    range_m: 16.0,
                    kind: BeamKind::Hit,
                    laser: true,
                };
                grid.insert(&pose, &[beam]);
            }
        }
        (before, face(&grid), grid.laser_changes)
    };
    let (before, after, changes) = seen_through(GridConfig::default().forgetting_by_laser());
    let (_, after_plain, _) = seen_through(GridConfig::default());
    println!(
        "face cells {before} before, {after} after with the lasers' memory ({changes} dropped), {after_plain} without"
    );
    assert!(before >= 20, "{before} face cells");
    assert!(after * 4 <= before, "{after} of {before} face cells left");
    assert!(
        after_plain * 2 >= before,
        "without the memory two passes are not enough: {after_plain}"
    );
}

#[test]
fn what_a_laser_hits_twice_in_a_row_on_free_floor_is_drawn_and_a_passer_by_is_not() {
    let pose = Pose2::new(0.025, 0.025, 0.0);
    let beam = |range_m, kind| ahead(range_m, kind, true);
    let seen_free = || floor_seen_free(GridConfig::default().forgetting_by_laser(), true);
    // A pallet put down at 1 m: the second tentative hit counts in full, the third draws it.
    let mut pallet = seen_free();
    for _ in 0..3 {
        pallet.insert(&pose, &[beam(1.0, BeamKind::TentativeHit)]);
    }
    assert_eq!(pallet.state_at(1.025, 0.025), CellState::Occupied);
    // A person crossing: hit once, seen through by the next scan, hit once more on the way
    // back: never drawn.
    let mut person = seen_free();
    for _ in 0..3 {
        person.insert(&pose, &[beam(1.0, BeamKind::TentativeHit)]);
        person.insert(&pose, &[beam(3.0, BeamKind::Max)]);
    }
    assert_ne!(person.state_at(1.025, 0.025), CellState::Occupied);
    // A robot's own map (no lasers' memory): three tentative hits are not enough.
    let mut own = floor_seen_free(GridConfig::default(), true);
    for _ in 0..3 {
        own.insert(&pose, &[beam(1.0, BeamKind::TentativeHit)]);
    }
    assert_ne!(own.state_at(1.025, 0.025), CellState::Occupied);
}
