//! A moving world's map against its truth (issue 33): the merged map against what stands at
//! the end of the run (the static world and the changed objects where they stand then), and
//! its ghost cells (`mapping::ghosts`): occupied cells where something once stood (an actor's
//! or a robot's path, a moved object's old place) but nothing has for the last `recent_s`
//! seconds, and that nothing standing at the end explains.

use crate::map_building::truth_grid_of;
use crate::sightings::sightings;
use mapping::ghosts::{
    ChangeOutcome, GhostTruth, MovingWorldMetrics, NamedChange, PlaceSeen, boundary_points, boundary_share_occupied,
    ghost_cells, share_occupied,
};
use mapping::{ReadMap, map_metrics};
use pose::Pose2;
use world::Simulation;
use world::movers::TruthOutline;

/// Seconds between the samples of the movers' paths (a person at 1.5 m/s moves 0.15 m).
const SAMPLE_S: f64 = 0.1;

/// Seconds without anything standing in a cell after which an occupied cell there is a ghost.
pub const GHOST_AFTER_S: f64 = 10.0;

/// The outlines of every actor and robot body at every sample of `[from_s, to_s]`, and of every
/// changed object before each change in it.
fn passed_outlines(sim: &Simulation, from_s: f64, to_s: f64) -> Vec<TruthOutline> {
    let world = &sim.world;
    let mut outlines = Vec::new();
    let steps = ((to_s - from_s) / SAMPLE_S).ceil().max(0.0) as usize;
    for k in 0..=steps {
        let t = (from_s + k as f64 * SAMPLE_S).min(to_s);
        outlines.extend(world.passing_outlines_at(t, |i| sim.robots[i].trajectory.pose_at(t)));
    }
    let changes = sim.scenario.world.changes.iter().map(|c| c.at_s);
    for t in std::iter::once(from_s).chain(changes.filter(|t| (from_s..=to_s).contains(t))) {
        // Just before each change: where the objects stood until then.
        outlines.extend(world.outlines_standing_at((t - 1e-6).max(0.0)));
    }
    outlines
}

/// How far a named change's box may lie from a place's outline and still name it, metres.
pub const NAMED_MARGIN_M: f64 = 0.15;

/// A named change that began this long before the change it names still names it, seconds
/// (the frame a robot merged last and the frame the map changed in are a scan apart).
pub const NAMED_EARLY_S: f64 = 1.0;

/// Seconds after `after_s` when the first of `named` that went `occupied` (or free) lies over
/// `outline` (x, y metres), if any did (0 for one that began up to [`NAMED_EARLY_S`] before).
fn first_named_over(named: &[NamedChange], outline: &[world::Vec2], occupied: bool, after_s: f64) -> Option<f64> {
    let points: Vec<(f64, f64)> = outline.iter().map(|p| (p.x, p.y)).collect();
    (named.iter())
        .filter(|n| n.occupied == occupied && n.first_s >= after_s - NAMED_EARLY_S && n.over(&points, NAMED_MARGIN_M))
        .map(|n| (n.first_s - after_s).max(0.0))
        .min_by(f64::total_cmp)
}

/// Judges the merged map of a world with movers (`None`: nothing moves in it). `trajectory`:
/// every robot's true path (the region judged within `reach_m`), occupied cells counting within
/// `tolerance_cells` of a true boundary; `named`: what the aggregator's `map/changes` named.
pub fn moving_world_metrics(
    sim: &Simulation,
    merged: &ReadMap,
    trajectory: &[Pose2],
    reach_m: f64,
    tolerance_cells: i64,
    named: &[NamedChange],
) -> Option<MovingWorldMetrics> {
    if sim.world.movers.is_empty() {
        return None;
    }
    let end_s = sim.frame_time_s(sim.frame_count.saturating_sub(1));
    let resolution_m = merged.resolution_m;
    let at_end = truth_grid_of(&sim.world.outlines_standing_at(end_s), resolution_m);
    let ever = truth_grid_of(&passed_outlines(sim, 0.0, end_s), resolution_m);
    let recent_from_s = (end_s - GHOST_AFTER_S).max(0.0);
    let recent = truth_grid_of(&passed_outlines(sim, recent_from_s, end_s), resolution_m);
    let truth = GhostTruth {
        at_end: &at_end,
        ever: &ever,
        recent: &recent,
        recent_s: GHOST_AFTER_S,
    };
    let changes = (sim.world.changed_objects_at(end_s).into_iter())
        .map(|o| {
            let grid = |outline: &Option<Vec<world::Vec2>>| {
                outline
                    .as_ref()
                    .map(|points| truth_grid_of(&[(true, points.clone())], resolution_m))
            };
            let (before, now) = (grid(&o.before), grid(&o.at));
            // What could be seen after the change: the old place empty, the new one standing.
            let seen =
                |place: &mapping::metrics::TruthGrid, except: Option<&mapping::metrics::TruthGrid>, surface: bool| {
                    let points = boundary_points(place, except, tolerance_cells);
                    let s = sightings(sim, &points, o.last_change_s, surface);
                    let seen: Vec<(f64, f64)> = (points.iter().zip(&s.seen))
                        .filter(|(_, seen)| **seen)
                        .map(|(p, _)| *p)
                        .collect();
                    PlaceSeen {
                        seen_share: if points.is_empty() {
                            0.0
                        } else {
                            seen.len() as f64 / points.len() as f64
                        },
                        occupied_of_seen: share_occupied(merged, &seen, tolerance_cells),
                        passes: s.passes,
                    }
                };
            ChangeOutcome {
                object: o.name,
                last_change_s: o.last_change_s,
                old_place_still_occupied: before
                    .as_ref()
                    .and_then(|b| boundary_share_occupied(merged, b, Some(&at_end), tolerance_cells)),
                new_place_found: now
                    .as_ref()
                    .and_then(|n| boundary_share_occupied(merged, n, None, tolerance_cells)),
                old_place_seen: before.as_ref().map(|b| seen(b, Some(&at_end), false)),
                new_place_seen: now.as_ref().map(|n| seen(n, None, true)),
                old_place_named_after_s: (o.before.as_ref())
                    .and_then(|b| first_named_over(named, b, false, o.last_change_s)),
                new_place_named_after_s: (o.at.as_ref())
                    .and_then(|a| first_named_over(named, a, true, o.last_change_s)),
            }
        })
        .collect();
    Some(MovingWorldMetrics {
        end_s,
        map_at_end: map_metrics(merged, &at_end, trajectory, reach_m, tolerance_cells),
        ghosts: ghost_cells(merged, &truth, tolerance_cells),
        changes,
    })
}
