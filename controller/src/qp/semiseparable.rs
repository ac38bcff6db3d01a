//! Cholesky factor and triangular solves for Hessians with 3 × 3 blocks
//! whose blocks above the diagonal are equal within each block column: the
//! condensed MPC Hessian ([`QpWorkspace::factor_semiseparable_hessian`]).
//!
//! # The pattern
//! `H_jl = X_l` for `j < l`, `X_jᵀ` for `j > l`, any symmetric `D_l` on the
//! diagonal. The MPC's Hessian has it because of the integrator: stage
//! `k`'s state depends on the sum of the inputs before it, so a later
//! input's curvature is shared by all earlier ones (see the MPC
//! formulation's `hessian`).
//!
//! # The factor
//! Below the diagonal, block row `i` is constant, `R_i = X_iᵀ`: a
//! block-semiseparable matrix of rank 3. Its Cholesky factor `L` is one
//! too: `L_ij = R_i·G_j` for `i > j`, with the recursion
//!
//! ```text
//! S_0 = 0,
//! L_jj = chol(D_j − R_j·S_j·R_jᵀ),
//! G_j  = (I − S_j·R_jᵀ)·L_jj⁻ᵀ,
//! S_{j+1} = S_j + G_j·G_jᵀ,
//! ```
//!
//! because `Σ_{k<j} L_ik·L_jkᵀ = R_i·S_j·R_jᵀ` (induction on `j`). So the
//! factor is `L_jj` and `G_j` per block (18 numbers; the `R_i` are H's
//! first block row), computed in `O(N_c)` 3 × 3 operations, and each solve
//! with `L` or `Lᵀ` carries a running 3-vector instead of a dense row:
//! about 24 multiply-adds per block against `3·(n − 3j)` for a dense row.
//! The pivots are those of the dense factorization (the same Schur
//! complements), so the positive-definiteness test keeps its meaning.
//!
//! Why: at the baseline ξ (n = 39) the dense factorization and the
//! substitutions were 8.5 % and 5 % of a typical closed-loop solve's
//! instructions (callgrind, benches/README.md at 24daa1d).

// The 3 × 3 loops index several blocks at once.
#![allow(clippy::needless_range_loop)]

/// Numbers stored per block: `L_jj`'s lower triangle `(l00, l10, l11, l20,
/// l21, l22)`, the reciprocals of its diagonal, then `G_j` row-major.
pub(crate) const PER_BLOCK: usize = 18;

/// Smallest accepted pivot relative to H's diagonal entry, as in the dense
/// factorization's test.
const RELATIVE_PIVOT: f64 = 1e-14;

type Block = [[f64; 3]; 3];

/// Block `(row, col)` of the row-major `h` with `n` columns.
#[inline(always)]
fn block(h: &[f64], n: usize, row: usize, col: usize) -> Block {
    let at = |r: usize, c: usize| h[(3 * row + r) * n + 3 * col + c];
    [
        [at(0, 0), at(0, 1), at(0, 2)],
        [at(1, 0), at(1, 1), at(1, 2)],
        [at(2, 0), at(2, 1), at(2, 2)],
    ]
}

#[inline(always)]
fn product(a: &Block, b: &Block) -> Block {
    let mut out = [[0.0; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            out[r][c] = a[r][0] * b[0][c] + a[r][1] * b[1][c] + a[r][2] * b[2][c];
        }
    }
    out
}

/// `aᵀ·b`.
#[inline(always)]
fn transposed_product(a: &Block, b: &Block) -> Block {
    let mut out = [[0.0; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            out[r][c] = a[0][r] * b[0][c] + a[1][r] * b[1][c] + a[2][r] * b[2][c];
        }
    }
    out
}

/// Factors `h` (`n = 3·nc`, row-major, the pattern of the module docs; its
/// first block row and diagonal blocks are read) into `packed`
/// ([`PER_BLOCK`] numbers per block). Returns false, leaving `packed`
/// unspecified, if H is not positive definite by the pivot test, if a
/// value is not finite, or if a slice is too short.
pub(crate) fn factor(h: &[f64], packed: &mut [f64], nc: usize) -> bool {
    let n = 3 * nc;
    if nc == 0 || h.len() < n * n || packed.len() < PER_BLOCK * nc {
        return false;
    }
    let mut sum: Block = [[0.0; 3]; 3];
    for (j, slot) in packed.chunks_exact_mut(PER_BLOCK).take(nc).enumerate() {
        let diagonal = block(h, n, j, j);
        // X_j (R_j = X_jᵀ); S_0 = 0 makes it irrelevant for j = 0.
        let shared = if j == 0 {
            [[0.0; 3]; 3]
        } else {
            block(h, n, 0, j)
        };
        let projected = product(&sum, &shared);
        let correction = transposed_product(&shared, &projected);
        // The lower triangle of D_j − X_jᵀ·S_j·X_j, and its Cholesky factor.
        let mut l = [[0.0; 3]; 3];
        for c in 0..3 {
            let mut pivot = diagonal[c][c] - correction[c][c];
            for k in 0..c {
                pivot -= l[c][k] * l[c][k];
            }
            if !(pivot.is_finite() && pivot > RELATIVE_PIVOT * diagonal[c][c]) {
                return false;
            }
            let root = libm::sqrt(pivot);
            l[c][c] = root;
            for r in c + 1..3 {
                let mut value = diagonal[r][c] - correction[r][c];
                for k in 0..c {
                    value -= l[r][k] * l[c][k];
                }
                l[r][c] = value / root;
            }
        }
        let inverse = [1.0 / l[0][0], 1.0 / l[1][1], 1.0 / l[2][2]];
        // G_j = (I − S_j·X_j)·L_jj⁻ᵀ: each row solves L_jj·gᵀ = rowᵀ.
        let mut generator = [[0.0; 3]; 3];
        for r in 0..3 {
            for c in 0..3 {
                let identity = if r == c { 1.0 } else { 0.0 };
                let mut value = identity - projected[r][c];
                for k in 0..c {
                    value -= l[c][k] * generator[r][k];
                }
                generator[r][c] = value * inverse[c];
            }
        }
        if !generator.iter().flatten().all(|v| v.is_finite()) {
            return false;
        }
        for r in 0..3 {
            for c in 0..3 {
                sum[r][c] += generator[r][0] * generator[c][0]
                    + generator[r][1] * generator[c][1]
                    + generator[r][2] * generator[c][2];
            }
        }
        slot[..9].copy_from_slice(&[
            l[0][0], l[1][0], l[1][1], l[2][0], l[2][1], l[2][2], inverse[0], inverse[1],
            inverse[2],
        ]);
        for (target, row) in slot[9..].chunks_exact_mut(3).zip(&generator) {
            target.copy_from_slice(row);
        }
    }
    true
}

/// `L·y = b` in place for a factor of [`factor`] (`b` becomes `y = L⁻¹ b`),
/// knowing that `b[..start]` is zero.
pub(crate) fn forward_substitution(
    packed: &[f64],
    h: &[f64],
    nc: usize,
    b: &mut [f64],
    start: usize,
) {
    let n = 3 * nc;
    // w = Σ_{j<i} G_j·y_j; zero before the first nonzero block.
    let mut w = [0.0; 3];
    let first = start / 3;
    for i in first..nc {
        let slot = &packed[PER_BLOCK * i..PER_BLOCK * (i + 1)];
        let y = &mut b[3 * i..3 * i + 3];
        let mut r = [y[0], y[1], y[2]];
        if i > first {
            // r = b_i − X_iᵀ·w.
            for (k, row) in h[..3 * n].chunks_exact(n).enumerate() {
                let x = &row[3 * i..3 * i + 3];
                r[0] -= x[0] * w[k];
                r[1] -= x[1] * w[k];
                r[2] -= x[2] * w[k];
            }
        }
        let y0 = r[0] * slot[6];
        let y1 = (r[1] - slot[1] * y0) * slot[7];
        let y2 = (r[2] - slot[3] * y0 - slot[4] * y1) * slot[8];
        y[0] = y0;
        y[1] = y1;
        y[2] = y2;
        let g = &slot[9..];
        for (k, wk) in w.iter_mut().enumerate() {
            *wk += g[3 * k] * y0 + g[3 * k + 1] * y1 + g[3 * k + 2] * y2;
        }
    }
}

/// `Lᵀ·x = y` in place for a factor of [`factor`] (`y` becomes
/// `x = L⁻ᵀ y`).
pub(crate) fn backward_substitution_transposed(
    packed: &[f64],
    h: &[f64],
    nc: usize,
    y: &mut [f64],
) {
    let n = 3 * nc;
    // v = Σ_{j>i} X_j·x_j.
    let mut v = [0.0; 3];
    for i in (0..nc).rev() {
        let slot = &packed[PER_BLOCK * i..PER_BLOCK * (i + 1)];
        let g = &slot[9..];
        let x = &mut y[3 * i..3 * i + 3];
        // r = y_i − G_iᵀ·v.
        let mut r = [x[0], x[1], x[2]];
        for (k, rk) in r.iter_mut().enumerate() {
            *rk -= g[k] * v[0] + g[3 + k] * v[1] + g[6 + k] * v[2];
        }
        // L_iiᵀ·x_i = r, from the last component.
        let x2 = r[2] * slot[8];
        let x1 = (r[1] - slot[4] * x2) * slot[7];
        let x0 = (r[0] - slot[1] * x1 - slot[3] * x2) * slot[6];
        x[0] = x0;
        x[1] = x1;
        x[2] = x2;
        if i > 0 {
            for (k, row) in h[..3 * n].chunks_exact(n).enumerate() {
                let s = &row[3 * i..3 * i + 3];
                v[k] += s[0] * x0 + s[1] * x1 + s[2] * x2;
            }
        }
    }
}

#[cfg(test)]
pub(super) mod tests {
    extern crate std;
    use std::vec;
    use std::vec::Vec;

    use super::*;
    use crate::qp::factor::cholesky;

    /// A deterministic generator of values in [−1, 1).
    pub(in crate::qp) struct Lcg(pub(in crate::qp) u64);

    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }

        fn block(&mut self) -> Block {
            [
                [self.next(), self.next(), self.next()],
                [self.next(), self.next(), self.next()],
                [self.next(), self.next(), self.next()],
            ]
        }
    }

    /// A Hessian with the pattern, built the way the cost's is: each input's
    /// own term `GᵀG + shift·I`, and the sum of the later stages' squares
    /// shared by all earlier inputs, plus a coupling of input and state.
    /// Positive definite for shift > 0.
    pub(in crate::qp) fn patterned(nc: usize, rng: &mut Lcg, shift: f64) -> Vec<f64> {
        let n = 3 * nc;
        let mut diagonal = vec![[[0.0; 3]; 3]; nc];
        let mut shared = vec![[[0.0; 3]; 3]; nc];
        let mut suffix = [[0.0; 3]; 3];
        for l in (0..nc).rev() {
            let g = rng.block();
            let mut own = transposed_product(&g, &g);
            let coupling = rng.block();
            for r in 0..3 {
                own[r][r] += shift;
                for c in 0..3 {
                    diagonal[l][r][c] = own[r][c] + suffix[r][c];
                    shared[l][r][c] = suffix[r][c] + 0.1 * coupling[r][c];
                }
            }
            let s = rng.block();
            let square = transposed_product(&s, &s);
            for r in 0..3 {
                for c in 0..3 {
                    suffix[r][c] += square[r][c];
                }
            }
        }
        let mut h = vec![0.0; n * n];
        for j in 0..nc {
            for l in 0..nc {
                for r in 0..3 {
                    for c in 0..3 {
                        h[(3 * j + r) * n + 3 * l + c] = match j.cmp(&l) {
                            core::cmp::Ordering::Equal => diagonal[l][r][c],
                            core::cmp::Ordering::Less => shared[l][r][c],
                            core::cmp::Ordering::Greater => shared[j][c][r],
                        };
                    }
                }
            }
        }
        h
    }

    fn multiply(h: &[f64], x: &[f64]) -> Vec<f64> {
        let n = x.len();
        (0..n)
            .map(|i| (0..n).map(|j| h[i * n + j] * x[j]).sum())
            .collect()
    }

    #[test]
    fn solves_with_the_factor_invert_patterned_hessians() {
        let mut rng = Lcg(7);
        for nc in [1, 2, 3, 5, 13, 40] {
            for _ in 0..20 {
                let n = 3 * nc;
                let h = patterned(nc, &mut rng, 0.5);
                let mut packed = vec![f64::NAN; PER_BLOCK * nc];
                assert!(factor(&h, &mut packed, nc), "nc {nc}");
                let b: Vec<f64> = (0..n).map(|_| rng.next()).collect();
                let mut x = b.clone();
                forward_substitution(&packed, &h, nc, &mut x, 0);
                backward_substitution_transposed(&packed, &h, nc, &mut x);
                let residual = multiply(&h, &x)
                    .iter()
                    .zip(&b)
                    .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                assert!(residual < 1e-10, "nc {nc}: residual {residual:e}");
            }
        }
    }

    #[test]
    fn the_solves_are_the_dense_factors_solves() {
        let mut rng = Lcg(13);
        for nc in [1, 4, 13] {
            let n = 3 * nc;
            let h = patterned(nc, &mut rng, 0.5);
            let mut packed = vec![0.0; PER_BLOCK * nc];
            assert!(factor(&h, &mut packed, nc));
            let mut upper = vec![0.0; n * n];
            assert!(cholesky(&h, &mut upper, n));
            for start in [0, 1, 3, n / 2, n - 1] {
                let mut b: Vec<f64> = (0..n).map(|_| rng.next()).collect();
                b[..start].fill(0.0);
                let mut structured = b.clone();
                let mut dense = b.clone();
                forward_substitution(&packed, &h, nc, &mut structured, start);
                crate::qp::factor::forward_substitution(&upper, n, &mut dense, start);
                for (a, d) in structured.iter().zip(&dense) {
                    assert!(
                        (a - d).abs() < 1e-11 * (1.0 + d.abs()),
                        "nc {nc} start {start}"
                    );
                }
                backward_substitution_transposed(&packed, &h, nc, &mut structured);
                crate::qp::factor::backward_substitution_transposed(&upper, n, &mut dense);
                for (a, d) in structured.iter().zip(&dense) {
                    assert!(
                        (a - d).abs() < 1e-10 * (1.0 + d.abs()),
                        "nc {nc} start {start}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_verdict_is_the_dense_tests_verdict() {
        let mut rng = Lcg(5);
        let (mut definite, mut indefinite) = (0, 0);
        for trial in 0..400 {
            let nc = 1 + trial % 13;
            let n = 3 * nc;
            // Negative shifts make some diagonal blocks, and so some
            // Hessians, indefinite.
            let shift = 0.8 * rng.next() - 0.3;
            let h = patterned(nc, &mut rng, shift);
            let mut packed = vec![0.0; PER_BLOCK * nc];
            let mut upper = vec![0.0; n * n];
            let dense = cholesky(&h, &mut upper, n);
            assert_eq!(dense, factor(&h, &mut packed, nc), "trial {trial}, nc {nc}");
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
        let mut packed = vec![0.0; PER_BLOCK * nc];
        assert!(factor(&h, &mut packed, nc));
        assert!(!factor(&h[..n * n - 1], &mut packed, nc));
        assert!(!factor(&h, &mut packed[..PER_BLOCK * nc - 1], nc));
        assert!(!factor(&h, &mut packed, 0));
        // Block (0, 1) and its mirror: read as X_1.
        h[5] = f64::NAN;
        h[5 * n] = f64::NAN;
        assert!(!factor(&h, &mut packed, nc));
    }
}
