//! A small dense LU factorisation with partial pivoting (Doolittle, row interchanges), for the
//! k × k iteration matrices of the Rosenbrock method (k = 2n, 8 for the paper's arm).
//!
//! Golub & Van Loan, *Matrix Computations*, 4th ed., Algorithm 3.4.1 (Gaussian elimination with
//! partial pivoting, `PA = LU`) and 3.1.1-3.1.2 (forward and back substitution). Row-major
//! storage in one reused buffer: no allocation per factorisation, and the loops run over
//! contiguous rows. It replaces nalgebra's general `LU` on this hot path (about 10 % of a PBASC
//! run, `docs/performance.md`).

/// `P A = L U` of a square matrix: L unit lower triangular and U upper triangular, packed in
/// one row-major buffer, and the row interchanges.
#[derive(Clone, Debug, Default)]
pub(crate) struct DenseLu {
    k: usize,
    /// Row-major: U on and above the diagonal, L's multipliers below.
    a: Vec<f64>,
    /// The interchanges of Algorithm 3.4.1 (`piv` there, 0-based): at column c, row c was
    /// swapped with row `piv[c]` >= c. Applied in order to b they give P b.
    piv: Vec<usize>,
}

/// The largest k with a fixed-size path: for k ≤ `FIXED_MAX` the loops run over compile-time
/// bounds, so the compiler unrolls them and drops every bounds check; larger k take the general
/// loops. Both compute the same operations in the same order (bit-identical results).
const FIXED_MAX: usize = 8;

impl DenseLu {
    /// Factorises the k × k matrix that `fill` writes, row-major, into the buffer it receives
    /// (k·k entries; not called for k = 0). Returns `false` if a pivot is zero or not finite (the matrix is singular
    /// to working precision).
    pub(crate) fn factor(&mut self, k: usize, fill: impl FnOnce(&mut [f64])) -> bool {
        self.k = k;
        self.a.resize(k * k, 0.0);
        self.piv.resize(k, 0);
        if k == 0 {
            return true;
        }
        let (a, piv) = (&mut self.a[..k * k], &mut self.piv[..k]);
        fill(a);
        match k {
            1 => factor_fixed::<1>(a, piv),
            2 => factor_fixed::<2>(a, piv),
            3 => factor_fixed::<3>(a, piv),
            4 => factor_fixed::<4>(a, piv),
            5 => factor_fixed::<5>(a, piv),
            6 => factor_fixed::<6>(a, piv),
            7 => factor_fixed::<7>(a, piv),
            8 => factor_fixed::<8>(a, piv),
            _ => (0..k).all(|c| eliminate(a, piv, k, c)),
        }
    }

    /// Solves `A x = b` in place (`b` of length k), with the last factorisation.
    #[cfg(test)]
    pub(crate) fn solve(&self, b: &mut [f64]) {
        assert_eq!(
            b.len(),
            self.k,
            "right-hand side length differs from the matrix size"
        );
        self.solve_bordered(b, 1.0, &[]);
    }

    /// Solves the block lower triangular system [[A, 0], [−C, I/β]] x = b in place, A the
    /// factorised k × k matrix, C an m × k block given as `beta_c` = β C (row-major), `b` of
    /// length k + m: x₁ = A⁻¹ b₁ by forward and back substitution, then x₂ = β b₂ + (β C) x₁,
    /// each row summed left to right from β b₂,i.
    pub(crate) fn solve_bordered(&self, b: &mut [f64], beta: f64, beta_c: &[f64]) {
        let k = self.k;
        assert_eq!(
            beta_c.len(),
            (b.len() - k) * k,
            "right-hand side length differs from the block sizes"
        );
        let (a, piv) = (&self.a[..k * k], &self.piv[..k]);
        let (top, low) = b.split_at_mut(k);
        match k {
            1 => solve_fixed::<1>(a, piv, top, low, beta, beta_c),
            2 => solve_fixed::<2>(a, piv, top, low, beta, beta_c),
            3 => solve_fixed::<3>(a, piv, top, low, beta, beta_c),
            4 => solve_fixed::<4>(a, piv, top, low, beta, beta_c),
            5 => solve_fixed::<5>(a, piv, top, low, beta, beta_c),
            6 => solve_fixed::<6>(a, piv, top, low, beta, beta_c),
            7 => solve_fixed::<7>(a, piv, top, low, beta, beta_c),
            8 => solve_fixed::<8>(a, piv, top, low, beta, beta_c),
            _ => {
                solve_general(a, piv, k, top);
                if k == 0 {
                    low.iter_mut().for_each(|v| *v *= beta);
                    return;
                }
                for (v, row) in low.iter_mut().zip(beta_c.chunks_exact(k)) {
                    let mut s = beta * *v;
                    for (c, x) in row.iter().zip(top.iter()) {
                        s += c * x;
                    }
                    *v = s;
                }
            }
        }
    }
}

/// Column c of Algorithm 3.4.1 on the row-major k × k matrix `a`: pivot search, row
/// interchange (recorded in `piv[c]`), multipliers l_rc = a_rc / a_cc stored in place of
/// a_rc, and the rank-1 update of the trailing block. `false` if the pivot is zero or not
/// finite. With `k` and `c` compile-time constants (from [`factor_fixed`]) every loop has a
/// constant trip count.
#[inline(always)]
fn eliminate(a: &mut [f64], piv: &mut [usize], k: usize, c: usize) -> bool {
    let a = &mut a[..k * k];
    // Pivot: the largest |a[r][c]| for r >= c (the first one on ties).
    let mut p = c;
    let mut best = a[c * k + c].abs();
    for r in (c + 1)..k {
        let v = a[r * k + c].abs();
        if v > best {
            best = v;
            p = r;
        }
    }
    if best == 0.0 || !best.is_finite() {
        return false;
    }
    piv[c] = p;
    if p != c {
        let (lo, hi) = a.split_at_mut(p * k);
        lo[c * k..(c + 1) * k].swap_with_slice(&mut hi[..k]);
    }
    let (top, rest) = a.split_at_mut((c + 1) * k);
    let pivot_row = &top[c * k..];
    let d = pivot_row[c];
    for row in rest.chunks_exact_mut(k) {
        let m = row[c] / d;
        row[c] = m;
        if m != 0.0 {
            for (x, u) in row[c + 1..].iter_mut().zip(&pivot_row[c + 1..]) {
                *x -= m * u;
            }
        }
    }
    true
}

/// [`eliminate`] for columns 0..K with K and each column index known at compile time (the
/// calls for c ≥ K are dead and vanish).
fn factor_fixed<const K: usize>(a: &mut [f64], piv: &mut [usize]) -> bool {
    const { assert!(K <= FIXED_MAX) };
    #[inline(always)]
    fn col<const K: usize, const C: usize>(a: &mut [f64], piv: &mut [usize]) -> bool {
        C >= K || eliminate(a, piv, K, C)
    }
    col::<K, 0>(a, piv)
        && col::<K, 1>(a, piv)
        && col::<K, 2>(a, piv)
        && col::<K, 3>(a, piv)
        && col::<K, 4>(a, piv)
        && col::<K, 5>(a, piv)
        && col::<K, 6>(a, piv)
        && col::<K, 7>(a, piv)
}

/// Forward and back substitution (Golub & Van Loan Algorithms 3.1.1 and 3.1.2, row-oriented)
/// for a fixed K: `y` lives in registers and the loops unroll. Same operations, in the same
/// order, as [`solve_general`].
#[allow(clippy::needless_range_loop)] // index notation, as in the algorithms
fn solve_fixed<const K: usize>(
    a: &[f64],
    piv: &[usize],
    b: &mut [f64],
    low: &mut [f64],
    beta: f64,
    beta_c: &[f64],
) {
    let (a, piv, b) = (&a[..K * K], &piv[..K], &mut b[..K]);
    for (c, &p) in piv.iter().enumerate() {
        b.swap(c, p);
    }
    let mut y = [0.0; K];
    y.copy_from_slice(b);
    // L y = P b (unit diagonal).
    for i in 1..K {
        let mut s = 0.0;
        for j in 0..i {
            s += a[i * K + j] * y[j];
        }
        y[i] -= s;
    }
    // U x = y.
    for i in (0..K).rev() {
        let mut s = 0.0;
        for j in (i + 1)..K {
            s += a[i * K + j] * y[j];
        }
        y[i] = (y[i] - s) / a[i * K + i];
    }
    b.copy_from_slice(&y);
    // The bordered rows, as in [`DenseLu::solve_bordered`]'s general branch.
    for (v, row) in low.iter_mut().zip(beta_c.chunks_exact(K)) {
        let mut s = beta * *v;
        for j in 0..K {
            s += row[j] * y[j];
        }
        *v = s;
    }
}

/// Forward and back substitution for any k, in place in `b`.
fn solve_general(a: &[f64], piv: &[usize], k: usize, b: &mut [f64]) {
    for (c, &p) in piv.iter().enumerate() {
        b.swap(c, p);
    }
    if k == 0 {
        return;
    }
    // L y = P b (unit diagonal).
    for (i, row) in a.chunks_exact(k).enumerate().skip(1) {
        let (done, cur) = b.split_at_mut(i);
        let mut s = 0.0;
        for (l, v) in row[..i].iter().zip(done.iter()) {
            s += l * v;
        }
        cur[0] -= s;
    }
    // U x = y.
    for (i, row) in a.chunks_exact(k).enumerate().rev() {
        let (cur, later) = b.split_at_mut(i + 1);
        let mut s = 0.0;
        for (u, v) in row[i + 1..].iter().zip(later.iter()) {
            s += u * v;
        }
        cur[i] = (cur[i] - s) / row[i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn residual(m: &DMatrix<f64>, x: &[f64], b: &DVector<f64>) -> f64 {
        (m * DVector::from_column_slice(x) - b).amax()
    }

    /// Factorises the k × k matrix with entries `entry(i, j)`.
    fn factor_fn(lu: &mut DenseLu, k: usize, entry: impl Fn(usize, usize) -> f64) -> bool {
        lu.factor(k, |a| {
            for (idx, v) in a.iter_mut().enumerate() {
                *v = entry(idx / k, idx % k);
            }
        })
    }

    #[test]
    fn solves_random_systems_to_rounding_and_agrees_with_nalgebra() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut lu = DenseLu::default();
        for k in 1..=12 {
            for _ in 0..20 {
                let m = DMatrix::from_fn(k, k, |_, _| rng.random_range(-1.0..1.0));
                let b = DVector::from_fn(k, |_, _| rng.random_range(-1.0..1.0));
                assert!(factor_fn(&mut lu, k, |i, j| m[(i, j)]));
                let mut x = b.as_slice().to_vec();
                lu.solve(&mut x);
                let reference = m.clone().lu().solve(&b).expect("nonsingular");
                let scale = reference.amax().max(1.0);
                assert!(
                    residual(&m, &x, &b) < 1e-10 * scale,
                    "k = {k}: residual {}",
                    residual(&m, &x, &b)
                );
                let diff = (DVector::from_column_slice(&x) - &reference).amax();
                assert!(
                    diff < 1e-9 * scale,
                    "k = {k}: differs from nalgebra by {diff}"
                );
            }
        }
    }

    #[test]
    fn pivots_where_elimination_without_pivoting_fails() {
        // a[0][0] = 0: unpivoted elimination divides by zero; the solution is (2, 1).
        let m = [[0.0, 1.0], [1.0, 1.0]];
        let mut lu = DenseLu::default();
        assert!(factor_fn(&mut lu, 2, |i, j| m[i][j]));
        let mut x = vec![1.0, 3.0];
        lu.solve(&mut x);
        assert_eq!(x, vec![2.0, 1.0]);
    }

    #[test]
    fn a_singular_matrix_is_reported() {
        let mut lu = DenseLu::default();
        assert!(!factor_fn(&mut lu, 2, |i, _| if i == 0 {
            1.0
        } else {
            2.0
        } * 0.0));
        assert!(!factor_fn(&mut lu, 3, |i, j| (i + j) as f64)); // rank 2
        assert!(!factor_fn(&mut lu, 1, |_, _| f64::NAN));
    }

    /// The fixed-size paths (k ≤ FIXED_MAX) and the general loops do the same operations in the
    /// same order: equal to the last bit, including pivoting, zero multipliers and failures.
    #[test]
    fn fixed_size_paths_are_bit_identical_to_the_general_loops() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut lu = DenseLu::default();
        for k in 1..=FIXED_MAX {
            for trial in 0..50 {
                let mut m: Vec<f64> = (0..k * k).map(|_| rng.random_range(-1.0..1.0)).collect();
                // Exact zeros (skipped multipliers) and, sometimes, a zero column (singular).
                for v in m.iter_mut().step_by(3) {
                    *v = 0.0;
                }
                if trial % 10 == 9 {
                    for i in 0..k {
                        m[i * k + trial % k] = 0.0;
                    }
                }
                let ok = lu.factor(k, |a| a.copy_from_slice(&m));
                let mut a = m.clone();
                let mut piv = vec![0; k];
                let ok_general = (0..k).all(|c| eliminate(&mut a, &mut piv, k, c));
                assert_eq!(ok, ok_general, "k = {k}");
                if !ok {
                    continue;
                }
                assert_eq!(piv, lu.piv, "k = {k}");
                assert!(a.iter().zip(&lu.a).all(|(x, y)| x.to_bits() == y.to_bits()));
                let b: Vec<f64> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
                let (mut x, mut x_general) = (b.clone(), b);
                lu.solve(&mut x);
                solve_general(&a, &piv, k, &mut x_general);
                assert!(
                    x.iter()
                        .zip(&x_general)
                        .all(|(x, y)| x.to_bits() == y.to_bits())
                );
            }
        }
    }

    /// The bordered rows: x₂ = β b₂ + (β C) x₁, on both the fixed-size and the general path,
    /// and a 0 × 0 leading block (x₂ = β b₂).
    #[test]
    fn bordered_solve_appends_the_lower_block_rows() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut lu = DenseLu::default();
        for (k, m) in [(0, 2), (3, 2), (8, 7), (10, 3)] {
            let a: Vec<f64> = (0..k * k)
                .map(|i| rng.random_range(-1.0..1.0) + if i % (k + 1) == 0 { 4.0 } else { 0.0 })
                .collect();
            let beta = 0.37;
            let beta_c: Vec<f64> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
            let b: Vec<f64> = (0..k + m).map(|_| rng.random_range(-1.0..1.0)).collect();
            assert!(lu.factor(k, |buf| buf.copy_from_slice(&a)));
            let mut x = b.clone();
            lu.solve_bordered(&mut x, beta, &beta_c);
            let mut x1 = b[..k].to_vec();
            lu.solve(&mut x1);
            assert_eq!(x[..k], x1[..], "k = {k}");
            for i in 0..m {
                let mut s = beta * b[k + i];
                for j in 0..k {
                    s += beta_c[i * k + j] * x1[j];
                }
                assert_eq!(x[k + i].to_bits(), s.to_bits(), "k = {k}, row {i}");
            }
        }
    }
}
