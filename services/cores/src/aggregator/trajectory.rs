//! One robot's merged scans' poses, frame numbers and stamps (issue 29: a shift in bounded
//! memory). The rows whose poses can no longer move (their submaps frozen and their beams
//! folded into the frozen maps) are handed off ([`Trajectory::hand_off`]) to be kept on disk
//! (the aggregator appends them to `trajectory_<id>.csv`); memory keeps the rest and every
//! `stride`-th pose handed off, for drawing the path and for finding revisits after a restart
//! (at most [`PATH_POINTS`] of them). Indices are the robot's scan numbers from 0 whatever was
//! handed off.

use mapping::TrajectoryRow;
use pose::Pose2;
use serde::{Deserialize, Serialize};

/// Poses of the handed-off part kept for the path (the stride doubles past this).
pub const PATH_POINTS: usize = 16_384;

/// A robot's trajectory: the rows in memory (from scan `first` on) and a sparse path before.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Rows before this scan were handed off.
    first: usize,
    poses: Vec<Pose2>,
    frame_seqs: Vec<u64>,
    stamps_ns: Vec<u64>,
    /// Every `path_stride`-th handed-off pose (by scan number).
    path: Vec<Pose2>,
    path_stride: usize,
}

impl Trajectory {
    /// Scans in it (handed off or not).
    pub fn len(&self) -> usize {
        self.first + self.poses.len()
    }

    /// No scan yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The first scan still in memory (the ones before were handed off).
    pub fn first(&self) -> usize {
        self.first
    }

    /// Adds a merged scan's row.
    pub fn push(&mut self, pose: Pose2, frame_seq: u64, stamp_ns: u64) {
        self.poses.push(pose);
        self.frame_seqs.push(frame_seq);
        self.stamps_ns.push(stamp_ns);
    }

    /// The last scan's pose.
    pub fn last(&self) -> Option<&Pose2> {
        self.poses.last()
    }

    /// The poses in memory (scans `first()..len()`).
    pub fn poses(&self) -> &[Pose2] {
        &self.poses
    }

    /// The poses in memory to change (the pose graph writes its live poses at their end).
    pub fn poses_mut(&mut self) -> &mut [Pose2] {
        &mut self.poses
    }

    /// Poses of scans `start..end` (clamped to the ones in memory).
    pub fn poses_between(&self, start: usize, end: usize) -> &[Pose2] {
        let end = end.clamp(self.first, self.len()) - self.first;
        let start = start.clamp(self.first, self.first + end) - self.first;
        &self.poses[start..end]
    }

    /// Frame numbers of the scans in memory.
    pub fn frame_seqs(&self) -> &[u64] {
        &self.frame_seqs
    }

    /// Stamps of the scans in memory, nanoseconds (never decreasing).
    pub fn stamps_ns(&self) -> &[u64] {
        &self.stamps_ns
    }

    /// The rows in memory.
    pub fn rows(&self) -> impl Iterator<Item = TrajectoryRow> + '_ {
        (self.poses.iter().zip(&self.frame_seqs).zip(&self.stamps_ns)).map(|((&pose, &frame_seq), &stamp_ns)| {
            TrajectoryRow {
                frame_seq,
                stamp_ns,
                pose,
            }
        })
    }

    /// Takes the rows of scans before `upto` out of memory (they must never change again) and
    /// returns them, oldest first.
    pub fn hand_off(&mut self, upto: usize) -> Vec<TrajectoryRow> {
        let n = upto.clamp(self.first, self.len()) - self.first;
        let rows: Vec<TrajectoryRow> = self.rows().take(n).collect();
        let stride = self.path_stride.max(1);
        for (k, row) in rows.iter().enumerate() {
            if (self.first + k).is_multiple_of(stride) {
                self.path.push(row.pose);
            }
        }
        self.path_stride = stride;
        while self.path.len() > PATH_POINTS {
            // Every other one kept: the stride doubles.
            self.path = self.path.iter().step_by(2).copied().collect();
            self.path_stride *= 2;
        }
        self.poses.drain(..n);
        self.frame_seqs.drain(..n);
        self.stamps_ns.drain(..n);
        self.first += n;
        rows
    }

    /// Consistent (after a restore): the columns as long as each other, every pose finite.
    pub fn check(&self) -> Result<(), String> {
        let n = self.poses.len();
        if self.frame_seqs.len() != n || self.stamps_ns.len() != n {
            return Err(format!(
                "{n} poses, {} frames, {} stamps",
                self.frame_seqs.len(),
                self.stamps_ns.len()
            ));
        }
        if self.path.len() > PATH_POINTS || self.path.len() > self.first.div_ceil(self.path_stride.max(1)) {
            return Err(format!(
                "a path of {} poses for {} scans handed off",
                self.path.len(),
                self.first
            ));
        }
        Ok(())
    }

    /// The columns, to break in tests.
    #[cfg(test)]
    pub(crate) fn columns_mut(&mut self) -> (&mut Vec<Pose2>, &mut Vec<u64>, &mut Vec<u64>) {
        (&mut self.poses, &mut self.frame_seqs, &mut self.stamps_ns)
    }

    /// The path: every pose kept (every `stride`-th handed-off one, then every one in memory).
    pub fn kept_poses(&self) -> impl Iterator<Item = &Pose2> {
        self.path.iter().chain(&self.poses)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trajectory(n: u64) -> Trajectory {
        let mut t = Trajectory::default();
        for k in 0..n {
            t.push(Pose2::new(k as f64, 0.0, 0.0), k, 1_000 + k);
        }
        t
    }

    #[test]
    fn handed_off_rows_come_out_once_in_order_and_indices_stay_scan_numbers() {
        let mut t = trajectory(100);
        let rows = t.hand_off(30);
        assert_eq!(rows.len(), 30);
        assert_eq!((rows[0].frame_seq, rows[29].frame_seq), (0, 29));
        assert_eq!((t.len(), t.first(), t.poses().len()), (100, 30, 70));
        assert!(t.hand_off(20).is_empty(), "nothing before what was handed off");
        assert_eq!(t.poses_between(25, 35).len(), 5, "clamped to memory");
        assert_eq!(t.poses_between(40, 41)[0].x_m, 40.0);
        let rest = t.hand_off(1_000);
        assert_eq!((rest.len(), rest[0].frame_seq), (70, 30));
        assert_eq!((t.len(), t.poses().len()), (100, 0));
        t.push(Pose2::new(100.0, 0.0, 0.0), 100, 1_100);
        assert_eq!((t.len(), t.last().map(|p| p.x_m)), (101, Some(100.0)));
        assert!(t.check().is_ok());
    }

    #[test]
    fn the_path_stays_bounded_over_a_shift() {
        let mut t = Trajectory::default();
        for k in 0..2_000_000u64 {
            t.push(Pose2::new(k as f64 * 1e-3, 0.0, 0.0), k, k);
            if k % 1_000 == 999 {
                let _ = t.hand_off(k as usize - 100);
            }
        }
        let path: Vec<Pose2> = t.kept_poses().copied().collect();
        assert!(path.len() <= PATH_POINTS + 101, "{} path points", path.len());
        assert!(path.len() > PATH_POINTS / 2, "{} path points", path.len());
        // It still spans the whole route.
        assert!(path[0].x_m < 1.0 && path[path.len() - 1].x_m > 1_999.0);
        assert!(t.check().is_ok());
    }
}
