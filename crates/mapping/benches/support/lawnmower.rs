//! The lawnmower pose graph the solver benchmarks use (shared with
//! docs/benchmarks/faer_comparison): a route in rows of 20 nodes, 0.5 m apart, rows 1 m apart,
//! an odometry chain with a small scale and heading drift, and a closure from every fifth node
//! to the node beside it in the row before (what a robot sweeping a hall closes).

use mapping::pose_graph::{Edge, Kernel, PoseGraph};
use pose::Pose2;

const ROW: usize = 20;

fn truth(i: usize) -> Pose2 {
    let (row, along) = (i / ROW, i % ROW);
    let forward = row.is_multiple_of(2);
    let x = if forward { along } else { ROW - 1 - along } as f64 * 0.5;
    Pose2::new(x, row as f64, if forward { 0.0 } else { std::f64::consts::PI })
}

/// `nodes` nodes; every closure but the last two trusted (verified long ago), those two checked.
pub fn lawnmower(nodes: usize) -> PoseGraph {
    let mut graph = PoseGraph::default();
    let mut drifted = truth(0);
    for i in 0..nodes {
        if i > 0 {
            let step = truth(i - 1).between(&truth(i));
            drifted = drifted.compose(&Pose2::new(step.x_m * 1.01, step.y_m, step.yaw_rad + 0.002));
        }
        graph.add_node(drifted, i == 0);
        if i > 0 {
            graph.add_edge(Edge {
                from: i - 1,
                to: i,
                measured: truth(i - 1).between(&truth(i)),
                information: [[1e4, 0.0, 0.0], [0.0, 2.5e3, 0.0], [0.0, 0.0, 1e4]],
                kernel: Kernel::Trusted,
            });
        }
    }
    let closures: Vec<usize> = (ROW..nodes).step_by(5).collect();
    for (k, &i) in closures.iter().enumerate() {
        let (row, along) = (i / ROW, i % ROW);
        let beside = (row - 1) * ROW + (ROW - 1 - along);
        let checked = k + 2 >= closures.len();
        graph.add_edge(Edge {
            from: beside,
            to: i,
            measured: truth(beside).between(&truth(i)),
            information: [[1e3, 0.0, 0.0], [0.0, 1e3, 0.0], [0.0, 0.0, 1e3]],
            kernel: if checked {
                Kernel::Checked { chi2_gate: 16.3 }
            } else {
                Kernel::Trusted
            },
        });
    }
    graph
}
