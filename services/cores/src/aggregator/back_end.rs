//! The pose graph's back end per robot: its closure search on a thread of its own, applied when
//! it finishes (the live poses move and the maps are redrawn beside the merging).

use super::{AggregatorState, Track};
use crate::localise_step::Localiser;
use config::Localisation;
use proto::SensorKind;

impl AggregatorState {
    /// A pose-graph track's closure search runs on its own thread: applies a finished one
    /// (waiting for it if `wait`) and starts the next if submaps are waiting for one. A laser
    /// robot searches only its own revisits (the laser reference is mostly its own scans).
    pub(super) fn back_end(&mut self, track: &mut Track, wait: bool) {
        let Some(Localiser::Graph(graph)) = track.localiser.as_mut() else {
            if self.localisation == Localisation::PoseGraph {
                // Its localiser went with a panic (`dead_reckoned`): its poses no longer move.
                track.frozen_scans = track.trajectory.len();
            }
            return;
        };
        if let Some(job) = track.closure_job.take_if(|job| wait || job.is_finished()) {
            match job.join() {
                Ok(mut result) => {
                    if let Some(built) = result.take_reference() {
                        self.laser_reference.offer(built);
                    }
                    if graph.apply(result) {
                        // Where the live scans were drawn and where they go now.
                        let (live, end) = (graph.frozen_scans(), track.trajectory.len());
                        let mut tiles = std::mem::take(&mut self.redraw_tiles);
                        let reach_m = track.reach_m;
                        self.tiles_near(track.trajectory.poses_between(live, end), reach_m, &mut tiles);
                        graph.write_live_poses(track.trajectory.poses_mut());
                        self.tiles_near(track.trajectory.poses_between(live, end), reach_m, &mut tiles);
                        self.redraw_tiles = tiles;
                        self.redraw.wanted = true;
                    }
                }
                Err(_) => graph.abandon_job(),
            }
        }
        track.frozen_scans = graph.frozen_scans();
        if track.closure_job.is_none() {
            let (laser, reference) = (track.sensor == SensorKind::Laser, &self.laser_reference);
            if let Some(job) = graph.closure_job(|| (!laser).then(|| reference.snapshot())) {
                // A search the merging will wait for (a replay, lock step) runs at its priority:
                // at the background's it waited behind a lock-step run's busy robots.
                track.closure_job = Some(if wait {
                    std::thread::spawn(move || job.run())
                } else {
                    crate::background::spawn(move || job.run())
                });
            }
        }
    }
}
