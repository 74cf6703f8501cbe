//! The slice arithmetic of the steps: matrix-vector products and dot products in nalgebra's
//! order of operations (so results are bit for bit those of nalgebra's dynamic matrices),
//! without its dynamic-shape bookkeeping.

/// y = A x for a column-major A with `y.len()` rows, in the order of nalgebra's
/// `y.gemv(1.0, &a, &x, 0.0)`: y = a₀ x₀, then y += aⱼ xⱼ column by column, without the
/// dynamic-shape bookkeeping that dominates for the small matrices of a control loop.
#[inline]
pub(super) fn mat_vec(y: &mut [f64], a: &[f64], x: &[f64]) {
    // Control loops have a handful of states: fixed row counts unroll the inner loop.
    match y.len() {
        0 => {}
        1 => mat_vec_rows::<1>(y, a, x),
        2 => mat_vec_rows::<2>(y, a, x),
        3 => mat_vec_rows::<3>(y, a, x),
        4 => mat_vec_rows::<4>(y, a, x),
        5 => mat_vec_rows::<5>(y, a, x),
        6 => mat_vec_rows::<6>(y, a, x),
        _ => mat_vec_any(y, a, x),
    }
}

/// [`mat_vec`] for `N` rows.
#[inline]
fn mat_vec_rows<const N: usize>(y: &mut [f64], a: &[f64], x: &[f64]) {
    debug_assert_eq!(a.len(), N * x.len());
    let Some((&x0, rest)) = x.split_first() else {
        y.fill(0.0);
        return;
    };
    let mut acc = [0.0; N];
    for (acc_i, a_i) in acc.iter_mut().zip(&a[..N]) {
        *acc_i = a_i * x0;
    }
    for (col, &xj) in a[N..].chunks_exact(N).zip(rest) {
        for (acc_i, a_i) in acc.iter_mut().zip(col) {
            *acc_i += a_i * xj;
        }
    }
    y.copy_from_slice(&acc);
}

/// [`mat_vec`] for any number of rows.
fn mat_vec_any(y: &mut [f64], a: &[f64], x: &[f64]) {
    let n = y.len();
    debug_assert_eq!(a.len(), n * x.len());
    let Some(&x0) = x.first() else {
        y.fill(0.0);
        return;
    };
    for (yi, ai) in y.iter_mut().zip(&a[..n]) {
        *yi = ai * x0;
    }
    for (col, &xj) in a.chunks_exact(n).zip(x).skip(1) {
        for (yi, ai) in y.iter_mut().zip(col) {
            *yi += ai * xj;
        }
    }
}

/// out = A x + B u for column-major A and B (`tmp`: B u), as `&a * &x + &b * &u` computes it
/// in nalgebra: each product by [`mat_vec`], then the sum entry by entry.
pub(super) fn affine_into(
    out: &mut [f64],
    a: &[f64],
    x: &[f64],
    b: &[f64],
    u: &[f64],
    tmp: &mut [f64],
) {
    mat_vec(out, a, x);
    mat_vec(tmp, b, u);
    for (o, t) in out.iter_mut().zip(tmp.iter()) {
        *o += *t;
    }
}

/// a · b in the order of nalgebra's `dot` on dynamic vectors: blocks of eight summed through
/// eight accumulators, then the rest one by one.
#[inline(always)]
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    let mut res = 0.0;
    let mut acc = [0.0f64; 8];
    let blocks = a.len() / 8;
    for k in 0..blocks {
        for (l, accl) in acc.iter_mut().enumerate() {
            *accl += a[8 * k + l] * b[8 * k + l];
        }
    }
    res += acc[0] + acc[4];
    res += acc[1] + acc[5];
    res += acc[2] + acc[6];
    res += acc[3] + acc[7];
    for k in 8 * blocks..a.len() {
        res += a[k] * b[k];
    }
    res
}

/// y = A x for a column-major A of `R` rows and `C` columns, in the order of [`mat_vec`] (and
/// so of nalgebra's `gemv`): y = a₀ x₀, then y += aⱼ xⱼ column by column. The sizes are known
/// at compile time: the loops unroll and the bounds checks fold into one.
#[inline(always)]
pub(super) fn mv<const R: usize, const C: usize>(a: &[f64], x: &[f64; C]) -> [f64; R] {
    let a = &a[..R * C];
    let mut y = [0.0; R];
    if C == 0 {
        return y;
    }
    for i in 0..R {
        y[i] = a[i] * x[0];
    }
    for j in 1..C {
        for i in 0..R {
            y[i] += a[j * R + i] * x[j];
        }
    }
    y
}
