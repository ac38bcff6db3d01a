//! Dense factorizations the QP solver needs, on row-major slices.
//!
//! All routines take the dimension explicitly and only touch the leading
//! `k × k` (or `n × n`) part of a matrix stored with row stride `stride`, so
//! the same fixed-capacity buffer serves every problem size. Callers guarantee
//! that the slices are at least `stride * k` long; the routines use plain
//! indexing on those proven ranges.

/// Smallest accepted Cholesky pivot relative to the diagonal entry it came
/// from: below this, H is treated as not positive definite instead of being
/// factored into a matrix with entries of 1e8 and more.
const CHOLESKY_RELATIVE_PIVOT: f64 = 1e-14;

/// Cholesky factorization `H = Uᵀ U` of the symmetric part of `h` (`n × n`,
/// row-major, stride `n`), with the upper-triangular `U = Lᵀ` written to `u`
/// (stride `n`; the strict lower triangle is zeroed).
///
/// Storing `U` row-major makes every inner loop of the factorization and of
/// both substitutions run over contiguous memory (right-looking updates are
/// row `axpy`s). Only the symmetric part matters for `½ xᵀ H x`, so
/// `(h_ij + h_ji) / 2` is factored; that keeps an asymmetric input from
/// silently meaning something else than the objective it defines. Returns
/// `false` if a pivot is not positive (relative to its diagonal entry) or
/// not finite.
pub(crate) fn cholesky(h: &[f64], u: &mut [f64], n: usize) -> bool {
    // The trailing-row loops run to the end of the slice.
    let u = &mut u[..n * n];
    for i in 0..n {
        u[i * n..i * n + i].fill(0.0);
        for j in i..n {
            u[i * n + j] = 0.5 * (h[i * n + j] + h[j * n + i]);
        }
    }
    // Two pivots per pass: the trailing rows are updated by both at once
    // (one read and write of each trailing row instead of two): a quarter
    // fewer instructions at n = 39 (callgrind on closed-loop solves).
    let mut k = 0;
    while k < n {
        if !take_pivot(h, u, n, k) {
            return false;
        }
        if k + 1 == n {
            break;
        }
        // Row k + 1 first gets row k's update, then its own pivot.
        {
            let (done, rest) = u.split_at_mut((k + 1) * n);
            let row_k = &done[k * n..];
            let row_next = &mut rest[..n];
            axpy(-row_k[k + 1], &row_k[k + 1..], &mut row_next[k + 1..]);
        }
        if !take_pivot(h, u, n, k + 1) {
            return false;
        }
        let (done, rest) = u.split_at_mut((k + 2) * n);
        let (row_k, row_next) = done[k * n..].split_at(n);
        for (t, row_i) in rest.chunks_exact_mut(n).enumerate() {
            let i = k + 2 + t;
            axpy2(
                -row_k[i],
                &row_k[i..],
                -row_next[i],
                &row_next[i..],
                &mut row_i[i..],
            );
        }
        k += 2;
    }
    true
}

/// Checks pivot `k` of the partly factored `u` against its diagonal entry
/// in `h`, and scales row k by its root. For one pivot alone (the last one)
/// nothing else is left to update.
fn take_pivot(h: &[f64], u: &mut [f64], n: usize, k: usize) -> bool {
    let row_k = &mut u[k * n..(k + 1) * n];
    let pivot = row_k[k];
    if !(pivot.is_finite() && pivot > CHOLESKY_RELATIVE_PIVOT * h[k * n + k]) {
        return false;
    }
    let root = libm::sqrt(pivot);
    row_k[k] = root;
    let inverse = 1.0 / root;
    for v in &mut row_k[k + 1..] {
        *v *= inverse;
    }
    true
}

/// Solves `Uᵀ y = b` in place (`b` becomes `y`, i.e. `y = L⁻¹ b`) for the
/// factor of [`cholesky`], knowing that `b[..start]` is zero, which skips
/// the leading part for sparse rows and unit vectors.
pub(crate) fn forward_substitution(u: &[f64], n: usize, b: &mut [f64], start: usize) {
    for k in start..n {
        let row = &u[k * n..(k + 1) * n];
        let yk = b[k] / row[k];
        b[k] = yk;
        if yk != 0.0 {
            axpy(-yk, &row[k + 1..], &mut b[k + 1..n]);
        }
    }
}

/// Solves `U x = y` in place (`y` becomes `x`, i.e. `x = L⁻ᵀ y`) for the
/// factor of [`cholesky`].
pub(crate) fn backward_substitution_transposed(u: &[f64], n: usize, y: &mut [f64]) {
    for i in (0..n).rev() {
        let row = &u[i * n..(i + 1) * n];
        let xi = (y[i] - dot(&row[i + 1..], &y[i + 1..n])) / row[i];
        y[i] = xi;
    }
}

/// Whether every value is finite: an OR of exponent tests without an early
/// exit, so that it vectorizes (the QP checks its n² Hessian entries on
/// every solve; the short-circuiting test was 1.5 % of a typical MPC
/// solve's instructions).
#[inline]
pub(crate) fn all_finite(values: &[f64]) -> bool {
    const EXPONENT: u64 = 0x7ff0_0000_0000_0000;
    values.iter().fold(0u64, |acc, v| {
        acc | u64::from(v.to_bits() & EXPONENT == EXPONENT)
    }) == 0
}

/// Inner product of two slices over their common length.
///
/// Four independent partial sums: a single running sum makes every add wait
/// for the previous one, which for the short vectors here (n ≤ 120) costs
/// more than the multiplications.
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let len = a.len().min(b.len());
    let (a, b) = (&a[..len], &b[..len]);
    let mut chunks_a = a.chunks_exact(4);
    let mut chunks_b = b.chunks_exact(4);
    let mut sums = [0.0; 4];
    for (x, y) in (&mut chunks_a).zip(&mut chunks_b) {
        sums[0] += x[0] * y[0];
        sums[1] += x[1] * y[1];
        sums[2] += x[2] * y[2];
        sums[3] += x[3] * y[3];
    }
    let tail: f64 = chunks_a
        .remainder()
        .iter()
        .zip(chunks_b.remainder())
        .map(|(x, y)| x * y)
        .sum();
    (sums[0] + sums[2]) + (sums[1] + sums[3]) + tail
}

/// `y += alpha * x` over the common length.
///
/// Unrolled by four like [`dot`]: most calls here are on vectors of ten to
/// forty entries, where a generic loop spends more on its set-up and tail
/// than on the arithmetic.
#[inline]
pub(crate) fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    let len = x.len().min(y.len());
    let (x, y) = (&x[..len], &mut y[..len]);
    let mut chunks_y = y.chunks_exact_mut(4);
    let mut chunks_x = x.chunks_exact(4);
    for (yc, xc) in (&mut chunks_y).zip(&mut chunks_x) {
        yc[0] += alpha * xc[0];
        yc[1] += alpha * xc[1];
        yc[2] += alpha * xc[2];
        yc[3] += alpha * xc[3];
    }
    for (yi, xi) in chunks_y
        .into_remainder()
        .iter_mut()
        .zip(chunks_x.remainder())
    {
        *yi += alpha * xi;
    }
}

/// `z += a·x + b·y` over the common length: two [`axpy`]s in one pass.
#[inline]
pub(crate) fn axpy2(a: f64, x: &[f64], b: f64, y: &[f64], z: &mut [f64]) {
    let len = x.len().min(y.len()).min(z.len());
    let (x, y, z) = (&x[..len], &y[..len], &mut z[..len]);
    let mut chunks_z = z.chunks_exact_mut(4);
    let mut chunks_x = x.chunks_exact(4);
    let mut chunks_y = y.chunks_exact(4);
    for ((zc, xc), yc) in (&mut chunks_z).zip(&mut chunks_x).zip(&mut chunks_y) {
        zc[0] += a * xc[0] + b * yc[0];
        zc[1] += a * xc[1] + b * yc[1];
        zc[2] += a * xc[2] + b * yc[2];
        zc[3] += a * xc[3] + b * yc[3];
    }
    for ((zi, xi), yi) in chunks_z
        .into_remainder()
        .iter_mut()
        .zip(chunks_x.remainder())
        .zip(chunks_y.remainder())
    {
        *zi += a * xi + b * yi;
    }
}

/// Appends a row and column to the factorization `M = L D Lᵀ` of size `k`
/// (unit lower `ldl` with stride `stride`, diagonal `diag`).
///
/// `column` holds the new off-diagonal entries `M[0..k, k]` on entry and is
/// overwritten with scratch values. The new pivot is `m_kk − lᵀ D l`; if it is
/// not above `relative_tolerance · m_kk` the new row is (numerically) a
/// combination of the old ones, nothing is changed and `false` is returned.
pub(crate) fn ldl_append(
    ldl: &mut [f64],
    diag: &mut [f64],
    stride: usize,
    k: usize,
    column: &mut [f64],
    m_kk: f64,
    relative_tolerance: f64,
) -> bool {
    // y = L⁻¹ column, in place.
    for i in 0..k {
        let row = &ldl[i * stride..i * stride + i];
        column[i] -= dot(row, &column[..i]);
    }
    let mut pivot = m_kk;
    for i in 0..k {
        pivot -= column[i] * column[i] / diag[i];
    }
    if !(pivot.is_finite() && pivot > relative_tolerance * m_kk) {
        return false;
    }
    let row = &mut ldl[k * stride..k * stride + k + 1];
    for i in 0..k {
        row[i] = column[i] / diag[i];
    }
    row[k] = 1.0;
    diag[k] = pivot;
    true
}

/// Solves `L D Lᵀ z = rhs` in place for the factorization of size `k`.
pub(crate) fn ldl_solve(ldl: &[f64], diag: &[f64], stride: usize, k: usize, rhs: &mut [f64]) {
    for i in 0..k {
        let row = &ldl[i * stride..i * stride + i];
        rhs[i] -= dot(row, &rhs[..i]);
    }
    for i in 0..k {
        rhs[i] /= diag[i];
    }
    for i in (0..k).rev() {
        let zi = rhs[i];
        let row = &ldl[i * stride..i * stride + i];
        for (rj, lij) in rhs[..i].iter_mut().zip(row) {
            *rj -= lij * zi;
        }
    }
}

/// Removes row and column `p` from the factorization `M = L D Lᵀ` of size `k`,
/// leaving the factorization of the reduced matrix (size `k − 1`) in place.
///
/// Deleting column `p` of `L` leaves the trailing block as
/// `L₃₃ D₃ L₃₃ᵀ + d_p c cᵀ` with `c = L[p+1.., p]`; that positive rank-one
/// term is folded back in with the classic stable LDLᵀ update, so the cost is
/// `O((k − p)²)` instead of a refactorization. `scratch` needs `k` entries.
pub(crate) fn ldl_remove(
    ldl: &mut [f64],
    diag: &mut [f64],
    stride: usize,
    k: usize,
    p: usize,
    scratch: &mut [f64],
) {
    if p >= k {
        return;
    }
    let tail = k - 1 - p;
    for (t, c) in scratch[..tail].iter_mut().enumerate() {
        *c = ldl[(p + 1 + t) * stride + p];
    }
    let mut alpha = diag[p];
    // Shift rows below p up by one and drop column p.
    for i in p + 1..k {
        let (dst, src) = ((i - 1) * stride, i * stride);
        ldl.copy_within(src..src + p, dst);
        ldl.copy_within(src + p + 1..src + i + 1, dst + p);
        diag[i - 1] = diag[i];
    }
    // Rank-one update of the trailing block (rows and columns p..k-1).
    for j in 0..tail {
        let col = p + j;
        let zj = scratch[j];
        let d_new = diag[col] + alpha * zj * zj;
        let beta = zj * alpha / d_new;
        alpha *= diag[col] / d_new;
        diag[col] = d_new;
        for i in j + 1..tail {
            let entry = &mut ldl[(p + i) * stride + col];
            scratch[i] -= zj * *entry;
            *entry += beta * scratch[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_finite_finds_every_non_finite_value_anywhere() {
        let finite = [
            0.0,
            -0.0,
            1.0,
            -1e308,
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            -5e-324,
        ];
        assert!(all_finite(&finite));
        assert!(all_finite(&[]));
        for bad in [f64::NAN, -f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for at in 0..=finite.len() {
                let mut values = [1.0; 9];
                values[..finite.len()].copy_from_slice(&finite);
                values[at] = bad;
                assert!(!all_finite(&values), "{bad} at {at}");
            }
        }
    }

    /// A deterministic symmetric positive definite test matrix `BᵀB + I`.
    fn spd(n: usize) -> [f64; 36] {
        let mut b = [0.0; 36];
        for i in 0..n {
            for j in 0..n {
                b[i * n + j] = libm::sin((1 + i * 7 + j * 3) as f64);
            }
        }
        let mut h = [0.0; 36];
        for i in 0..n {
            for j in 0..n {
                let mut s = if i == j { 1.0 } else { 0.0 };
                for t in 0..n {
                    s += b[t * n + i] * b[t * n + j];
                }
                h[i * n + j] = s;
            }
        }
        h
    }

    fn reconstruct_ldl(ldl: &[f64], diag: &[f64], stride: usize, i: usize, j: usize) -> f64 {
        let mut s = 0.0;
        for t in 0..=i.min(j) {
            s += ldl[i * stride + t] * diag[t] * ldl[j * stride + t];
        }
        s
    }

    #[test]
    fn cholesky_reconstructs_and_solves() {
        // Odd and even sizes: pivots are taken in pairs, the last one alone.
        for n in 1..=6 {
            let h = spd(n);
            let mut l = [f64::NAN; 36];
            assert!(cholesky(&h, &mut l, n));
            for i in 0..n {
                for j in 0..n {
                    // H = Uᵀ U with U upper triangular.
                    let utu: f64 = (0..n).map(|t| l[t * n + i] * l[t * n + j]).sum();
                    assert!((utu - h[i * n + j]).abs() < 1e-12, "n {n} ({i},{j})");
                    if j < i {
                        assert_eq!(l[i * n + j], 0.0);
                    }
                }
            }
        }
        let n = 6;
        let h = spd(n);
        let mut l = [f64::NAN; 36];
        assert!(cholesky(&h, &mut l, n));
        // H x = b via the two substitutions.
        let b = [1.0, -2.0, 0.5, 3.0, 0.0, -1.0];
        let mut x = b;
        forward_substitution(&l, n, &mut x, 0);
        backward_substitution_transposed(&l, n, &mut x);
        for i in 0..n {
            let hx: f64 = (0..n).map(|j| h[i * n + j] * x[j]).sum();
            assert!((hx - b[i]).abs() < 1e-11);
        }
        // A right-hand side with leading zeros gives the same result with a start offset.
        let mut e = [0.0, 0.0, 1.0, 2.0, 0.0, 0.0];
        let mut e_full = e;
        forward_substitution(&l, n, &mut e, 2);
        forward_substitution(&l, n, &mut e_full, 0);
        assert_eq!(e, e_full);
    }

    #[test]
    fn cholesky_rejects_indefinite_singular_and_nan() {
        let indefinite = [1.0, 2.0, 2.0, 1.0];
        let singular = [1.0, 1.0, 1.0, 1.0];
        let nan = [1.0, f64::NAN, f64::NAN, 1.0];
        let mut l = [0.0; 4];
        assert!(!cholesky(&indefinite, &mut l, 2));
        assert!(!cholesky(&singular, &mut l, 2));
        assert!(!cholesky(&nan, &mut l, 2));
        assert!(cholesky(&[4.0, 1.0, 1.0, 3.0], &mut l, 2));
        // Indefinite only at the third pivot, the one taken alone.
        let third = [1.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0];
        let mut l3 = [0.0; 9];
        assert!(!cholesky(&third, &mut l3, 3));
        assert!(cholesky(
            &[2.0, 0.0, 1.0, 0.0, 2.0, 1.0, 1.0, 1.0, 2.0],
            &mut l3,
            3
        ));
    }

    #[test]
    fn cholesky_uses_the_symmetric_part() {
        let asymmetric = [2.0, 1.0, -1.0, 2.0];
        let mut l = [0.0; 4];
        assert!(cholesky(&asymmetric, &mut l, 2));
        assert_eq!(l, [libm::sqrt(2.0), 0.0, 0.0, libm::sqrt(2.0)]);
    }

    /// Builds an LDLᵀ of the leading k×k block of `m` by appends, removes a
    /// middle index and compares with the reduced matrix.
    #[test]
    fn ldl_append_solve_remove() {
        let n = 6;
        let m = spd(n);
        let stride = 8;
        let mut ldl = [0.0; 64];
        let mut diag = [0.0; 8];
        for k in 0..n {
            let mut column = [0.0; 8];
            for i in 0..k {
                column[i] = m[i * n + k];
            }
            assert!(ldl_append(
                &mut ldl,
                &mut diag,
                stride,
                k,
                &mut column,
                m[k * n + k],
                1e-12
            ));
        }
        for i in 0..n {
            for j in 0..n {
                let r = reconstruct_ldl(&ldl, &diag, stride, i, j);
                assert!((r - m[i * n + j]).abs() < 1e-11);
            }
        }
        let b = [1.0, 2.0, 3.0, -1.0, 0.5, 0.25];
        let mut z = b;
        ldl_solve(&ldl, &diag, stride, n, &mut z);
        for i in 0..n {
            let mz: f64 = (0..n).map(|j| m[i * n + j] * z[j]).sum();
            assert!((mz - b[i]).abs() < 1e-10);
        }
        for removed in [0, 2, 5] {
            let (mut l2, mut d2) = (ldl, diag);
            let mut scratch = [0.0; 8];
            ldl_remove(&mut l2, &mut d2, stride, n, removed, &mut scratch);
            let keep: [usize; 5] = core::array::from_fn(|t| if t < removed { t } else { t + 1 });
            for (a, &i) in keep.iter().enumerate() {
                for (b, &j) in keep.iter().enumerate() {
                    let r = reconstruct_ldl(&l2, &d2, stride, a, b);
                    assert!(
                        (r - m[i * n + j]).abs() < 1e-10,
                        "removed {removed}: ({a},{b})"
                    );
                }
            }
        }
    }

    #[test]
    fn ldl_append_refuses_dependent_rows() {
        // M = v vᵀ for stacked copies of one vector is rank one.
        let stride = 3;
        let mut ldl = [0.0; 9];
        let mut diag = [0.0; 3];
        let mut column = [0.0; 3];
        assert!(ldl_append(
            &mut ldl,
            &mut diag,
            stride,
            0,
            &mut column,
            2.0,
            1e-12
        ));
        let mut column = [2.0, 0.0, 0.0];
        assert!(!ldl_append(
            &mut ldl,
            &mut diag,
            stride,
            1,
            &mut column,
            2.0,
            1e-12
        ));
        assert_eq!(diag[1], 0.0);
    }
}
