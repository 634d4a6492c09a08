//! After `omnirange run`: the maps and trajectories the aggregator wrote, judged against the
//! simulator's truth (`eval::fleet_run`), and the figures put into the run's summary.

use anyhow::{Context, Result};
use eval::fleet_run::{RobotOutput, RunEvaluation, evaluate_run};
use mapping::ghosts::NamedChange;
use mapping::{MapFiles, ReadMap, from_pgm_yaml, parse_trajectory_csv};
use orchestration::summary::Summary;
use std::path::Path;
use world::{Scenario, Simulation};

fn read_map(dir: &Path, stem: &str) -> Result<ReadMap> {
    let pgm_path = dir.join(format!("{stem}.pgm"));
    let yaml_path = dir.join(format!("{stem}.yaml"));
    let files = MapFiles {
        pgm: std::fs::read(&pgm_path).with_context(|| format!("reading {}", pgm_path.display()))?,
        yaml: std::fs::read_to_string(&yaml_path).with_context(|| format!("reading {}", yaml_path.display()))?,
    };
    from_pgm_yaml(&files).with_context(|| format!("{stem}.pgm / .yaml in {}", dir.display()))
}

/// Reads what the aggregator wrote into `out_dir` and judges it. A robot the aggregator wrote
/// nothing for (no scan merged) is left out.
pub fn evaluate(scenario: Scenario, out_dir: &Path) -> Result<RunEvaluation> {
    let merged = read_map(out_dir, "map")?;
    let mut robots = Vec::new();
    for robot in &scenario.robots {
        let csv = out_dir.join(format!("trajectory_{}.csv", robot.id));
        if !csv.exists() {
            continue;
        }
        let text = std::fs::read_to_string(&csv).with_context(|| format!("reading {}", csv.display()))?;
        robots.push(RobotOutput {
            robot_id: robot.id.clone(),
            map: read_map(out_dir, &format!("map_{}", robot.id))?,
            trajectory: parse_trajectory_csv(&text).with_context(|| csv.display().to_string())?,
        });
    }
    let reach_m = scenario.rangefinder.max_range_m;
    let sim = Simulation::new(scenario);
    let named = named_changes(out_dir, &sim, merged.resolution_m)?;
    Ok(evaluate_run(&sim, &merged, &robots, reach_m, &named))
}

/// What the aggregator's `map/changes` named and when, in simulated time (the frame of the scan
/// that reached the cells' tile; the robots' stamps are wall clocks). From `run/changes.csv`:
/// each object when it was first named (at its first frame) and again each time it grew (at
/// that update's last frame), so that cells leaving a place that had wavered before (the edge
/// of a face, which keeps an object open) are named when they leave, not when the wavering
/// began. A run without that file: its report's `changed_objects` (the largest only), each at
/// its first frame. None without either.
fn named_changes(out_dir: &Path, sim: &Simulation, resolution_m: f64) -> Result<Vec<NamedChange>> {
    #[derive(serde::Deserialize)]
    struct Report {
        #[serde(default)]
        changed_objects: Vec<service_cores::change_objects::ChangedObject>,
    }
    let csv = out_dir.join("run").join(fleet::change_log::CHANGES_CSV);
    let path = out_dir.join("run").join("aggregator.report.json");
    if csv.exists() {
        let rows = fleet::change_log::read_change_rows(&csv)?.0;
        return Ok(namings(&rows, resolution_m, |frame| sim.frame_time_s(frame)));
    }
    let objects = if path.exists() {
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        let report: Report = serde_json::from_str(&text).with_context(|| path.display().to_string())?;
        report.changed_objects
    } else {
        return Ok(Vec::new());
    };
    Ok((objects.iter())
        .map(|o| NamedChange {
            occupied: o.occupied,
            box_m: o.box_m(resolution_m),
            first_s: sim.frame_time_s(o.first_frame_seq),
        })
        .collect())
}

/// Each object of `rows` (the lines of a changes file, in order) as named when it first
/// appears, at its first frame, and again each time it has grown, at that line's last frame.
fn namings(
    rows: &[service_cores::change_objects::ChangedObject],
    resolution_m: f64,
    frame_time_s: impl Fn(u64) -> f64,
) -> Vec<NamedChange> {
    let mut cells_before = std::collections::BTreeMap::new();
    (rows.iter())
        .filter_map(|o| {
            let frame = match cells_before.insert(o.id, o.cells) {
                None => o.first_frame_seq,
                Some(cells) if o.cells > cells => o.last_frame_seq,
                Some(_) => return None,
            };
            Some(NamedChange {
                occupied: o.occupied,
                box_m: o.box_m(resolution_m),
                first_s: frame_time_s(frame),
            })
        })
        .collect()
}

/// Puts the evaluation's figures into the summary.
pub fn attach(summary: &mut Summary, evaluation: &RunEvaluation) {
    summary.merged_map = Some(evaluation.merged_map);
    summary.moving_world = evaluation.moving_world.clone();
    for robot in &mut summary.robots {
        if let Some(e) = evaluation.robots.get(&robot.robot_id) {
            robot.trajectory = Some(e.trajectory);
            robot.map = Some(e.map);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use service_cores::change_objects::ChangedObject;

    fn object(id: u64, cells: u32, first_frame_seq: u64, last_frame_seq: u64) -> ChangedObject {
        ChangedObject {
            id,
            occupied: false,
            cells,
            min_cell: (0, 0),
            max_cell: (9, 9),
            first_stamp_ns: 0,
            last_stamp_ns: 0,
            first_frame_seq,
            last_frame_seq,
        }
    }

    #[test]
    fn an_object_names_a_change_when_it_first_appears_and_again_when_it_grows() {
        // An edge that wavered from frame 10 keeps object 0 open; the pallet leaves at frame 60
        // and the object grows then. Object 1 is named once; a line without growth names nothing.
        let rows = [
            object(0, 4, 10, 12),
            object(1, 5, 30, 31),
            object(0, 4, 10, 40),
            object(0, 20, 10, 61),
        ];
        let named = namings(&rows, 0.05, |frame| frame as f64 / 2.0);
        let times: Vec<f64> = named.iter().map(|n| n.first_s).collect();
        assert_eq!(times, vec![5.0, 15.0, 30.5]);
        assert!(named.iter().all(|n| !n.occupied && n.box_m == (0.0, 0.0, 0.5, 0.5)));
    }
}
