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

/// The objects the aggregator's `map/changes` named (every one, from `run/changes.csv`; a run
/// without that file: its report's `changed_objects`, the largest only), each at the simulated
/// time of its first frame (the frame of the scan that reached its tile; the robots' stamps are
/// wall clocks). None without either.
fn named_changes(out_dir: &Path, sim: &Simulation, resolution_m: f64) -> Result<Vec<NamedChange>> {
    #[derive(serde::Deserialize)]
    struct Report {
        #[serde(default)]
        changed_objects: Vec<service_cores::change_objects::ChangedObject>,
    }
    let csv = out_dir.join("run").join(fleet::change_log::CHANGES_CSV);
    let path = out_dir.join("run").join("aggregator.report.json");
    let objects = if csv.exists() {
        fleet::change_log::read_changes(&csv)?.0
    } else if path.exists() {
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
