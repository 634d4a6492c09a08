//! The aggregator's files: `map.png` (paper style, every robot's path drawn), `map.pgm` +
//! `map.yaml` (ROS map_server), the same per robot as `map_<id>.*`, and each robot's estimated
//! trajectory `trajectory_<id>.csv` (see `mapping::trajectory`). Each map file is written under
//! a temporary name and renamed, so a reader never sees half a map; a trajectory grows by
//! appending (see [`MapFilesJob`]).

use crate::error::{FileOp, OnFile, Result, ServiceError};
use crate::files::write_file_set;
use image::Rgb;
use mapping::trajectory::TRAJECTORY_CSV_HEADER;
use mapping::{TrajectoryRow, map_file_set, trajectory_csv_rows};
use pose::Pose2;
use service_cores::AggregatorState;
use std::collections::BTreeMap;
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

/// A robot's rows handed off since the last write, to append to its trajectory file once.
pub type HandedRows = Vec<(String, Vec<TrajectoryRow>)>;

/// What the map files are drawn from, copied out of the aggregator's state (grids, paths,
/// trajectories) so that encoding and writing them can run beside the merging; and where each
/// robot's trajectory file stands.
///
/// `trajectory_<id>.csv` grows by appending (issue 29: a shift's rows are not held in memory):
/// the rows handed off (settled: `AggregatorState::hand_off_settled_rows`) are appended once
/// and fsynced, then the rows still in memory are written after them, replacing the ones the
/// last write put there. Unlike the maps it is not renamed into place: a reader during a write
/// may see it end early (at a whole row of the settled part).
#[derive(Debug, Clone)]
pub struct MapFilesJob {
    merged: mapping::OccupancyGrid,
    /// Per robot in id order: id, its grid, its path, its rows in memory.
    tracks: Vec<(String, mapping::OccupancyGrid, Vec<Pose2>, Vec<TrajectoryRow>)>,
    /// Rows handed off and not yet appended, per robot.
    handed: BTreeMap<String, Vec<TrajectoryRow>>,
    /// Per robot: the bytes of its trajectory file that hold its settled rows (and the header).
    settled_bytes: BTreeMap<String, u64>,
}

impl Default for MapFilesJob {
    fn default() -> Self {
        Self::new(BTreeMap::new())
    }
}

impl MapFilesJob {
    /// A job for a trajectory folder whose files hold `settled_bytes` of settled rows per robot
    /// ([`reconcile_trajectories`]; empty: every file is begun again).
    pub fn new(settled_bytes: BTreeMap<String, u64>) -> Self {
        Self {
            merged: mapping::OccupancyGrid::new(mapping::GridConfig::default()),
            tracks: Vec::new(),
            handed: BTreeMap::new(),
            settled_bytes,
        }
    }

    /// Copies `state` into this job's buffers (an earlier job's, given back by its writer,
    /// without allocating grids it already holds) and takes the rows `handed` off since.
    pub fn refresh(&mut self, state: &AggregatorState, handed: HandedRows) {
        self.merged.clone_from(&state.merged);
        self.tracks.truncate(state.tracks.len());
        for (i, (id, t)) in state.tracks.iter().enumerate() {
            match self.tracks.get_mut(i) {
                Some((held_id, grid, path, rows)) => {
                    held_id.clone_from(id);
                    grid.clone_from(&t.grid);
                    path.clear();
                    path.extend(t.trajectory.kept_poses());
                    rows.clear();
                    rows.extend(t.trajectory.rows());
                }
                None => self.tracks.push((
                    id.clone(),
                    t.grid.clone(),
                    t.trajectory.kept_poses().copied().collect(),
                    t.trajectory.rows().collect(),
                )),
            }
        }
        for (id, rows) in handed {
            self.handed.entry(id).or_default().extend(rows);
        }
    }

    /// Writes the merged map, every robot's map and every robot's trajectory into `dir`.
    pub fn write(&mut self, dir: &Path) -> Result<()> {
        let paths: Vec<(Rgb<u8>, &[Pose2])> = self
            .tracks
            .iter()
            .enumerate()
            .map(|(i, t)| (Rgb(COLOURS[i % COLOURS.len()]), t.2.as_slice()))
            .collect();
        let files = map_file_set(&self.merged, "map", PX_PER_CELL, &paths)
            .map_err(|e| ServiceError::codec("encoding the merged map", e))?;
        write_file_set(dir, &files)?;
        for ((id, grid, _, rows), path) in self.tracks.iter().zip(&paths) {
            let stem = format!("map_{id}");
            let files = map_file_set(grid, &stem, PX_PER_CELL, std::slice::from_ref(path))
                .map_err(|e| ServiceError::codec(format!("encoding {stem}"), e))?;
            write_file_set(dir, &files)?;
            let csv = dir.join(format!("trajectory_{id}.csv"));
            let settled = self.settled_bytes.entry(id.clone()).or_insert(0);
            let handed = self.handed.get(id).map_or(&[][..], Vec::as_slice);
            write_trajectory(&csv, settled, handed, rows)?;
            self.handed.remove(id);
        }
        Ok(())
    }
}

/// Appends `handed` after the `settled` bytes of the file (fsynced, then `settled` moves past
/// them), then writes `live` after them and cuts what followed.
fn write_trajectory(path: &Path, settled: &mut u64, handed: &[TrajectoryRow], live: &[TrajectoryRow]) -> Result<()> {
    write_trajectory_io(path, settled, handed, live).on_file(FileOp::Write, path)
}

fn write_trajectory_io(
    path: &Path,
    settled: &mut u64,
    handed: &[TrajectoryRow],
    live: &[TrajectoryRow],
) -> std::io::Result<()> {
    use std::io::{Seek, SeekFrom, Write};
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)?;
    let held = file.metadata()?.len();
    if held < *settled {
        // Cut short behind our back: begun again with the rows in memory (the rest are lost).
        let lost = *settled;
        *settled = 0;
        return Err(std::io::Error::other(format!(
            "{held} bytes, shorter than its {lost} settled bytes: begun again"
        )));
    }
    let mut text = if *settled == 0 {
        format!("{TRAJECTORY_CSV_HEADER}\n")
    } else {
        String::new()
    };
    text.push_str(&trajectory_csv_rows(handed.iter().copied()));
    file.seek(SeekFrom::Start(*settled))?;
    let now_settled = *settled + text.len() as u64;
    if !handed.is_empty() {
        file.write_all(text.as_bytes())?;
        file.set_len(now_settled)?;
        file.sync_data()?;
        text.clear();
    }
    *settled = now_settled;
    text.push_str(&trajectory_csv_rows(live.iter().copied()));
    file.write_all(text.as_bytes())?;
    let end = file.stream_position()?;
    file.set_len(end)?;
    Ok(())
}

/// Where each restored robot's trajectory file stands: the bytes holding its first
/// `Trajectory::first()` rows (the ones a restart does not hold in memory; the rows after them
/// are rewritten from memory). Returns those and the rows missing from files shorter than that
/// (handed off but not written before a stop; counted, the maps are not affected).
pub fn reconcile_trajectories(dir: &Path, state: &AggregatorState) -> (BTreeMap<String, u64>, u64) {
    use std::io::BufRead;
    let (mut settled, mut lost) = (BTreeMap::new(), 0);
    for (id, track) in &state.tracks {
        let want = track.trajectory.first();
        if want == 0 {
            continue;
        }
        let path = dir.join(format!("trajectory_{id}.csv"));
        let (mut bytes, mut rows) = (0u64, 0usize);
        if let Ok(file) = std::fs::File::open(&path) {
            let mut reader = std::io::BufReader::new(file);
            let mut line = Vec::new();
            // The header, then whole rows up to the settled ones.
            while rows <= want {
                line.clear();
                match reader.read_until(b'\n', &mut line) {
                    Ok(n) if n > 0 && line.ends_with(b"\n") => {
                        bytes += n as u64;
                        rows += 1;
                    }
                    _ => break,
                }
            }
        }
        let found = rows.saturating_sub(1);
        if found < want {
            lost += (want - found) as u64;
            tracing::error!(
                path = %path.display(),
                want,
                found,
                "trajectory: rows handed off before the stop are missing from the file"
            );
        }
        settled.insert(id.clone(), bytes);
    }
    (settled, lost)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::RangeScan;

    /// `robots` robots driving along x, `scans` odometry-placed scans each.
    fn state(robots: usize, scans: u64) -> AggregatorState {
        let mut state = AggregatorState::new(config::Localisation::Odometry, 3.8);
        merge_range(&mut state, robots, 0..scans);
        state
    }

    /// `robots` robots driving to and fro along x, scans `frames` of each, 0.1 s apart.
    fn merge_range(state: &mut AggregatorState, robots: usize, frames: std::ops::Range<u64>) {
        for k in frames {
            let there_and_back = (k % 100).min(100 - k % 100) as f64;
            for r in 0..robots {
                let scan = RangeScan {
                    robot_id: format!("r{r}"),
                    seq: k,
                    stamp_ns: 1_000 + k * 100_000_000,
                    sensor: proto::SensorKind::Omnicam,
                    bearings_rad: (0..36).map(|i| i as f32 * 0.17).collect(),
                    ranges_m: (0..36).map(|i| 1.0 + (i % 7) as f32 * 0.3).collect(),
                    flags: (0..36).map(|i| u8::from(i % 5 == 0)).collect(),
                    odometry_pose: proto::Pose2D {
                        x_m: 0.04 * there_and_back,
                        y_m: 2.0 * r as f64,
                        yaw_rad: 0.1 * (k % 60) as f64,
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
    }

    fn job_of(state: &AggregatorState) -> MapFilesJob {
        let mut job = MapFilesJob::default();
        job.refresh(state, Vec::new());
        job
    }

    fn files(job: &mut MapFilesJob, name: &str) -> Vec<(String, Vec<u8>)> {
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
        let mut job = job_of(&small);
        job.refresh(&large, Vec::new());
        let fresh_large = files(&mut job_of(&large), "fresh-large");
        assert_eq!(files(&mut job, "refreshed-large"), fresh_large);
        assert_eq!(
            fresh_large.len(),
            3 + 3 * 4,
            "the merged map's 3 files, each robot's 3 and its trajectory"
        );
        // Into a fresh folder: its trajectories begun again.
        let mut job = MapFilesJob::default();
        job.refresh(&small, Vec::new());
        assert_eq!(
            files(&mut job, "refreshed-small"),
            files(&mut job_of(&small), "fresh-small")
        );
    }

    fn temp_dir(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("omr-traj-{name}-{}-{}", std::process::id(), crate::now_ns()));
        std::fs::create_dir_all(&dir).expect("dir");
        dir
    }

    fn frames_in(dir: &Path, robot: &str) -> Vec<u64> {
        let text = std::fs::read_to_string(dir.join(format!("trajectory_{robot}.csv"))).expect("read");
        let rows = mapping::parse_trajectory_csv(&text).expect("a trajectory");
        rows.iter().map(|r| r.frame_seq).collect()
    }

    #[test]
    fn settled_rows_leave_memory_once_and_the_file_still_holds_every_row_in_order() {
        let dir = temp_dir("append");
        let mut s = state(2, 1_700);
        let mut job = MapFilesJob::default();
        for more in [0, 300, 1_200, 5] {
            let from = s.tracks["r0"].trajectory.len() as u64;
            merge_range(&mut s, 2, from..from + more);
            let handed = s.hand_off_settled_rows();
            job.refresh(&s, handed);
            job.write(&dir).expect("written");
            let n = s.tracks["r0"].trajectory.len() as u64;
            assert_eq!(frames_in(&dir, "r0"), (0..n).collect::<Vec<_>>(), "after {more} more");
            assert_eq!(frames_in(&dir, "r1"), (0..n).collect::<Vec<_>>());
        }
        let r0 = &s.tracks["r0"].trajectory;
        assert!(r0.first() >= 2_000, "handed off: {}", r0.first());
        assert!(r0.poses().len() < 2_000, "{} rows still in memory", r0.poses().len());

        // A restart that holds the rows from `first` on finds where the settled ones end.
        let (settled, lost) = reconcile_trajectories(&dir, &s);
        assert_eq!(lost, 0);
        let text = std::fs::read(dir.join("trajectory_r0.csv")).expect("read");
        let header_and_settled = 1 + r0.first();
        let at = text
            .iter()
            .enumerate()
            .filter(|(_, b)| **b == b'\n')
            .nth(header_and_settled - 1)
            .map(|(i, _)| i + 1);
        assert_eq!(settled.get("r0").copied(), at.map(|i| i as u64));
        // A job from there writes the same file again.
        let mut again = MapFilesJob::new(settled);
        again.refresh(&s, Vec::new());
        again.write(&dir).expect("written");
        assert_eq!(std::fs::read(dir.join("trajectory_r0.csv")).expect("read"), text);

        // Cut short behind its back: the missing settled rows are counted.
        let cut = at.expect("settled rows") as u64 - 200;
        std::fs::OpenOptions::new()
            .write(true)
            .open(dir.join("trajectory_r1.csv"))
            .and_then(|f| f.set_len(cut))
            .expect("cut");
        let (_, lost) = reconcile_trajectories(&dir, &s);
        assert!(lost > 0, "rows missing from r1's file are counted");
        std::fs::remove_dir_all(&dir).expect("removed");
    }
}
