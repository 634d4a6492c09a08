//! Redrawing the maps beside the merging after the pose graph moved poses, from the frozen
//! base maps (see [`crate::redraw`]), and folding frozen scans into that base.

use super::{AggregatorState, Track};
use crate::redraw::{Drawn, Redrawn, Scans, Snapshot};
use mapping::OccupancyGrid;
use std::collections::BTreeMap;
use std::sync::Arc;

/// Each robot's scans from the first `from(robot)` of them up to `to(track)` (both clamped
/// to the scans whose beams it still holds), for a redraw.
fn scans_between(
    tracks: &BTreeMap<String, Track>,
    from: impl Fn(&str, &Track) -> usize,
    to: impl Fn(&Track) -> usize,
) -> BTreeMap<String, Scans> {
    tracks
        .iter()
        .map(|(id, t)| {
            let held = t.beams_from..t.beams_from + t.beams.len();
            let end = to(t).clamp(held.start, held.end);
            let start = from(id, t).clamp(held.start, end);
            let beams = t.beams[start - held.start..end - held.start].to_vec();
            (id.clone(), (t.trajectory.poses_between(start, end).to_vec(), beams))
        })
        .collect()
}

/// Scans frozen but not yet folded into the frozen maps past which a fold runs beside the
/// merging even if no pose moved (their beams are let go once folded).
const FOLD_SCANS: usize = 200;

impl AggregatorState {
    /// Takes a finished redraw (waiting for it if `wait`), then starts the next if wanted (or
    /// a fold, if many scans wait to be folded into the frozen maps).
    pub(super) fn redraw_beside(&mut self, wait: bool) {
        if let Some(Redrawn { frozen, fresh }) = self.redraw.take_finished(wait) {
            if let Some(frozen) = frozen {
                self.replace_frozen(frozen);
            }
            if let Some(drawn) = fresh {
                let since = scans_between(&self.tracks, |robot, _| drawn.scans_of(robot), |t| t.trajectory.len());
                let behind: usize = since.values().map(|(poses, _)| poses.len()).sum();
                if wait || drawn.caught_up || behind <= crate::redraw::CATCH_UP_HERE_SCANS {
                    self.apply_redraw(crate::redraw::draw_on(self.grid_config, drawn, &since));
                } else {
                    self.redraw.catch_up_beside(self.grid_config, drawn, since);
                }
            }
        }
        let (tracks, frozen) = (&self.tracks, &self.frozen);
        let unfolded = (tracks.iter()).map(|(id, t)| t.frozen_scans.saturating_sub(frozen.scans_of(id)));
        let fold = unfolded.sum::<usize>() >= FOLD_SCANS;
        let wanted = self.redraw.wanted;
        self.redraw.start_if_wanted(self.grid_config, fold, |fresh| Snapshot {
            base: Arc::clone(frozen),
            fold: scans_between(tracks, |robot, _| frozen.scans_of(robot), |t| t.frozen_scans),
            // On the base with the fold drawn in.
            live: fresh.then(|| scans_between(tracks, |_, t| t.frozen_scans, |t| t.trajectory.len())),
        });
        if wanted && !self.redraw.wanted {
            // A redraw of fresh grids started: it moves what moved so far.
            let tiles = std::mem::take(&mut self.redraw_tiles);
            self.tiles_in_redraw.extend(tiles);
        }
    }

    /// A new frozen base: the beams it holds are let go.
    fn replace_frozen(&mut self, frozen: Drawn) {
        for (id, track) in &mut self.tracks {
            let folded = frozen
                .scans_of(id)
                .saturating_sub(track.beams_from)
                .min(track.beams.len());
            track.beams.drain(..folded);
            track.beams_from += folded;
        }
        self.frozen = Arc::new(frozen);
    }

    /// Replaces the maps by a redraw that holds every scan merged.
    fn apply_redraw(&mut self, drawn: Drawn) {
        let Drawn { merged, mut robots, .. } = drawn;
        for (id, track) in &mut self.tracks {
            track.grid = robots
                .remove(id)
                .map_or_else(|| OccupancyGrid::new(self.grid_config), |(grid, _)| grid);
        }
        self.merged = merged;
        self.redraw.finished += 1;
        // The tiles near where moved scans were and are (frozen scans did not move).
        let tiles = std::mem::take(&mut self.tiles_in_redraw);
        let seen = self.latest_seen;
        for tile in tiles {
            self.dirty.entry(tile).or_insert(seen);
        }
    }
}
