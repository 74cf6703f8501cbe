//! A small dense LU factorisation with partial pivoting (Doolittle, row interchanges), for the
//! k × k iteration matrices of the Rosenbrock method (k = 2n, 8 for the paper's arm).
//!
//! Golub & Van Loan, *Matrix Computations*, 4th ed., Algorithm 3.4.1 (Gaussian elimination with
//! partial pivoting, `PA = LU`) and 3.1.1-3.1.2 (forward and back substitution). Row-major
//! storage in one reused buffer: no allocation per factorisation, and the loops run over
//! contiguous rows. It replaces nalgebra's general `LU` on this hot path (about 10 % of a PBASC
//! run, `docs/performance.md`).

/// `P A = L U` of a square matrix: L unit lower triangular and U upper triangular, packed in
/// one row-major buffer, and the row permutation.
#[derive(Clone, Debug, Default)]
pub(crate) struct DenseLu {
    k: usize,
    /// Row-major: U on and above the diagonal, L's multipliers below.
    a: Vec<f64>,
    /// Row `i` of `P A` is row `perm[i]` of A.
    perm: Vec<usize>,
}

impl DenseLu {
    /// Factorises the k × k matrix whose entry (i, j) is `entry(i, j)`. Returns `false` if a
    /// pivot is zero or not finite (the matrix is singular to working precision).
    pub(crate) fn factor(&mut self, k: usize, entry: impl Fn(usize, usize) -> f64) -> bool {
        self.k = k;
        self.a.resize(k * k, 0.0);
        self.perm.resize(k, 0);
        for (i, row) in self.a.chunks_exact_mut(k.max(1)).enumerate().take(k) {
            for (j, v) in row.iter_mut().enumerate() {
                *v = entry(i, j);
            }
        }
        for (i, p) in self.perm.iter_mut().enumerate() {
            *p = i;
        }
        let a = &mut self.a[..k * k];
        for c in 0..k {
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
            if p != c {
                let (lo, hi) = a.split_at_mut(p * k);
                lo[c * k..(c + 1) * k].swap_with_slice(&mut hi[..k]);
                self.perm.swap(c, p);
            }
            let (top, rest) = a.split_at_mut((c + 1) * k);
            let pivot_row = &top[c * k + c..(c + 1) * k];
            let d = pivot_row[0];
            for row in rest.chunks_exact_mut(k) {
                let tail = &mut row[c..];
                let m = tail[0] / d;
                tail[0] = m;
                if m != 0.0 {
                    for (x, u) in tail[1..].iter_mut().zip(&pivot_row[1..]) {
                        *x -= m * u;
                    }
                }
            }
        }
        true
    }

    /// Solves `A x = b` in place (`b` of length k), with the last factorisation; `scratch` is
    /// reused for the permuted right-hand side.
    pub(crate) fn solve(&self, b: &mut [f64], scratch: &mut Vec<f64>) {
        let k = self.k;
        assert_eq!(
            b.len(),
            k,
            "right-hand side length differs from the matrix size"
        );
        scratch.resize(k, 0.0);
        let y = &mut scratch[..k];
        for (yi, &r) in y.iter_mut().zip(&self.perm) {
            *yi = b[r];
        }
        let a = &self.a[..k * k];
        // L y = P b (unit diagonal).
        for i in 1..k {
            let (done, cur) = y.split_at_mut(i);
            let row = &a[i * k..i * k + i];
            let mut s = 0.0;
            for (l, v) in row.iter().zip(done.iter()) {
                s += l * v;
            }
            cur[0] -= s;
        }
        // U x = y.
        for i in (0..k).rev() {
            let (cur, later) = y.split_at_mut(i + 1);
            let row = &a[i * k + i..(i + 1) * k];
            let mut s = 0.0;
            for (u, v) in row[1..].iter().zip(later.iter()) {
                s += u * v;
            }
            cur[i] = (cur[i] - s) / row[0];
        }
        b.copy_from_slice(y);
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

    #[test]
    fn solves_random_systems_to_rounding_and_agrees_with_nalgebra() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut lu = DenseLu::default();
        let mut scratch = Vec::new();
        for k in 1..=12 {
            for _ in 0..20 {
                let m = DMatrix::from_fn(k, k, |_, _| rng.random_range(-1.0..1.0));
                let b = DVector::from_fn(k, |_, _| rng.random_range(-1.0..1.0));
                assert!(lu.factor(k, |i, j| m[(i, j)]));
                let mut x = b.as_slice().to_vec();
                lu.solve(&mut x, &mut scratch);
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
        assert!(lu.factor(2, |i, j| m[i][j]));
        let mut x = vec![1.0, 3.0];
        lu.solve(&mut x, &mut Vec::new());
        assert_eq!(x, vec![2.0, 1.0]);
    }

    #[test]
    fn a_singular_matrix_is_reported() {
        let mut lu = DenseLu::default();
        assert!(!lu.factor(2, |i, _| if i == 0 { 1.0 } else { 2.0 } * 0.0));
        assert!(!lu.factor(3, |i, j| (i + j) as f64)); // rank 2
        assert!(!lu.factor(1, |_, _| f64::NAN));
    }
}
