//! faer's sparse Cholesky against mapping's block solver (issue 32), on the lawnmower graph of
//! crates/mapping/benches/pose_graph.rs. Outside the workspace: `cargo run --release --manifest-path
//! docs/benchmarks/faer_comparison/Cargo.toml` (builds faer, ~4 min on 2 cores).
use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use std::time::Instant;

#[path = "../../../../crates/mapping/benches/support/lawnmower.rs"]
mod lawnmower;
use lawnmower::lawnmower;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}
fn main() {
    for nodes in [100usize, 1000, 10000] {
        let s = lawnmower(nodes).current_normal_equations();
        let rhs = s.rhs();
        let n = rhs.len();
        let triplets: Vec<Triplet<usize, usize, f64>> = s
            .lower_triplets()
            .into_iter()
            .map(|(r, c, v)| Triplet::new(r, c, v))
            .collect();
        let reps = if nodes >= 10000 { 11 } else { 51 };
        let mut ours = Vec::new();
        let mut x_ours = Vec::new();
        for _ in 0..reps {
            let t = Instant::now();
            x_ours = s.solve(&s.analyse()).unwrap();
            ours.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let mut theirs = Vec::new();
        let mut worst = 0.0f64;
        for _ in 0..reps {
            let t = Instant::now();
            let a = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets).unwrap();
            let llt = a.as_ref().sp_cholesky(faer::Side::Lower).unwrap();
            let b = faer::Mat::<f64>::from_fn(n, 1, |i, _| rhs[i]);
            let x = llt.solve(&b);
            theirs.push(t.elapsed().as_secs_f64() * 1e3);
            worst = (0..n)
                .map(|i| (x[(i, 0)] - x_ours[i / 3][i % 3]).abs())
                .fold(0.0, f64::max);
        }
        let a = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets).unwrap();
        let symbolic = faer::sparse::linalg::solvers::SymbolicLlt::try_new(a.symbolic(), faer::Side::Lower).unwrap();
        let ours_symbolic = s.analyse();
        let mut faer_num = Vec::new();
        let mut ours_num = Vec::new();
        for _ in 0..reps {
            let t = Instant::now();
            let llt = faer::sparse::linalg::solvers::Llt::try_new_with_symbolic(
                symbolic.clone(),
                a.as_ref(),
                faer::Side::Lower,
            )
            .unwrap();
            let b = faer::Mat::<f64>::from_fn(n, 1, |i, _| rhs[i]);
            let _x = llt.solve(&b);
            faer_num.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            let _x = s.solve(&ours_symbolic).unwrap();
            ours_num.push(t.elapsed().as_secs_f64() * 1e3);
        }
        println!(
            "{nodes} nodes numeric only (symbolic reused): ours {:.3} ms, faer {:.3} ms, ratio {:.2}",
            median(ours_num.clone()),
            median(faer_num.clone()),
            median(faer_num) / median(ours_num)
        );
        println!(
            "{nodes} nodes: ours {:.3} ms, faer (build + symbolic + numeric + solve) {:.3} ms, ratio {:.2}, max |dx| {worst:e}",
            median(ours.clone()),
            median(theirs.clone()),
            median(theirs) / median(ours)
        );
    }
}
