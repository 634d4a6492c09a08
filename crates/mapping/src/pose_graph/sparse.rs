//! Block-sparse normal equations of a 2-D pose graph and their Cholesky solve (issue 32).
//!
//! A pose graph's Hessian has one 3×3 block per node on its diagonal and one per edge off it:
//! a route's chain plus its closures, a few blocks per row. The dense solve it replaced costs
//! O(n³) (a fleet's graph over a shift has thousands of nodes); this one orders the nodes by
//! minimum degree, so the factor fills in only where closures tie the chain back on itself,
//! and factors block by block: near-linear in the nodes for a route with local closures.
//! (`faer`'s sparse Cholesky was measured against it before choosing: BENCHMARKS.md.)

use crate::pose_filter::Mat3;
use std::collections::{BTreeSet, HashMap};

/// The normal equations `H δ = b` over `nodes` free nodes, H stored as its 3×3 blocks.
#[derive(Debug, Clone)]
pub struct BlockSystem {
    diagonal: Vec<Mat3>,
    /// Off-diagonal blocks `(i, j)` with `i > j`: `H[i][j]` (its transpose is `H[j][i]`).
    lower: HashMap<(usize, usize), Mat3>,
    rhs: Vec<[f64; 3]>,
}

/// The fill-reducing order and the factor's block pattern, reusable while the graph's
/// structure is unchanged (every Gauss-Newton iteration of one optimisation).
#[derive(Debug, Clone)]
pub struct Symbolic {
    /// `order[k]`: the node eliminated k-th.
    order: Vec<usize>,
    /// `position[node]`: where `node` is eliminated.
    position: Vec<usize>,
    /// For each eliminated position k: the later positions whose block in column k of the
    /// factor is non-zero, ascending.
    below: Vec<Vec<usize>>,
}

fn zero() -> Mat3 {
    [[0.0; 3]; 3]
}

fn add_into(target: &mut Mat3, block: &Mat3) {
    for r in 0..3 {
        for c in 0..3 {
            target[r][c] += block[r][c];
        }
    }
}

fn transpose(m: &Mat3) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| m[j][i]))
}

/// `a · bᵀ`.
fn mul_transposed(a: &Mat3, b: &Mat3) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[j][k]).sum()))
}

/// The lower-triangular Cholesky factor of a 3×3 block, or `None` if it is not positive definite.
fn cholesky3(m: &Mat3) -> Option<Mat3> {
    let mut l = zero();
    for j in 0..3 {
        let d = m[j][j] - (0..j).map(|k| l[j][k] * l[j][k]).sum::<f64>();
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        l[j][j] = d.sqrt();
        for i in j + 1..3 {
            l[i][j] = (m[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>()) / l[j][j];
        }
    }
    Some(l)
}

/// `x` with `L x = v` (L lower triangular).
fn forward3(l: &Mat3, v: &[f64; 3]) -> [f64; 3] {
    let mut x = [0.0; 3];
    for i in 0..3 {
        x[i] = (v[i] - (0..i).map(|k| l[i][k] * x[k]).sum::<f64>()) / l[i][i];
    }
    x
}

/// `x` with `Lᵀ x = v`.
fn backward3(l: &Mat3, v: &[f64; 3]) -> [f64; 3] {
    let mut x = [0.0; 3];
    for i in (0..3).rev() {
        x[i] = (v[i] - (i + 1..3).map(|k| l[k][i] * x[k]).sum::<f64>()) / l[i][i];
    }
    x
}

/// `B L⁻ᵀ` for a block B and a lower-triangular L: each row of B solved against L.
fn right_solve_transposed(b: &Mat3, l: &Mat3) -> Mat3 {
    std::array::from_fn(|r| forward3(l, &b[r]))
}

impl BlockSystem {
    /// Zero equations over `nodes` nodes.
    pub fn new(nodes: usize) -> Self {
        Self {
            diagonal: vec![zero(); nodes],
            lower: HashMap::new(),
            rhs: vec![[0.0; 3]; nodes],
        }
    }

    /// Free nodes.
    pub fn nodes(&self) -> usize {
        self.diagonal.len()
    }

    /// Adds `block` to `H[row][col]` (and its transpose to `H[col][row]`).
    pub fn add_block(&mut self, row: usize, col: usize, block: &Mat3) {
        use std::cmp::Ordering::*;
        match row.cmp(&col) {
            Equal => add_into(&mut self.diagonal[row], block),
            Greater => add_into(self.lower.entry((row, col)).or_insert_with(zero), block),
            Less => add_into(self.lower.entry((col, row)).or_insert_with(zero), &transpose(block)),
        }
    }

    /// Adds `v` to `b[node]`.
    pub fn add_rhs(&mut self, node: usize, v: &[f64; 3]) {
        for (target, add) in self.rhs[node].iter_mut().zip(v) {
            *target += add;
        }
    }

    /// Adds `value` to every diagonal entry (a Levenberg-style damping).
    pub fn damp(&mut self, value: f64) {
        for d in &mut self.diagonal {
            for (r, row) in d.iter_mut().enumerate() {
                row[r] += value;
            }
        }
    }

    /// H's entries on and below its diagonal as (row, column, value), scalar indices (3 per
    /// node): what another sparse solver takes.
    pub fn lower_triplets(&self) -> Vec<(usize, usize, f64)> {
        let mut out = Vec::with_capacity(6 * self.nodes() + 9 * self.lower.len());
        for (i, d) in self.diagonal.iter().enumerate() {
            for (r, row) in d.iter().enumerate() {
                out.extend(row[..=r].iter().enumerate().map(|(c, v)| (3 * i + r, 3 * i + c, *v)));
            }
        }
        for (&(i, j), m) in &self.lower {
            for (r, row) in m.iter().enumerate() {
                out.extend(row.iter().enumerate().map(|(c, v)| (3 * i + r, 3 * j + c, *v)));
            }
        }
        out
    }

    /// `b`, three entries per node.
    pub fn rhs(&self) -> Vec<f64> {
        self.rhs.iter().flatten().copied().collect()
    }

    /// The dense `H` (3n × 3n, row-major): a test's and a bench's oracle.
    pub fn to_dense(&self) -> Vec<f64> {
        let n = 3 * self.nodes();
        let mut h = vec![0.0; n * n];
        for (r, c, v) in self.lower_triplets() {
            h[r * n + c] = v;
            h[c * n + r] = v;
        }
        h
    }

    /// The minimum-degree order of this system's block graph and its factor's pattern.
    pub fn analyse(&self) -> Symbolic {
        let n = self.nodes();
        let mut adjacent: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); n];
        for &(i, j) in self.lower.keys() {
            adjacent[i].insert(j);
            adjacent[j].insert(i);
        }
        // Greedy minimum degree, ties by node: eliminating a node joins its neighbours.
        let mut queue: BTreeSet<(usize, usize)> = (0..n).map(|i| (adjacent[i].len(), i)).collect();
        let mut order = Vec::with_capacity(n);
        let mut neighbours_at_elimination: Vec<Vec<usize>> = vec![Vec::new(); n];
        while let Some((_, node)) = queue.pop_first() {
            let neighbours: Vec<usize> = std::mem::take(&mut adjacent[node]).into_iter().collect();
            for &a in &neighbours {
                queue.remove(&(adjacent[a].len(), a));
                adjacent[a].remove(&node);
                for &b in &neighbours {
                    if a != b {
                        adjacent[a].insert(b);
                    }
                }
                queue.insert((adjacent[a].len(), a));
            }
            neighbours_at_elimination[node] = neighbours;
            order.push(node);
        }
        let mut position = vec![0; n];
        for (k, &node) in order.iter().enumerate() {
            position[node] = k;
        }
        let below = order
            .iter()
            .map(|&node| {
                let mut later: Vec<usize> = neighbours_at_elimination[node].iter().map(|&a| position[a]).collect();
                later.sort_unstable();
                later
            })
            .collect();
        Symbolic { order, position, below }
    }

    /// δ with `H δ = b`, using `symbolic` (from [`BlockSystem::analyse`] of a system with
    /// this one's pattern); `None` when H is not positive definite or the result not finite.
    pub fn solve(&self, symbolic: &Symbolic) -> Option<Vec<[f64; 3]>> {
        let n = self.nodes();
        if symbolic.order.len() != n {
            return None;
        }
        // Column k of the factor: its diagonal block, then one block per `below[k]`.
        let mut diagonal: Vec<Mat3> = symbolic.order.iter().map(|&node| self.diagonal[node]).collect();
        let mut columns: Vec<Vec<Mat3>> = symbolic.below.iter().map(|rows| vec![zero(); rows.len()]).collect();
        for (&(i, j), block) in &self.lower {
            let (pi, pj) = (symbolic.position[i], symbolic.position[j]);
            let (row, col, block) = if pi > pj {
                (pi, pj, *block)
            } else {
                (pj, pi, transpose(block))
            };
            let slot = symbolic.below[col].binary_search(&row).ok()?;
            add_into(&mut columns[col][slot], &block);
        }
        // Right-looking: factor column k, then subtract its outer products from later columns.
        for k in 0..n {
            let l_kk = cholesky3(&diagonal[k])?;
            diagonal[k] = l_kk;
            let column: Vec<Mat3> = columns[k].iter().map(|b| right_solve_transposed(b, &l_kk)).collect();
            for (a, &row_a) in symbolic.below[k].iter().enumerate() {
                for (b, &row_b) in symbolic.below[k].iter().enumerate().take(a + 1) {
                    let update = mul_transposed(&column[a], &column[b]);
                    let target = if row_a == row_b {
                        &mut diagonal[row_a]
                    } else {
                        let slot = symbolic.below[row_b].binary_search(&row_a).ok()?;
                        &mut columns[row_b][slot]
                    };
                    for r in 0..3 {
                        for c in 0..3 {
                            target[r][c] -= update[r][c];
                        }
                    }
                }
            }
            columns[k] = column;
        }
        // L y = b (in elimination order), then Lᵀ x = y.
        let mut y: Vec<[f64; 3]> = symbolic.order.iter().map(|&node| self.rhs[node]).collect();
        for k in 0..n {
            y[k] = forward3(&diagonal[k], &y[k]);
            for (block, &row) in columns[k].iter().zip(&symbolic.below[k]) {
                for r in 0..3 {
                    y[row][r] -= (0..3).map(|c| block[r][c] * y[k][c]).sum::<f64>();
                }
            }
        }
        for k in (0..n).rev() {
            let mut v = y[k];
            for (block, &row) in columns[k].iter().zip(&symbolic.below[k]) {
                for c in 0..3 {
                    v[c] -= (0..3).map(|r| block[r][c] * y[row][r]).sum::<f64>();
                }
            }
            y[k] = backward3(&diagonal[k], &v);
        }
        let mut step = vec![[0.0; 3]; n];
        for (k, &node) in symbolic.order.iter().enumerate() {
            step[node] = y[k];
        }
        step.iter().flatten().all(|v| v.is_finite()).then_some(step)
    }

    /// Blocks the factor holds under `symbolic` (diagonal included): its fill.
    pub fn factor_blocks(symbolic: &Symbolic) -> usize {
        symbolic.below.iter().map(|b| b.len() + 1).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    /// A chain of `n` nodes with closures from every 7th node to one `reach` back: random
    /// positive-definite blocks (a deterministic generator).
    fn system(n: usize, reach: usize) -> BlockSystem {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % 10_000) as f64 / 10_000.0 - 0.5
        };
        let mut s = BlockSystem::new(n);
        let mut edge = |s: &mut BlockSystem, i: usize, j: usize| {
            // An edge adds [A −A; −A A] (one call sets both off-diagonal blocks): A = MMᵀ + I, so H stays positive definite.
            let m: Mat3 = std::array::from_fn(|_| std::array::from_fn(|_| next()));
            let mut a = mul_transposed(&m, &m);
            for (r, row) in a.iter_mut().enumerate() {
                row[r] += 1.0;
            }
            let minus: Mat3 = std::array::from_fn(|r| std::array::from_fn(|c| -a[r][c]));
            s.add_block(i, i, &a);
            s.add_block(j, j, &a);
            s.add_block(i, j, &minus);
        };
        for i in 1..n {
            edge(&mut s, i - 1, i);
        }
        for i in (reach..n).step_by(7) {
            edge(&mut s, i, i - reach);
        }
        // Anchor node 0 (a fixed neighbour), and a right-hand side.
        s.add_block(0, 0, &[[5.0, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, 0.0, 5.0]]);
        for i in 0..n {
            s.add_rhs(i, &[next(), next(), next()]);
        }
        s
    }

    fn dense_solution(s: &BlockSystem) -> Vec<f64> {
        let (h, b) = (s.to_dense(), s.rhs());
        let n = b.len();
        let h = DMatrix::from_row_slice(n, n, &h);
        h.cholesky()
            .expect("positive definite")
            .solve(&DVector::from_vec(b))
            .as_slice()
            .to_vec()
    }

    #[test]
    fn the_sparse_solve_matches_the_dense_one() {
        for (n, reach) in [(1, 1), (2, 1), (30, 5), (200, 40), (200, 150)] {
            let s = system(n, reach);
            let sparse: Vec<f64> = s
                .solve(&s.analyse())
                .unwrap_or_else(|| panic!("n {n} reach {reach}: no solution"))
                .into_iter()
                .flatten()
                .collect();
            let dense = dense_solution(&s);
            let worst = sparse
                .iter()
                .zip(&dense)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let scale = dense.iter().map(|v| v.abs()).fold(0.0, f64::max);
            assert!(
                worst <= 1e-9 * scale.max(1.0),
                "n {n} reach {reach}: differs by {worst:e}"
            );
        }
    }

    #[test]
    fn a_chain_with_local_closures_fills_in_little() {
        let s = system(2000, 20);
        let symbolic = s.analyse();
        let stored = s.lower.len() + s.nodes();
        let factor = BlockSystem::factor_blocks(&symbolic);
        assert!(
            factor < 6 * stored,
            "factor {factor} blocks against {stored} in H: the order should keep fill near-linear"
        );
    }

    #[test]
    fn an_indefinite_system_is_refused_not_solved() {
        let mut s = system(10, 3);
        s.add_block(4, 4, &[[-1e6, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]);
        assert!(s.solve(&s.analyse()).is_none());
    }
}
