//! A 2-D pose graph: nodes are poses (a submap's origin, say), edges are relative-pose
//! measurements with their information — odometry between consecutive nodes, verified loop
//! closures between a node and one seen long before. Optimised by Gauss-Newton on block-sparse
//! normal equations ([`BlockSystem`]: minimum-degree order, block Cholesky), so a fleet's graph
//! of thousands of nodes costs near-linear time, not the dense solve's cube.
//! A closure edge is *checked*: after an optimisation each new closure is judged by how much the
//! graph's χ² falls without it; the worst offender beyond its gate is switched off and the graph
//! optimised again — a consistency check that keeps one wrong closure from bending the map. (A
//! dynamic covariance scaling kernel was tried first: it judges a closure by its error *before*
//! the graph has absorbed it, and switched off every true closure after a long drift. A gate on
//! the closure's own χ² after optimisation was tried next: an overconfident closure is always met
//! exactly and its error pushed into the chain, so it never fails.)

use crate::pose_filter::Mat3;
use pose::{Pose2, wrap_angle};

mod sparse;
pub use sparse::{BlockSystem, Symbolic};

/// How an edge's error is weighted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kernel {
    /// Squared error: trusted as measured (odometry).
    Trusted,
    /// Checked against the rest of the graph: switched off when removing it lowers the
    /// optimised graph's χ² by more than the gate.
    Checked {
        /// The χ² gate (3 degrees of freedom: 16.3 is the 99.9 % quantile).
        chi2_gate: f64,
    },
}

/// One relative-pose measurement: node `to`'s pose seen from node `from`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// The node the measurement is taken from.
    pub from: usize,
    /// The node measured.
    pub to: usize,
    /// `to`'s pose in `from`'s frame.
    pub measured: Pose2,
    /// Its information (inverse covariance) over (x, y, yaw) in `from`'s frame.
    pub information: Mat3,
    /// Its kernel.
    pub kernel: Kernel,
}

/// The result of one optimisation.
#[derive(Debug, Clone, PartialEq)]
pub struct Optimised {
    /// Gauss-Newton iterations run.
    pub iterations: usize,
    /// Checked edges switched off by this optimisation.
    pub rejected: Vec<usize>,
    /// Weighted squared error before and after.
    pub chi2_before: f64,
    /// After.
    pub chi2_after: f64,
}

/// Nodes (poses; some held fixed to anchor the graph) and the edges between them.
#[derive(Debug, Clone, Default)]
pub struct PoseGraph {
    /// The current estimate of each node.
    pub poses: Vec<Pose2>,
    fixed: Vec<bool>,
    /// Every edge.
    pub edges: Vec<Edge>,
    /// Whether each edge takes part (a checked edge the graph contradicts is switched off).
    pub active: Vec<bool>,
    verified: Vec<bool>,
}

/// An edge's error in the measurement's frame and its Jacobians in `from` and `to`.
struct Linearised {
    error: [f64; 3],
    d_from: Mat3,
    d_to: Mat3,
    /// The information rotated into the measurement's frame.
    information: Mat3,
}

fn rotation(yaw_rad: f64) -> Mat3 {
    let (s, c) = yaw_rad.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

fn transpose(m: &Mat3) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| m[j][i]))
}

fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    crate::pose_filter::mul(a, b)
}

fn quadratic(m: &Mat3, v: &[f64; 3]) -> f64 {
    (0..3).map(|i| (0..3).map(|j| v[i] * m[i][j] * v[j]).sum::<f64>()).sum()
}

impl Edge {
    fn linearise(&self, a: &Pose2, b: &Pose2) -> Linearised {
        // e = [R_zᵀ (R_aᵀ (t_b − t_a) − t_z); θ_b − θ_a − θ_z]  (Grisetti et al., 2010).
        let (dx, dy) = (b.x_m - a.x_m, b.y_m - a.y_m);
        let (sa, ca) = a.yaw_rad.sin_cos();
        let (sz, cz) = self.measured.yaw_rad.sin_cos();
        let local = (ca * dx + sa * dy, -sa * dx + ca * dy);
        let (ex, ey) = (local.0 - self.measured.x_m, local.1 - self.measured.y_m);
        let error = [
            cz * ex + sz * ey,
            -sz * ex + cz * ey,
            wrap_angle(b.yaw_rad - a.yaw_rad - self.measured.yaw_rad),
        ];
        let rzt = transpose(&rotation(self.measured.yaw_rad));
        let rat = transpose(&rotation(a.yaw_rad));
        let rzt_rat = mul(&rzt, &rat);
        // ∂(R_aᵀ d)/∂θ_a = (−sa dx + ca dy, −ca dx − sa dy).
        let d_theta = [-sa * dx + ca * dy, -ca * dx - sa * dy];
        let dt = [
            rzt[0][0] * d_theta[0] + rzt[0][1] * d_theta[1],
            rzt[1][0] * d_theta[0] + rzt[1][1] * d_theta[1],
        ];
        let d_from = [
            [-rzt_rat[0][0], -rzt_rat[0][1], dt[0]],
            [-rzt_rat[1][0], -rzt_rat[1][1], dt[1]],
            [0.0, 0.0, -1.0],
        ];
        let d_to = [
            [rzt_rat[0][0], rzt_rat[0][1], 0.0],
            [rzt_rat[1][0], rzt_rat[1][1], 0.0],
            [0.0, 0.0, 1.0],
        ];
        // The error is expressed in the measurement's frame; the information is in `from`'s.
        let rz = rotation(self.measured.yaw_rad);
        let information = mul(&mul(&rzt, &self.information), &rz);
        Linearised {
            error,
            d_from,
            d_to,
            information,
        }
    }

    fn chi2(&self, a: &Pose2, b: &Pose2) -> f64 {
        let l = self.linearise(a, b);
        quadratic(&l.information, &l.error)
    }
}

impl PoseGraph {
    /// Adds a node at `pose`; a fixed node anchors the graph and never moves.
    pub fn add_node(&mut self, pose: Pose2, fixed: bool) -> usize {
        self.poses.push(pose);
        self.fixed.push(fixed);
        self.poses.len() - 1
    }

    /// Adds an edge between existing nodes.
    ///
    /// # Panics
    /// If either node does not exist (a caller's bug, not an input).
    pub fn add_edge(&mut self, edge: Edge) {
        assert!(
            edge.from < self.poses.len() && edge.to < self.poses.len(),
            "edge {}→{} names a node the graph does not have ({} nodes)",
            edge.from,
            edge.to,
            self.poses.len()
        );
        self.verified.push(edge.kernel == Kernel::Trusted);
        self.edges.push(edge);
        self.active.push(true);
    }

    /// `optimised` (a copy of this graph's first `nodes` nodes and `edges` edges, optimised
    /// and with edges added) followed by this graph's later nodes, moved by `moved_by` (world
    /// frame, applied on the left), and its later edges.
    pub fn rebased_on(&self, mut optimised: PoseGraph, nodes: usize, edges: usize, moved_by: &Pose2) -> PoseGraph {
        for i in nodes..self.poses.len() {
            optimised.poses.push(moved_by.compose(&self.poses[i]));
            optimised.fixed.push(self.fixed[i]);
        }
        for i in edges..self.edges.len() {
            optimised.edges.push(self.edges[i]);
            optimised.active.push(self.active[i]);
            optimised.verified.push(self.verified[i]);
        }
        optimised
    }

    /// Holds nodes `nodes` where they are from now on (a long shift's old submaps, issue 29)
    /// and drops the edges between two fixed nodes: they no longer move anything, and the
    /// solver's system then only grows with the nodes that can still move.
    pub fn fix_nodes(&mut self, nodes: impl IntoIterator<Item = usize>) {
        for n in nodes {
            if let Some(f) = self.fixed.get_mut(n) {
                *f = true;
            }
        }
        let keep: Vec<bool> = (self.edges.iter())
            .map(|e| !(self.fixed[e.from] && self.fixed[e.to]))
            .collect();
        let mut k = keep.iter();
        self.edges.retain(|_| *k.next().unwrap_or(&true));
        let mut k = keep.iter();
        self.active.retain(|_| *k.next().unwrap_or(&true));
        let mut k = keep.iter();
        self.verified.retain(|_| *k.next().unwrap_or(&true));
    }

    /// Nodes that can move.
    pub fn free_nodes(&self) -> usize {
        self.fixed.iter().filter(|f| !**f).count()
    }

    /// Edge `i`'s χ² at the current poses.
    pub fn edge_chi2(&self, i: usize) -> f64 {
        let e = &self.edges[i];
        e.chi2(&self.poses[e.from], &self.poses[e.to])
    }

    /// χ² of the active edges.
    pub fn chi2(&self) -> f64 {
        (0..self.edges.len())
            .filter(|&i| self.active[i])
            .map(|i| self.edge_chi2(i))
            .sum()
    }

    /// Optimises, then tests each checked edge not yet verified: how much lower the graph's χ²
    /// would be without it (re-optimised). The edge whose removal helps most is switched off if
    /// that exceeds its gate, and the round repeats; once none fails, the checked edges left are
    /// verified and not tested again. Each Gauss-Newton run stops after `max_iterations`.
    pub fn optimise(&mut self, max_iterations: usize) -> Optimised {
        let chi2_before = self.chi2();
        let mut iterations = 0;
        let mut rejected = Vec::new();
        loop {
            iterations += self.gauss_newton(max_iterations);
            let total = self.chi2();
            let mut worst: Option<(usize, f64)> = None;
            for i in (0..self.edges.len()).filter(|&i| self.active[i] && !self.verified[i]) {
                let Kernel::Checked { chi2_gate } = self.edges[i].kernel else {
                    continue;
                };
                let mut without = self.clone();
                without.active[i] = false;
                iterations += without.gauss_newton(max_iterations);
                let ratio = (total - without.chi2()) / chi2_gate;
                if worst.is_none_or(|(_, r)| ratio > r) {
                    worst = Some((i, ratio));
                }
            }
            match worst {
                Some((i, ratio)) if ratio > 1.0 => {
                    self.active[i] = false;
                    rejected.push(i);
                }
                _ => break,
            }
        }
        for (verified, active) in self.verified.iter_mut().zip(&self.active) {
            *verified |= *active;
        }
        Optimised {
            iterations,
            rejected,
            chi2_before,
            chi2_after: self.chi2(),
        }
    }

    /// Gauss-Newton until the step is below 10 µm / 10 µrad or `max_iterations` ran; returns
    /// the iterations run. Fixed nodes stay; if no node is fixed, the first is. The graph's
    /// structure is the same in every iteration, so its fill-reducing order is found once.
    fn gauss_newton(&mut self, max_iterations: usize) -> usize {
        let (slot, free) = self.free_slots();
        let mut symbolic = None;
        let mut iterations = 0;
        while iterations < max_iterations && free > 0 {
            iterations += 1;
            let system = self.normal_equations(&slot, free);
            let symbolic = symbolic.get_or_insert_with(|| system.analyse());
            let Some(step) = system.solve(symbolic) else {
                break;
            };
            for (i, s) in slot.iter().enumerate() {
                if let Some(k) = s {
                    let p = &mut self.poses[i];
                    let d = step[*k];
                    *p = Pose2::new(p.x_m + d[0], p.y_m + d[1], wrap_angle(p.yaw_rad + d[2]));
                }
            }
            if step.iter().flatten().all(|v| v.abs() < 1e-5) {
                break;
            }
        }
        iterations
    }

    /// Each node's block among the free ones (`None`: fixed), and how many are free.
    fn free_slots(&self) -> (Vec<Option<usize>>, usize) {
        let mut slot = vec![None; self.poses.len()];
        let mut free = 0;
        let anchor_first = !self.fixed.iter().any(|&f| f);
        for (i, s) in slot.iter_mut().enumerate() {
            if !(self.fixed[i] || (anchor_first && i == 0)) {
                *s = Some(free);
                free += 1;
            }
        }
        (slot, free)
    }

    /// The current linearisation's normal equations over the free nodes (the active edges;
    /// a 10⁻⁹ damping keeps a gauge-free direction from making it singular).
    pub fn current_normal_equations(&self) -> BlockSystem {
        let (slot, free) = self.free_slots();
        self.normal_equations(&slot, free)
    }

    fn normal_equations(&self, slot: &[Option<usize>], free: usize) -> BlockSystem {
        let mut system = BlockSystem::new(free);
        for (e, _) in self.edges.iter().zip(&self.active).filter(|(_, a)| **a) {
            let l = e.linearise(&self.poses[e.from], &self.poses[e.to]);
            let blocks = [(slot[e.from], &l.d_from), (slot[e.to], &l.d_to)];
            for &(si, ji) in &blocks {
                let Some(si) = si else { continue };
                let jt_omega = mul(&transpose(ji), &l.information);
                let g: [f64; 3] = std::array::from_fn(|r| -(0..3).map(|c| jt_omega[r][c] * l.error[c]).sum::<f64>());
                system.add_rhs(si, &g);
                for &(sj, jj) in &blocks {
                    let Some(sj) = sj else { continue };
                    if sj <= si {
                        system.add_block(si, sj, &mul(&jt_omega, jj));
                    }
                }
            }
        }
        system.damp(1e-9);
        system
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose_filter::diag;

    /// A square loop, 4 m a side, 40 nodes; the odometry turns 2.9° too far at each corner and
    /// drifts 2 cm per step sideways.
    fn square_loop() -> (Vec<Pose2>, Vec<Pose2>) {
        let mut truth = vec![Pose2::new(0.0, 0.0, 0.0)];
        let mut odometry = vec![Pose2::new(0.0, 0.0, 0.0)];
        for k in 1..40usize {
            let corner = k.is_multiple_of(10);
            let step = if corner {
                Pose2::new(0.4, 0.0, std::f64::consts::FRAC_PI_2)
            } else {
                Pose2::new(0.4, 0.0, 0.0)
            };
            let noisy = Pose2::new(
                step.x_m,
                step.y_m + 0.02,
                step.yaw_rad + if corner { 0.05 } else { 0.0 },
            );
            truth.push(truth[k - 1].compose(&step));
            odometry.push(odometry[k - 1].compose(&noisy));
        }
        (truth, odometry)
    }

    /// A checked closure edge, σ 1 cm / 0.6°.
    fn closure(from: usize, to: usize, measured: Pose2) -> Edge {
        Edge {
            from,
            to,
            measured,
            information: diag(1e4, 1e4, 1e4),
            kernel: Kernel::Checked { chi2_gate: 16.3 },
        }
    }

    /// RMS position error.
    fn error_m(a: &[Pose2], b: &[Pose2]) -> f64 {
        crate::trajectory_metrics(a, b).ate_rmse_m
    }

    fn odometry_graph(odometry: &[Pose2]) -> PoseGraph {
        let mut graph = PoseGraph::default();
        for (k, p) in odometry.iter().enumerate() {
            graph.add_node(*p, k == 0);
            if k > 0 {
                // σ 5 mm along, 2 cm across, yaw 0.6° (2.9° at a corner).
                let yaw_sigma = if k.is_multiple_of(10) { 0.05 } else { 0.01 };
                graph.add_edge(Edge {
                    from: k - 1,
                    to: k,
                    measured: odometry[k - 1].between(p),
                    information: diag(4e4, 2500.0, 1.0 / (yaw_sigma * yaw_sigma)),
                    kernel: Kernel::Trusted,
                });
            }
        }
        graph
    }

    #[test]
    fn a_true_loop_closure_pulls_the_drifted_loop_back() {
        let (truth, odometry) = square_loop();
        let mut graph = odometry_graph(&odometry);
        let before = error_m(&graph.poses, &truth);
        // The robot recognises where it started: node 39 seen from node 0, as it truly is.
        graph.add_edge(closure(0, 39, truth[0].between(&truth[39])));
        let result = graph.optimise(20);
        let after = error_m(&graph.poses, &truth);
        assert!(before > 0.3, "the odometry drifts: {before}");
        // A constant sideways drift leaves a bow between the closed ends: about half stays.
        assert!(after < 0.6 * before, "RMS before {before:.3} m, after {after:.3} m");
        let end = &graph.poses[39];
        assert!(
            (end.x_m - truth[39].x_m).hypot(end.y_m - truth[39].y_m) < 0.05,
            "{end:?}"
        );
        assert!(result.chi2_after < result.chi2_before, "{result:?}");
        assert!(
            result.rejected.is_empty() && graph.active[39],
            "a consistent closure stays: {result:?}"
        );
    }

    #[test]
    fn a_wrong_closure_is_switched_off_and_barely_moves_the_graph() {
        let (truth, odometry) = square_loop();
        let mut graph = odometry_graph(&odometry);
        // A true closure, and a false one: node 25 "recognised" 2 m from where it is.
        graph.add_edge(closure(0, 39, truth[0].between(&truth[39])));
        let wrong = truth[5].between(&truth[25]).compose(&Pose2::new(2.0, 0.0, 0.3));
        graph.add_edge(closure(5, 25, wrong));
        let result = graph.optimise(30);
        let after = error_m(&graph.poses, &truth);
        assert_eq!(result.rejected, vec![40], "{result:?}");
        assert!(after < 0.2, "RMS error with a wrong closure {after:.3} m");
        // Without the kernel the wrong closure drags the graph far off.
        let mut trusting = odometry_graph(&odometry);
        trusting.add_edge(Edge {
            kernel: Kernel::Trusted,
            ..graph.edges[39]
        });
        trusting.add_edge(Edge {
            kernel: Kernel::Trusted,
            ..graph.edges[40]
        });
        trusting.optimise(30);
        assert!(error_m(&trusting.poses, &truth) > 2.0 * after, "the kernel mattered");
    }

    #[test]
    fn fixed_nodes_stay_their_edges_between_them_go_and_the_rest_still_closes_the_loop() {
        let (truth, odometry) = square_loop();
        let mut graph = odometry_graph(&odometry);
        let n = truth.len();
        let edges = graph.edges.len();
        // The first ten nodes held where the odometry put them (it drifts little that early).
        graph.fix_nodes(0..10);
        assert_eq!(graph.free_nodes(), n - 10);
        assert_eq!(graph.edges.len(), edges - 9, "the 9 chain edges between fixed nodes go");
        let held: Vec<Pose2> = graph.poses[..10].to_vec();
        graph.add_edge(closure(0, n - 1, truth[0].between(&truth[n - 1])));
        let before = error_m(&graph.poses, &truth);
        graph.optimise(20);
        assert_eq!(&graph.poses[..10], held.as_slice(), "fixed nodes do not move");
        let after = error_m(&graph.poses, &truth);
        // The fixed nodes keep their drift (9 cm sideways by node 9), so less is corrected
        // than when every node moves; the rest still comes a good way back.
        assert!(
            after < 0.6 * before,
            "the closure still pulls the loop in: {before:.3} → {after:.3} m"
        );
    }

    #[test]
    fn an_odometry_only_graph_is_already_optimal() {
        let (_, odometry) = square_loop();
        let mut graph = odometry_graph(&odometry);
        let result = graph.optimise(5);
        assert!(
            result.chi2_before < 1e-12 && error_m(&graph.poses, &odometry) < 1e-9,
            "{result:?}"
        );
    }
}
