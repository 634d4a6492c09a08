//! The laser robots' reference that every other robot matches against: a laser's localised
//! scan joins it (and each other robot's list of scans not matched against yet), and a copy is
//! built beside the merging when one is due (`mapping::SharedReference`).

use super::{AggregatorState, PENDING_REFERENCE_SCANS};
use mapping::matcher::WeightedPoint;
use pose::Pose2;
use std::sync::Arc;

impl AggregatorState {
    /// The laser reference's points (one per point cell), world metres.
    pub fn laser_reference_points(&self) -> Vec<WeightedPoint> {
        self.laser_reference.snapshot().mean_points()
    }

    /// A laser robot's localised scan joins the reference every other robot (all of
    /// `self.tracks` while its own track is out) matches against.
    pub(super) fn share_laser_scan(&mut self, pose: &Pose2, points: &[WeightedPoint]) {
        let points = Arc::new(points.to_vec());
        self.laser_reference.add(pose, Arc::clone(&points));
        for track in self.tracks.values_mut().filter(|t| t.localises) {
            track.pending_reference.push((*pose, Arc::clone(&points)));
            if track.pending_reference.len() >= PENDING_REFERENCE_SCANS {
                // A robot that has sent nothing for a while: its list stays short, two scans
                // a time (all 50 at once held that merge for 3–13 ms in a run of the default fleet).
                track.add_pending_reference(2);
            }
        }
        self.refresh_reference_copy();
    }

    /// Takes a finished copy of the laser reference and starts the next if one is wanted.
    fn refresh_reference_copy(&mut self) {
        if let Some(copy) = self.reference_copy.take_if(|copy| copy.is_finished())
            && let Ok(built) = copy.join()
        {
            self.laser_reference.offer(built);
        }
        if self.reference_copy.is_none() && self.laser_reference.wants_copy() {
            let snapshot = self.laser_reference.snapshot();
            self.reference_copy = Some(crate::background::spawn(move || snapshot.build()));
        }
    }
}
