//! Pose-graph solver benchmarks (issue 32): the block-sparse solve at 100, 1 000 and 10 000
//! nodes against the dense Cholesky it replaced (nalgebra, on the same normal equations; at
//! 10 000 nodes the dense matrix alone would be 7.2 GB, so it is not run), and a whole
//! optimisation with two new checked closures on a graph whose older closures are verified.
//! The graph: `support/lawnmower.rs`.
#![allow(clippy::expect_used)] // a benchmark: failing loudly is right

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::{DMatrix, DVector};
use std::hint::black_box;

#[path = "support/lawnmower.rs"]
mod lawnmower;
use lawnmower::lawnmower;

fn benches(c: &mut Criterion) {
    let mut group = c.benchmark_group("pose_graph_solve");
    group.sample_size(10);
    for nodes in [100usize, 1_000, 10_000] {
        let graph = lawnmower(nodes);
        let system = graph.current_normal_equations();
        group.bench_with_input(BenchmarkId::new("sparse_with_ordering", nodes), &system, |b, s| {
            b.iter(|| s.solve(&s.analyse()).expect("solves"))
        });
        let symbolic = system.analyse();
        group.bench_with_input(BenchmarkId::new("sparse_numeric_only", nodes), &system, |b, s| {
            b.iter(|| s.solve(black_box(&symbolic)).expect("solves"))
        });
        if nodes <= 1_000 {
            let (h, rhs) = (system.to_dense(), system.rhs());
            let n = rhs.len();
            let (h, rhs) = (DMatrix::from_row_slice(n, n, &h), DVector::from_vec(rhs));
            group.bench_with_input(BenchmarkId::new("dense_cholesky", nodes), &(h, rhs), |b, (h, rhs)| {
                b.iter(|| h.clone().cholesky().expect("positive definite").solve(rhs))
            });
        }
        group.bench_with_input(BenchmarkId::new("optimise_two_new_closures", nodes), &graph, |b, g| {
            b.iter(|| black_box(g.clone()).optimise(10))
        });
    }
    group.finish();
}

criterion_group!(pose_graph_benches, benches);
criterion_main!(pose_graph_benches);
