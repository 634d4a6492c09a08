//! The aggregator's files: `map.png` (paper style, every robot's path drawn), `map.pgm` +
//! `map.yaml` (ROS map_server), the same per robot as `map_<id>.*`, and each robot's estimated
//! trajectory `trajectory_<id>.csv` (see `mapping::trajectory`). Each file is written under a
//! temporary name and renamed, so a reader never sees half a map.

use crate::files::{write_atomic, write_file_set};
use anyhow::{Context, Result};
use image::Rgb;
use mapping::{TrajectoryRow, map_file_set, trajectory_csv};
use pose::Pose2;
use service_cores::{AggregatorState, Track};
use std::path::Path;

/// Path colours, one per robot in id order.
const COLOURS: [[u8; 3]; 6] = [
    [220, 40, 40],
    [30, 110, 220],
    [20, 160, 60],
    [200, 120, 0],
    [150, 50, 190],
    [0, 160, 170],
];

/// Pixels per map cell in the PNGs.
const PX_PER_CELL: u32 = 2;

fn trajectory_rows(track: &Track) -> impl Iterator<Item = TrajectoryRow> + '_ {
    (track.frame_seqs.iter().zip(&track.stamps_ns).zip(&track.estimate)).map(|((&frame_seq, &stamp_ns), &pose)| {
        TrajectoryRow {
            frame_seq,
            stamp_ns,
            pose,
        }
    })
}

/// What the map files are drawn from, copied out of the aggregator's state (grids, paths,
/// trajectories) so that encoding and writing them can run beside the merging.
#[derive(Debug, Clone)]
pub struct MapFilesJob {
    merged: mapping::OccupancyGrid,
    /// Per robot in id order: id, its grid, its estimated path, its trajectory rows.
    tracks: Vec<(String, mapping::OccupancyGrid, Vec<Pose2>, Vec<TrajectoryRow>)>,
}

impl MapFilesJob {
    /// Copies what the files need out of `state`.
    pub fn of(state: &AggregatorState) -> Self {
        Self {
            merged: state.merged.clone(),
            tracks: state
                .tracks
                .iter()
                .map(|(id, t)| {
                    (
                        id.clone(),
                        t.grid.clone(),
                        t.estimate.clone(),
                        trajectory_rows(t).collect(),
                    )
                })
                .collect(),
        }
    }

    /// Copies `state` again into this job's own buffers (an earlier job's, given back by its
    /// writer): the same job as [`Self::of`], without allocating grids it already holds.
    pub fn refresh(&mut self, state: &AggregatorState) {
        self.merged.clone_from(&state.merged);
        self.tracks.truncate(state.tracks.len());
        for (i, (id, t)) in state.tracks.iter().enumerate() {
            match self.tracks.get_mut(i) {
                Some((held_id, grid, path, rows)) => {
                    held_id.clone_from(id);
                    grid.clone_from(&t.grid);
                    path.clone_from(&t.estimate);
                    rows.clear();
                    rows.extend(trajectory_rows(t));
                }
                None => self.tracks.push((
                    id.clone(),
                    t.grid.clone(),
                    t.estimate.clone(),
                    trajectory_rows(t).collect(),
                )),
            }
        }
    }

    /// Writes the merged map, every robot's map and every robot's trajectory into `dir`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let paths: Vec<(Rgb<u8>, &[Pose2])> = self
            .tracks
            .iter()
            .enumerate()
            .map(|(i, t)| (Rgb(COLOURS[i % COLOURS.len()]), t.2.as_slice()))
            .collect();
        let files = map_file_set(&self.merged, "map", PX_PER_CELL, &paths).context("encoding the merged map")?;
        write_file_set(dir, &files)?;
        for ((id, grid, _, rows), path) in self.tracks.iter().zip(&paths) {
            let stem = format!("map_{id}");
            let files = map_file_set(grid, &stem, PX_PER_CELL, std::slice::from_ref(path)).context("encoding a map")?;
            write_file_set(dir, &files)?;
            let csv = dir.join(format!("trajectory_{id}.csv"));
            write_atomic(&csv, trajectory_csv(rows.iter().copied()).as_bytes())
                .with_context(|| format!("writing {}", csv.display()))?;
        }
        Ok(())
    }
}

/// Writes the merged map, every robot's map and every robot's trajectory into `dir`.
pub fn write_all(dir: &Path, state: &AggregatorState) -> Result<()> {
    MapFilesJob::of(state).write(dir)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::RangeScan;

    /// `robots` robots driving along x, `scans` odometry-placed scans each.
    fn state(robots: usize, scans: u64) -> AggregatorState {
        let mut state = AggregatorState::new(config::Localisation::Odometry, 3.8);
        for k in 0..scans {
            for r in 0..robots {
                let scan = RangeScan {
                    robot_id: format!("r{r}"),
                    seq: k,
                    stamp_ns: 1_000 + k,
                    sensor: proto::SensorKind::Omnicam,
                    bearings_rad: (0..36).map(|i| i as f32 * 0.17).collect(),
                    ranges_m: (0..36).map(|i| 1.0 + (i % 7) as f32 * 0.3).collect(),
                    flags: (0..36).map(|i| u8::from(i % 5 == 0)).collect(),
                    odometry_pose: proto::Pose2D {
                        x_m: 0.4 * k as f64,
                        y_m: 2.0 * r as f64,
                        yaw_rad: 0.1 * k as f64,
                    },
                    ground_truth_pose: None,
                    histogram_version: 1,
                    calibration_version: 0,
                    frame_seq: k,
                };
                state
                    .merge(&scan.robot_id.clone(), &scan, scan.stamp_ns)
                    .expect("merged");
            }
        }
        state
    }

    fn files(job: &MapFilesJob, name: &str) -> Vec<(String, Vec<u8>)> {
        let dir = std::env::temp_dir().join(format!("omr-mapjob-{name}-{}-{}", std::process::id(), crate::now_ns()));
        std::fs::create_dir_all(&dir).expect("dir");
        job.write(&dir).expect("written");
        let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
            .expect("read dir")
            .map(|e| {
                let e = e.expect("entry");
                (
                    e.file_name().to_string_lossy().into_owned(),
                    std::fs::read(e.path()).expect("file"),
                )
            })
            .collect();
        out.sort();
        std::fs::remove_dir_all(&dir).expect("removed");
        out
    }

    #[test]
    fn a_refreshed_job_writes_the_files_of_a_fresh_copy_with_more_or_fewer_robots() {
        let (small, large) = (state(2, 5), state(3, 20));
        let mut job = MapFilesJob::of(&small);
        job.refresh(&large);
        let fresh_large = files(&MapFilesJob::of(&large), "fresh-large");
        assert_eq!(files(&job, "refreshed-large"), fresh_large);
        assert_eq!(
            fresh_large.len(),
            3 + 3 * 4,
            "the merged map's 3 files, each robot's 3 and its trajectory"
        );
        job.refresh(&small);
        assert_eq!(
            files(&job, "refreshed-small"),
            files(&MapFilesJob::of(&small), "fresh-small")
        );
    }
}
