//! A fleet run judged against the simulator's truth after it ended: the maps the aggregator
//! wrote (read back from their map_server files) and each robot's estimated trajectory (its
//! `trajectory_<id>.csv`, each row paired with the true pose of that frame). The aggregator
//! itself never sees the world.

use crate::map_building::truth_grid;
use mapping::{MapMetrics, ReadMap, TrajectoryMetrics, TrajectoryRow, map_metrics, trajectory_metrics};
use pose::Pose2;
use serde::Serialize;
use std::collections::BTreeMap;
use world::Simulation;

/// What the aggregator wrote for one robot.
#[derive(Debug, Clone)]
pub struct RobotOutput {
    /// Robot id.
    pub robot_id: String,
    /// Its own map.
    pub map: ReadMap,
    /// Its estimated trajectory.
    pub trajectory: Vec<TrajectoryRow>,
}

/// One robot against the truth.
#[derive(Debug, Clone, Serialize)]
pub struct RobotEvaluation {
    /// Estimated against true trajectory.
    pub trajectory: TrajectoryMetrics,
    /// Its own map against the truth.
    pub map: MapMetrics,
    /// (frame stamp ns, distance of the estimated position from the true one, m) per row of
    /// its trajectory, for the ATE-over-time plot.
    #[serde(skip)]
    pub position_error_m: Vec<(u64, f64)>,
}

/// The run against the truth.
#[derive(Debug, Clone, Serialize)]
pub struct RunEvaluation {
    /// The merged map, over the region within reach of every robot's true path.
    pub merged_map: MapMetrics,
    /// Per robot id, judged on its rows of frames the simulation made (a robot with none is
    /// left out).
    pub robots: BTreeMap<String, RobotEvaluation>,
    /// A world with movers: the merged map against what stands at the end, its ghost cells.
    pub moving_world: Option<mapping::ghosts::MovingWorldMetrics>,
}

/// Judges the merged map and every robot's map and trajectory. `reach_m` (the omnicam's
/// maximum range) bounds the region a map is judged on around the true paths; occupied cells
/// count within 2 cells of a true boundary. `named`: the changes the aggregator's
/// `map/changes` named (a world that moves).
pub fn evaluate_run(
    sim: &Simulation,
    merged: &ReadMap,
    robots: &[RobotOutput],
    reach_m: f64,
    named: &[mapping::ghosts::NamedChange],
) -> RunEvaluation {
    let truth_raster = truth_grid(&sim.world, merged.resolution_m);
    let mut sorted: Vec<&RobotOutput> = robots.iter().collect();
    sorted.sort_by(|a, b| a.robot_id.cmp(&b.robot_id));
    let mut all_truth: Vec<Pose2> = Vec::new();
    let mut evaluations = BTreeMap::new();
    for robot in sorted {
        let Some(index) = sim.robot_index(&robot.robot_id) else {
            continue;
        };
        // Rows of frames the simulation never made (a scan forged on the robot's key, issue 29)
        // have no truth: the robot is judged on the others.
        let rows: Vec<_> = robot
            .trajectory
            .iter()
            .filter(|row| row.frame_seq < sim.frame_count)
            .collect();
        if rows.is_empty() {
            continue;
        }
        let truth: Vec<Pose2> = rows.iter().map(|row| sim.true_pose(index, row.frame_seq)).collect();
        all_truth.extend_from_slice(&truth);
        let estimate: Vec<Pose2> = rows.iter().map(|row| row.pose).collect();
        let position_error_m = rows
            .iter()
            .zip(&truth)
            .map(|(row, t)| (row.stamp_ns, (row.pose.x_m - t.x_m).hypot(row.pose.y_m - t.y_m)))
            .collect();
        evaluations.insert(
            robot.robot_id.clone(),
            RobotEvaluation {
                trajectory: trajectory_metrics(&estimate, &truth),
                map: map_metrics(&robot.map, &truth_raster, &truth, reach_m, 2),
                position_error_m,
            },
        );
    }
    RunEvaluation {
        merged_map: map_metrics(merged, &truth_raster, &all_truth, reach_m, 2),
        moving_world: crate::ghosts::moving_world_metrics(sim, merged, &all_truth, reach_m, 2, named),
        robots: evaluations,
    }
}
