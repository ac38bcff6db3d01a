//! The Cholesky factor of the condensed Hessian from its block pattern, in
//! `O(N_c)` block operations instead of the dense `O(N_c³)`.
//!
//! # The pattern
//! [`formulation::hessian`](super::formulation::hessian) writes `H` (blocks
//! of 3 × 3, one block row per input `u_j`) with every block above the
//! diagonal in block column `l` equal to one matrix `X_l`, and `D_l` on the
//! diagonal: `H_jl = X_l` for `j < l`, `X_jᵀ` for `j > l`. The reason is
//! the integrator: stage `k`'s state depends on the sum of the inputs
//! before it, so a later input's curvature is shared by all earlier ones.
//!
//! # The factor
//! Below the diagonal, block row `i` is constant: `H_ij = R_i = X_iᵀ` for
//! `j < i`, a block-semiseparable matrix of rank 3. Its Cholesky factor `L`
//! is one too: `L_ij = R_i·G_j` for `i > j`, with the recursion
//!
//! ```text
//! S_0 = 0,
//! L_jj = chol(D_j − R_j·S_j·R_jᵀ),
//! G_j  = (I − S_j·R_jᵀ)·L_jj⁻ᵀ,
//! S_{j+1} = S_j + G_j·G_jᵀ,
//! ```
//!
//! because `Σ_{k<j} L_ik·L_jkᵀ = R_i·S_j·R_jᵀ` (induction on `j`). The
//! recursion is `O(N_c)` 3 × 3 operations; writing the dense factor the QP
//! reads is the block products `G_jᵀ·X_i`, `3n²/2` multiplications in
//! all against the dense factorization's `n³/6`, and in plain row loops
//! without chains of dependent updates.
//!
//! Why: the dense factorization of the 39 × 39 Hessian at the baseline ξ
//! was 8.5 % of a typical closed-loop solve's instructions (callgrind,
//! `benches/README.md`), every SQP iteration that renews the Hessian pays it,
//! and a Hessian model that fails the test pays it again. The pivots are
//! the dense factorization's (the same Schur complements), so the test for
//! positive definiteness keeps its meaning: each pivot must exceed `1e-14`
//! of the Hessian's diagonal entry, as in the QP's own test.

use nalgebra::Matrix3;

/// The smallest accepted pivot relative to the Hessian's diagonal entry;
/// the QP's dense test uses the same margin.
const RELATIVE_PIVOT: f64 = 1e-14;

/// Writes the Cholesky factor `H = L·Lᵀ` of the condensed Hessian `h`
/// (`n = 3·nc`, row-major, the pattern of the module docs) into `upper` as
/// the row-major upper triangle `Lᵀ` with a zero strict lower triangle, the
/// layout the QP's substitutions read. Returns false, leaving `upper`
/// unspecified, if H is not positive definite by the pivot test, if a
/// value is not finite, or if a slice is shorter than `n²`.
pub(crate) fn condensed_cholesky(h: &[f64], upper: &mut [f64], nc: usize) -> bool {
    let n = 3 * nc;
    if nc == 0 || h.len() < n * n || upper.len() < n * n {
        return false;
    }
    let block =
        |row: usize, col: usize| Matrix3::from_fn(|r, c| h[(3 * row + r) * n + 3 * col + c]);
    let mut sum = Matrix3::zeros();
    for j in 0..nc {
        let diagonal = block(j, j);
        // X_j, the blocks above the diagonal in block column j (R_j = X_jᵀ).
        let shared = if j == 0 {
            Matrix3::zeros()
        } else {
            block(0, j)
        };
        let projected = sum * shared;
        let schur = diagonal - shared.transpose() * projected;
        let Some(factor) = cholesky3(&schur, &diagonal) else {
            return false;
        };
        let generator = solve_right_transposed(&factor, &(Matrix3::identity() - projected));
        if !generator.iter().all(|v| v.is_finite()) {
            return false;
        }
        sum += generator * generator.transpose();
        for r in 0..3 {
            let i = 3 * j + r;
            let row = &mut upper[i * n..(i + 1) * n];
            row[..i].fill(0.0);
            // The diagonal block: row r of L_jjᵀ from column r on.
            for c in r..3 {
                row[3 * j + c] = factor[(c, r)];
            }
        }
        // Blocks (j, i) of Lᵀ for i > j: (R_i·G_j)ᵀ = G_jᵀ·X_i, and the X_i
        // side by side are H's first block row, so each row of Lᵀ right of
        // the diagonal block is a combination of H's first three rows.
        let right = 3 * j + 3;
        let (head, rest) = h[..3 * n].split_at(n);
        let (second, third) = rest.split_at(n);
        // Stays zero unless a written value is not finite (0·inf is NaN).
        let mut poison = 0.0;
        for r in 0..3 {
            let i = 3 * j + r;
            let (a, b, c) = (generator[(0, r)], generator[(1, r)], generator[(2, r)]);
            let target = &mut upper[i * n + right..(i + 1) * n];
            for (((slot, x), y), z) in target
                .iter_mut()
                .zip(&head[right..])
                .zip(&second[right..])
                .zip(&third[right..])
            {
                *slot = a * x + b * y + c * z;
                poison += *slot * 0.0;
            }
        }
        if poison != 0.0 {
            return false;
        }
    }
    true
}

/// The lower Cholesky factor of the symmetric 3 × 3 `m` (its lower triangle
/// is read), or `None` if a pivot is not above [`RELATIVE_PIVOT`] times the
/// matching diagonal entry of `reference`, or not finite.
fn cholesky3(m: &Matrix3<f64>, reference: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let mut l = Matrix3::zeros();
    for j in 0..3 {
        let mut pivot = m[(j, j)];
        for k in 0..j {
            pivot -= l[(j, k)] * l[(j, k)];
        }
        if !(pivot.is_finite() && pivot > RELATIVE_PIVOT * reference[(j, j)]) {
            return None;
        }
        let root = libm::sqrt(pivot);
        l[(j, j)] = root;
        for i in j + 1..3 {
            let mut value = m[(i, j)];
            for k in 0..j {
                value -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = value / root;
        }
    }
    Some(l)
}

/// `b·l⁻ᵀ` for a lower-triangular `l` with a nonzero diagonal: each row of
/// the result solves `l·xᵀ = (row of b)ᵀ` by forward substitution.
fn solve_right_transposed(l: &Matrix3<f64>, b: &Matrix3<f64>) -> Matrix3<f64> {
    let mut x = Matrix3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            let mut value = b[(r, c)];
            for k in 0..c {
                value -= l[(c, k)] * x[(r, k)];
            }
            x[(r, c)] = value / l[(c, c)];
        }
    }
    x
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::vec;
    use std::vec::Vec;

    use super::*;

    /// A deterministic generator of values in [−1, 1).
    struct Lcg(u64);

    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }

        fn matrix(&mut self) -> Matrix3<f64> {
            Matrix3::from_fn(|_, _| self.next())
        }
    }

    /// A Hessian with the pattern from random stage terms: `H = Σ_m Gᵀ·S_m·G`
    /// built the way the cost is, so it is positive definite: each stage
    /// term is the square of a random matrix, shared by all earlier inputs,
    /// plus a diagonal term per input and coupling of input and state.
    fn patterned(nc: usize, rng: &mut Lcg, shift: f64) -> Vec<f64> {
        let n = 3 * nc;
        let mut diagonal = vec![Matrix3::zeros(); nc];
        let mut shared = vec![Matrix3::zeros(); nc];
        let mut suffix = Matrix3::zeros();
        for l in (0..nc).rev() {
            let g = rng.matrix();
            let own = g.transpose() * g + Matrix3::identity() * shift;
            let coupling = rng.matrix() * 0.1;
            diagonal[l] = own + suffix;
            shared[l] = suffix + coupling;
            let s = rng.matrix();
            suffix += s.transpose() * s;
        }
        let mut h = vec![0.0; n * n];
        for j in 0..nc {
            for l in 0..nc {
                let b = match j.cmp(&l) {
                    core::cmp::Ordering::Equal => diagonal[l],
                    core::cmp::Ordering::Less => shared[l],
                    core::cmp::Ordering::Greater => shared[j].transpose(),
                };
                for r in 0..3 {
                    for c in 0..3 {
                        h[(3 * j + r) * n + 3 * l + c] = b[(r, c)];
                    }
                }
            }
        }
        h
    }

    /// `max |(UᵀU − H)_ij| / max |H_ij|`, and whether U is upper triangular.
    fn reconstruction_error(h: &[f64], upper: &[f64], n: usize) -> (f64, bool) {
        let mut worst: f64 = 0.0;
        let scale = h.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut triangular = true;
        for i in 0..n {
            for j in 0..n {
                if j < i && upper[i * n + j] != 0.0 {
                    triangular = false;
                }
                let product: f64 = (0..n).map(|k| upper[k * n + i] * upper[k * n + j]).sum();
                worst = worst.max((product - h[i * n + j]).abs());
            }
        }
        (worst / scale, triangular)
    }

    #[test]
    fn the_factor_reproduces_patterned_hessians() {
        let mut rng = Lcg(7);
        for nc in [1, 2, 3, 5, 13, 40] {
            for _ in 0..20 {
                let n = 3 * nc;
                let h = patterned(nc, &mut rng, 0.5);
                let mut upper = vec![f64::NAN; n * n];
                assert!(condensed_cholesky(&h, &mut upper, nc), "nc {nc}");
                let (error, triangular) = reconstruction_error(&h, &upper, n);
                assert!(triangular, "nc {nc}");
                assert!(error < 1e-12, "nc {nc}: relative error {error:e}");
                for i in 0..n {
                    assert!(upper[i * n + i] > 0.0);
                }
            }
        }
    }

    #[test]
    fn an_indefinite_hessian_fails_the_test() {
        let mut rng = Lcg(11);
        for nc in [1, 4, 13] {
            let n = 3 * nc;
            let mut h = patterned(nc, &mut rng, 0.5);
            let mut upper = vec![0.0; n * n];
            assert!(condensed_cholesky(&h, &mut upper, nc));
            // Lowering the last diagonal entry far enough keeps the pattern
            // (only a diagonal block changes) and makes H indefinite.
            let last = n - 1;
            h[last * n + last] -= 1e6;
            assert!(!condensed_cholesky(&h, &mut upper, nc), "nc {nc}");
        }
    }

    #[test]
    fn the_verdict_is_the_dense_tests_verdict() {
        use crate::qp::QpWorkspace;
        let mut qp = std::boxed::Box::new(QpWorkspace::<13>::new());
        let mut rng = Lcg(5);
        let (mut definite, mut indefinite) = (0, 0);
        for trial in 0..400 {
            let nc = 1 + trial % 13;
            let n = 3 * nc;
            // Negative shifts make some diagonal blocks, and so some
            // Hessians, indefinite.
            let shift = 0.8 * rng.next() - 0.3;
            let h = patterned(nc, &mut rng, shift);
            qp.reset(n, 0).unwrap();
            qp.hessian_mut().copy_from_slice(&h);
            let dense = qp.hessian_is_positive_definite();
            let condensed = qp.factor_hessian_with(|h, upper, _| condensed_cholesky(h, upper, nc));
            assert_eq!(dense, condensed, "trial {trial}, nc {nc}, shift {shift}");
            if dense {
                definite += 1;
            } else {
                indefinite += 1;
            }
        }
        assert!(
            definite > 50 && indefinite > 50,
            "{definite} / {indefinite}"
        );
    }

    #[test]
    fn non_finite_values_and_short_slices_are_refused() {
        let mut rng = Lcg(3);
        let nc = 4;
        let n = 3 * nc;
        let mut h = patterned(nc, &mut rng, 0.5);
        let mut upper = vec![0.0; n * n];
        assert!(!condensed_cholesky(&h[..n * n - 1], &mut upper, nc));
        assert!(!condensed_cholesky(&h, &mut upper[..n * n - 1], nc));
        assert!(!condensed_cholesky(&h, &mut upper, 0));
        h[5] = f64::NAN;
        h[5 * n] = f64::NAN;
        assert!(!condensed_cholesky(&h, &mut upper, nc));
    }
}
