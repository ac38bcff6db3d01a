//! Unit tests of the QP workspace and solver on problems with known answers.

extern crate std;

use super::*;

type Small = QpWorkspace<4>;

fn settings() -> QpSettings {
    QpSettings {
        warm_start: false,
        ..QpSettings::default()
    }
}

/// A workspace with H = diag(h) and the given f.
fn diagonal(h: &[f64], f: &[f64], m: usize) -> std::boxed::Box<Small> {
    let mut qp = std::boxed::Box::new(Small::new());
    qp.reset(h.len(), m).unwrap();
    let n = h.len();
    for (i, &hi) in h.iter().enumerate() {
        qp.hessian_mut()[i * n + i] = hi;
    }
    qp.linear_mut().copy_from_slice(f);
    qp
}

fn assert_close(actual: &[f64], expected: &[f64], tolerance: f64) {
    assert_eq!(actual.len(), expected.len());
    for (i, (a, e)) in actual.iter().zip(expected).enumerate() {
        assert!((a - e).abs() <= tolerance, "entry {i}: {a} vs {e}");
    }
}

#[test]
fn workspace_size_for_forty_stages_matches_the_docs() {
    // The module documentation quotes this number; keep both in sync.
    assert_eq!(core::mem::size_of::<QpWorkspace<40>>(), 1_093_296);
}

#[test]
fn unconstrained_minimiser() {
    let mut qp = diagonal(&[2.0, 4.0, 1.0], &[-2.0, 2.0, 0.5], 0);
    let report = qp.solve(&settings());
    assert_eq!(report.status, QpStatus::Optimal);
    assert_close(qp.solution(), &[1.0, -0.5, -0.5], 1e-14);
    assert_eq!(report.active_constraints, 0);
    let expected = 0.5 * (2.0 + 4.0 * 0.25 + 0.25) + (-2.0 - 1.0 - 0.25);
    assert!((qp.objective() - expected).abs() < 1e-14);
    assert_eq!(report.objective, qp.objective());
}

#[test]
fn bounds_clip_a_diagonal_problem_with_signed_multipliers() {
    let mut qp = diagonal(&[1.0, 1.0, 2.0], &[-5.0, 5.0, -1.0], 0);
    let (lb, ub) = qp.bounds_mut();
    lb.copy_from_slice(&[-1.0, -1.0, -1.0]);
    ub.copy_from_slice(&[1.0, 1.0, 1.0]);
    let report = qp.solve(&settings());
    assert_eq!(report.status, QpStatus::Optimal);
    assert_close(qp.solution(), &[1.0, -1.0, 0.5], 1e-14);
    // H x + f + λ = 0: upper active on x0 (λ > 0), lower on x1 (λ < 0).
    assert_close(qp.bound_multipliers(), &[4.0, -4.0, 0.0], 1e-13);
    assert_eq!(report.active_constraints, 2);
}

#[test]
fn one_hard_row_projects_the_minimiser() {
    // min ½‖x‖² − 1ᵀx s.t. x0 + x1 ≤ 1: x = (½, ½), λ = ½.
    let mut qp = diagonal(&[1.0, 1.0], &[-1.0, -1.0], 1);
    qp.row_mut(0).copy_from_slice(&[1.0, 1.0]);
    qp.set_row_limits(0, f64::NEG_INFINITY, 1.0, Softness::Hard)
        .unwrap();
    let report = qp.solve(&settings());
    assert_eq!(report.status, QpStatus::Optimal);
    assert_close(qp.solution(), &[0.5, 0.5], 1e-14);
    assert_close(qp.row_multipliers(), &[0.5], 1e-14);
}

#[test]
fn soft_row_is_an_exact_l1_penalty() {
    // min ½x² − 10x + ρ·max(0, x − 1): x = 10 − ρ while that exceeds 1, else 1.
    for (rho, x, lambda) in [(3.0, 7.0, 3.0), (20.0, 1.0, 9.0), (9.0, 1.0, 9.0)] {
        let mut qp = diagonal(&[1.0], &[-10.0], 1);
        qp.row_mut(0)[0] = 1.0;
        qp.set_row_limits(0, -5.0, 1.0, Softness::Soft { l1_weight: rho })
            .unwrap();
        let report = qp.solve(&settings());
        assert_eq!(report.status, QpStatus::Optimal);
        assert_close(qp.solution(), &[x], 1e-12);
        assert_close(qp.row_multipliers(), &[lambda], 1e-12);
        let objective = 0.5 * x * x - 10.0 * x + rho * (x - 1.0f64).max(0.0);
        assert!((qp.objective() - objective).abs() < 1e-12);
    }
}

#[test]
fn lower_side_of_a_soft_equality_row() {
    // Row x0 − x1 = 0 soft with ρ = 1 against a pull apart of strength 2 each.
    let mut qp = diagonal(&[1.0, 1.0], &[2.0, -2.0], 1);
    qp.row_mut(0).copy_from_slice(&[1.0, -1.0]);
    qp.set_row_limits(0, 0.0, 0.0, Softness::Soft { l1_weight: 1.0 })
        .unwrap();
    assert_eq!(qp.solve(&settings()).status, QpStatus::Optimal);
    // Stationarity x + f + λ a = 0 with λ = −1 (lower side violated): x = (−1, 1).
    assert_close(qp.solution(), &[-1.0, 1.0], 1e-13);
    assert_close(qp.row_multipliers(), &[-1.0], 1e-13);
}

#[test]
fn contradicting_hard_rows_are_infeasible_but_soft_ones_compromise() {
    for softness in [Softness::Hard, Softness::Soft { l1_weight: 10.0 }] {
        let mut qp = diagonal(&[1.0, 1.0], &[0.0, 0.0], 2);
        qp.row_mut(0).copy_from_slice(&[1.0, 1.0]);
        qp.row_mut(1).copy_from_slice(&[2.0, 2.0]);
        qp.set_row_limits(0, 1.0, f64::INFINITY, Softness::Hard)
            .unwrap();
        qp.set_row_limits(1, f64::NEG_INFINITY, 0.0, softness)
            .unwrap();
        let report = qp.solve(&settings());
        assert!(qp.solution().iter().all(|v| v.is_finite()));
        match softness {
            Softness::Hard => assert_eq!(report.status, QpStatus::Infeasible),
            Softness::Soft { .. } => {
                // Hard row holds at its limit; the penalty is cheaper than moving further.
                assert_eq!(report.status, QpStatus::Optimal);
                assert_close(qp.solution(), &[0.5, 0.5], 1e-12);
            }
        }
    }
}

#[test]
fn bound_against_row_is_infeasible() {
    let mut qp = diagonal(&[1.0, 1.0], &[0.0, 0.0], 1);
    qp.row_mut(0).copy_from_slice(&[1.0, 1.0]);
    qp.set_row_limits(0, 3.0, f64::INFINITY, Softness::Hard)
        .unwrap();
    let (lb, ub) = qp.bounds_mut();
    lb.fill(-1.0);
    ub.fill(1.0);
    assert_eq!(qp.solve(&settings()).status, QpStatus::Infeasible);
}

#[test]
fn duplicate_and_parallel_rows_are_handled() {
    // Four copies of x0 + x1 with different limits, two of them equalities at 1.
    let mut qp = diagonal(&[1.0, 3.0], &[-4.0, -4.0], 4);
    for i in 0..4 {
        qp.row_mut(i).copy_from_slice(&[1.0, 1.0]);
    }
    let scaled = [2.0, 2.0];
    qp.row_mut(3).copy_from_slice(&scaled);
    qp.set_row_limits(0, 1.0, 1.0, Softness::Hard).unwrap();
    qp.set_row_limits(1, 1.0, 1.0, Softness::Hard).unwrap();
    qp.set_row_limits(2, f64::NEG_INFINITY, 1.5, Softness::Hard)
        .unwrap();
    qp.set_row_limits(3, 2.0, 2.0, Softness::Soft { l1_weight: 1.0 })
        .unwrap();
    let report = qp.solve(&settings());
    assert_eq!(report.status, QpStatus::Optimal);
    // x0 + x1 = 1 minimising ½x0² + 3/2 x1² − 4(x0 + x1): x = (3/4, 1/4).
    assert_close(qp.solution(), &[0.75, 0.25], 1e-12);
    let h_x_f = [0.75 - 4.0, 0.75 - 4.0];
    let total: f64 = qp
        .row_multipliers()
        .iter()
        .zip([1.0, 1.0, 1.0, 2.0])
        .map(|(l, a)| l * a)
        .sum();
    assert!((h_x_f[0] + total).abs() < 1e-12);
}

#[test]
fn indefinite_or_singular_hessian_is_not_convex() {
    for h in [[1.0, 2.0, 2.0, 1.0], [0.0; 4], [1.0, 0.0, 0.0, -1e-3]] {
        let mut qp = std::boxed::Box::new(Small::new());
        qp.reset(2, 0).unwrap();
        qp.hessian_mut().copy_from_slice(&h);
        assert!(!qp.hessian_is_positive_definite());
        let report = qp.solve(&settings());
        assert_eq!(report.status, QpStatus::NotConvex);
        assert_eq!(qp.last_error(), Some(QpError::NotPositiveDefinite));
        assert_eq!(qp.try_solve(&settings()), Err(QpError::NotPositiveDefinite));
        assert!(qp.solution().iter().all(|v| *v == 0.0));
    }
}

#[test]
fn iteration_cap_is_reported() {
    let mut qp = diagonal(&[1.0, 1.0, 1.0], &[-5.0, 5.0, -5.0], 0);
    let (lb, ub) = qp.bounds_mut();
    lb.fill(-1.0);
    ub.fill(1.0);
    let capped = QpSettings {
        max_iterations: 2,
        ..settings()
    };
    let report = qp.solve(&capped);
    assert_eq!(report.status, QpStatus::IterationLimit);
    assert_eq!(report.iterations, 2);
    assert!(qp.solution().iter().all(|v| v.is_finite()));
    let report = qp.solve(&settings());
    assert_eq!(report.status, QpStatus::Optimal);
    assert!(report.iterations > 2);
}

#[test]
fn dimension_and_limit_errors_name_the_input() {
    let mut qp = std::boxed::Box::new(Small::new());
    assert_eq!(
        qp.reset(13, 0),
        Err(QpError::TooManyVariables {
            requested: 13,
            capacity: 12
        })
    );
    assert_eq!(
        qp.reset(2, 49),
        Err(QpError::TooManyRows {
            requested: 49,
            capacity: 48
        })
    );
    qp.reset(2, 3).unwrap();
    assert_eq!(
        qp.set_row_limits(3, 0.0, 1.0, Softness::Hard),
        Err(QpError::RowOutOfRange { row: 3, rows: 3 })
    );
    assert_eq!(
        qp.set_row_limits(1, 2.0, 1.0, Softness::Hard),
        Err(QpError::InvertedRowLimits { row: 1 })
    );
    assert_eq!(
        qp.set_row_limits(1, f64::INFINITY, f64::INFINITY, Softness::Hard),
        Err(QpError::InvertedRowLimits { row: 1 })
    );
    assert_eq!(
        qp.set_row_limits(0, f64::NAN, 1.0, Softness::Hard),
        Err(QpError::NonFiniteData)
    );
    for weight in [0.0, -1.0, f64::INFINITY, f64::NAN] {
        assert_eq!(
            qp.set_row_limits(2, 0.0, 1.0, Softness::Soft { l1_weight: weight }),
            Err(QpError::InvalidL1Weight { row: 2 })
        );
    }
    assert!(qp.row_mut(3).is_empty());
    assert_eq!(qp.row(3).0.len(), 0);
    assert_eq!(
        qp.store_solution(&[0.0], &[0.0; 3], &[0.0; 2]),
        Err(QpError::LengthMismatch)
    );
    assert_eq!(
        qp.store_solution(&[0.0, f64::NAN], &[0.0; 3], &[0.0; 2]),
        Err(QpError::NonFiniteData)
    );
}

#[test]
fn non_finite_data_and_inverted_bounds_are_rejected_by_solve() {
    let mut qp = diagonal(&[1.0, 1.0], &[0.0, 0.0], 1);
    qp.linear_mut()[1] = f64::NAN;
    assert_eq!(qp.try_solve(&settings()), Err(QpError::NonFiniteData));
    assert_eq!(qp.solve(&settings()).status, QpStatus::NotConvex);
    assert_eq!(qp.last_error(), Some(QpError::NonFiniteData));
    assert!(qp.solution().iter().all(|v| v.is_finite()));
    qp.linear_mut()[1] = 0.0;
    qp.row_mut(0)[0] = f64::INFINITY;
    assert_eq!(qp.try_solve(&settings()), Err(QpError::NonFiniteData));
    qp.row_mut(0)[0] = 1.0;
    qp.bounds_mut().0[1] = 2.0;
    qp.bounds_mut().1[1] = 1.0;
    assert_eq!(
        qp.try_solve(&settings()),
        Err(QpError::InvertedBounds { variable: 1 })
    );
    assert_eq!(qp.solve(&settings()).status, QpStatus::Infeasible);
    qp.bounds_mut().0[1] = f64::NAN;
    assert_eq!(qp.try_solve(&settings()), Err(QpError::NonFiniteData));
    qp.bounds_mut().0[1] = 0.0;
    assert_eq!(qp.solve(&settings()).status, QpStatus::Optimal);
    assert_eq!(qp.last_error(), None);
}

#[test]
fn store_solution_recomputes_the_objective() {
    let mut qp = diagonal(&[2.0], &[1.0], 1);
    qp.row_mut(0)[0] = 1.0;
    qp.set_row_limits(0, f64::NEG_INFINITY, 0.5, Softness::Soft { l1_weight: 4.0 })
        .unwrap();
    qp.store_solution(&[1.5], &[4.0], &[0.0]).unwrap();
    assert_eq!(qp.solution(), &[1.5]);
    assert_eq!(qp.row_multipliers(), &[4.0]);
    assert!((qp.objective() - (0.5 * 2.0 * 2.25 + 1.5 + 4.0)).abs() < 1e-14);
}

#[test]
fn reset_keeps_the_working_set_only_for_equal_dimensions() {
    let mut qp = diagonal(&[1.0, 1.0, 1.0], &[-5.0, 5.0, -5.0], 0);
    let (lb, ub) = qp.bounds_mut();
    lb.fill(-1.0);
    ub.fill(1.0);
    let warm = QpSettings::default();
    let cold = qp.solve(&warm);
    assert_eq!(cold.iterations, 4);
    // Same dimensions: the three active bounds are reused.
    qp.reset(3, 0).unwrap();
    for i in 0..3 {
        qp.hessian_mut()[i * 3 + i] = 1.0;
    }
    qp.linear_mut().copy_from_slice(&[-5.0, 5.0, -5.0]);
    let (lb, ub) = qp.bounds_mut();
    lb.fill(-1.0);
    ub.fill(1.0);
    let again = qp.solve(&warm);
    assert_eq!(again.status, QpStatus::Optimal);
    assert_eq!(again.iterations, 1);
    assert_close(qp.solution(), &[1.0, -1.0, 1.0], 1e-14);
    // Different dimensions: a cold start.
    qp.reset(2, 0).unwrap();
    qp.hessian_mut().copy_from_slice(&[1.0, 0.0, 0.0, 1.0]);
    qp.linear_mut().copy_from_slice(&[-5.0, 5.0]);
    let (lb, ub) = qp.bounds_mut();
    lb.fill(-1.0);
    ub.fill(1.0);
    assert_eq!(qp.solve(&warm).iterations, 3);
}

/// Writes row i of a reset workspace through a segment and reads it back whole.
fn row_after(qp: &mut Small, i: usize) -> std::vec::Vec<f64> {
    qp.row(i).0.to_vec()
}

#[test]
fn reset_clears_segments_and_rows_of_any_earlier_shape() {
    let mut qp = std::boxed::Box::new(Small::new());
    // Three variables, two rows: a full row and a segment.
    qp.reset(3, 2).unwrap();
    qp.row_mut(0).copy_from_slice(&[1.0, 2.0, 3.0]);
    qp.row_segment_mut(1, 1, 3).copy_from_slice(&[4.0, 5.0]);
    assert_eq!(row_after(&mut qp, 1), [0.0, 4.0, 5.0]);
    assert_eq!(qp.row_support(1), (1, &[4.0, 5.0][..]));
    // A segment past n is capped; rows out of range give nothing.
    assert_eq!(qp.row_segment_mut(1, 2, 99).len(), 1);
    assert!(qp.row_segment_mut(2, 0, 3).is_empty());
    // Same stride: only the extents are cleared, and nothing survives.
    qp.reset(3, 2).unwrap();
    assert_eq!(row_after(&mut qp, 0), [0.0; 3]);
    assert_eq!(row_after(&mut qp, 1), [0.0; 3]);
    assert_eq!(qp.row_support(0).1.len(), 0);
    // Widening a segment keeps what was written before.
    qp.row_segment_mut(0, 2, 3)[0] = 7.0;
    qp.row_segment_mut(0, 0, 1)[0] = 6.0;
    assert_eq!(qp.row_support(0), (0, &[6.0, 0.0, 7.0][..]));
    // Another stride: the old layout is cleared entirely.
    qp.reset(2, 3).unwrap();
    for i in 0..3 {
        assert_eq!(row_after(&mut qp, i), [0.0; 2], "row {i}");
    }
    // A solve narrows the support to the nonzero range and still solves.
    qp.hessian_mut().copy_from_slice(&[1.0, 0.0, 0.0, 1.0]);
    qp.linear_mut().copy_from_slice(&[-2.0, 0.0]);
    qp.row_mut(2).copy_from_slice(&[1.0, 0.0]);
    qp.set_row_limits(2, f64::NEG_INFINITY, 1.0, Softness::Hard)
        .unwrap();
    let report = qp.solve(&settings());
    assert_eq!(report.status, QpStatus::Optimal);
    assert_close(qp.solution(), &[1.0, 0.0], 1e-14);
    assert_eq!(qp.row_support(2), (0, &[1.0][..]));
    // Smaller m after larger: rows beyond the new m are cleared too once
    // the problem grows back.
    qp.reset(2, 1).unwrap();
    qp.reset(2, 3).unwrap();
    assert_eq!(row_after(&mut qp, 2), [0.0; 2]);
}

/// A random strictly convex QP with `m` sparse rows, a mix of hard and soft
/// ones, whose limits straddle zero so that several are active.
fn random_qp(rng: &mut rand_chacha::ChaCha8Rng, n: usize, m: usize) -> std::boxed::Box<Small> {
    use rand::Rng;
    let mut qp = std::boxed::Box::new(Small::new());
    qp.reset(n, m).unwrap();
    random_hessian(rng, &mut qp);
    for i in 0..m {
        let first = rng.random_range(0..n);
        let end = rng.random_range(first + 1..=n);
        for x in qp.row_segment_mut(i, first, end) {
            *x = rng.random_range(-2.0..2.0);
        }
    }
    fill_limits(rng, &mut qp);
    qp
}

/// A random positive definite H into `qp`.
fn random_hessian(rng: &mut rand_chacha::ChaCha8Rng, qp: &mut Small) {
    use rand::Rng;
    let n = qp.variables();
    let b: std::vec::Vec<f64> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let h = qp.hessian_mut();
    for i in 0..n {
        for j in 0..n {
            h[i * n + j] = (0..n).map(|k| b[k * n + i] * b[k * n + j]).sum::<f64>()
                + if i == j { 0.1 } else { 0.0 };
        }
    }
}

/// New f, bounds and row limits on the same H and rows.
fn renew_limits(rng: &mut rand_chacha::ChaCha8Rng, qp: &mut Small) {
    qp.reset_limits();
    fill_limits(rng, qp);
}

/// Random f, bounds and row limits.
fn fill_limits(rng: &mut rand_chacha::ChaCha8Rng, qp: &mut Small) {
    use rand::Rng;
    let (n, m) = (qp.variables(), qp.rows());
    for f in qp.linear_mut() {
        *f = rng.random_range(-5.0..5.0);
    }
    let (lb, ub) = qp.bounds_mut();
    for j in 0..n {
        lb[j] = rng.random_range(-2.0..-0.1);
        ub[j] = rng.random_range(0.1..2.0);
    }
    for i in 0..m {
        let lower = rng.random_range(-1.0..-0.01);
        let upper = rng.random_range(0.01..1.0);
        // Now and then a side is dropped, so working rows can lose their limit.
        let (lower, upper) = match rng.random_range(0..8) {
            0 => (f64::NEG_INFINITY, upper),
            1 => (lower, f64::INFINITY),
            _ => (lower, upper),
        };
        let softness = if i % 3 == 0 {
            Softness::Soft { l1_weight: 3.0 }
        } else {
            Softness::Hard
        };
        qp.set_row_limits(i, lower, upper, softness).unwrap();
    }
}

/// The same problem in a fresh workspace (no factors, no working set).
fn fresh_copy(qp: &Small) -> std::boxed::Box<Small> {
    let mut copy = std::boxed::Box::new(Small::new());
    copy.copy_problem_from(qp).unwrap();
    copy
}

#[test]
fn a_solve_on_the_same_matrices_reuses_the_factors_and_matches_a_fresh_solve() {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let warm = QpSettings::default();
    let (mut reused, mut with_working) = (0, 0);
    for case in 0..300 {
        let n = 3 + case % 10;
        let mut qp = random_qp(&mut rng, n, 4 * n);
        let first = qp.solve(&warm);
        assert!(!qp.reuses_factors() || first.status == QpStatus::Optimal);
        for round in 0..3 {
            renew_limits(&mut rng, &mut qp);
            let reuse = qp.reuses_factors();
            assert_eq!(reuse, round > 0 || first.status == QpStatus::Optimal);
            with_working += usize::from(reuse && qp.working_len > 0);
            reused += usize::from(reuse);
            let mut reference = fresh_copy(&qp);
            let got = qp.solve(&warm);
            let want = reference.solve(&warm);
            assert_eq!(got.status, want.status, "case {case} round {round}");
            if want.status != QpStatus::Optimal {
                break;
            }
            let scale = 1.0 + want.objective.abs();
            assert!(
                (got.objective - want.objective).abs() <= 1e-9 * scale,
                "case {case} round {round}: {} vs {}",
                got.objective,
                want.objective
            );
            assert_close(qp.solution(), reference.solution(), 1e-7);
        }
    }
    assert!(reused > 600, "only {reused} solves reused the factors");
    assert!(
        with_working > 400,
        "only {with_working} resumed a working set"
    );
}

/// Solves `qp` and a fresh copy of its data and asserts the same outcome;
/// returns whether both were optimal (and so compared in full).
fn solve_matches_a_fresh_copy(qp: &mut Small, settings: &QpSettings, case: usize) -> bool {
    let mut reference = fresh_copy(qp);
    let got = qp.solve(settings);
    let want = reference.solve(settings);
    assert_eq!(got.status, want.status, "case {case}");
    if want.status != QpStatus::Optimal {
        return false;
    }
    let scale = 1.0 + want.objective.abs();
    assert!(
        (got.objective - want.objective).abs() <= 1e-9 * scale,
        "case {case}"
    );
    assert_close(qp.solution(), reference.solution(), 1e-7);
    true
}

#[test]
fn a_new_hessian_on_the_same_rows_matches_a_fresh_solve() {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
    let warm = QpSettings::default();
    let mut compared = 0;
    for case in 0..200 {
        let n = 3 + case % 10;
        let mut qp = random_qp(&mut rng, n, 4 * n);
        qp.solve(&warm);
        for _ in 0..3 {
            qp.reset_except_rows();
            assert!(!qp.reuses_factors());
            random_hessian(&mut rng, &mut qp);
            fill_limits(&mut rng, &mut qp);
            compared += usize::from(solve_matches_a_fresh_copy(&mut qp, &warm, case));
        }
    }
    assert!(compared > 400, "only {compared} optimal solves compared");
}

/// Renewing a few rows (as the MPC renews its end-effector rows from one
/// sample to the next) rescans only those; the solve must match a fresh
/// copy's, which scans all, including where a renewed row got narrower or
/// wider than its old nonzero range.
#[test]
fn renewed_rows_are_rescanned_and_the_rest_kept() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(19);
    let warm = QpSettings::default();
    let mut compared = 0;
    for case in 0..200 {
        let n = 3 + case % 10;
        let m = 4 * n;
        let mut qp = random_qp(&mut rng, n, m);
        qp.solve(&warm);
        for _ in 0..3 {
            qp.reset_except_rows();
            random_hessian(&mut rng, &mut qp);
            // The last few rows, and now and then one in the middle.
            let renewed = 1 + rng.random_range(0..4);
            let mut rows: std::vec::Vec<usize> = (m - renewed..m).collect();
            if case % 3 == 0 {
                rows.push(rng.random_range(0..m));
            }
            for &i in &rows {
                let first = rng.random_range(0..n);
                let end = rng.random_range(first + 1..=n);
                let row = qp.row_mut(i);
                for (j, x) in row.iter_mut().enumerate() {
                    *x = if (first..end).contains(&j) {
                        rng.random_range(-1.0..1.0)
                    } else {
                        0.0
                    };
                }
            }
            fill_limits(&mut rng, &mut qp);
            compared += usize::from(solve_matches_a_fresh_copy(&mut qp, &warm, case));
        }
    }
    assert!(compared > 400, "only {compared} optimal solves compared");
}

/// The factor `hessian_is_positive_definite` computes is the next solve's,
/// unless H changes in between.
#[test]
fn the_positive_definite_test_hands_its_factor_to_the_next_solve_only() {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let warm = QpSettings::default();
    let mut compared = 0;
    for case in 0..200 {
        let n = 3 + case % 10;
        let mut qp = random_qp(&mut rng, n, 4 * n);
        qp.solve(&warm);
        let change_after_test = case % 2 == 1;
        qp.reset_except_rows();
        random_hessian(&mut rng, &mut qp);
        fill_limits(&mut rng, &mut qp);
        assert!(qp.hessian_is_positive_definite(), "case {case}");
        if change_after_test {
            // A different H after the test: its factor must not be used.
            random_hessian(&mut rng, &mut qp);
        }
        compared += usize::from(solve_matches_a_fresh_copy(&mut qp, &warm, case));
    }
    assert!(compared > 150, "only {compared} optimal solves compared");
}

#[test]
fn changing_h_or_a_row_or_the_shape_discards_the_factors() {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
    let warm = QpSettings::default();
    let mut qp = random_qp(&mut rng, 6, 12);
    assert_eq!(qp.solve(&warm).status, QpStatus::Optimal);
    assert!(qp.reuses_factors());
    qp.hessian_mut()[0] += 1.0;
    assert!(!qp.reuses_factors());
    assert_eq!(qp.solve(&warm).status, QpStatus::Optimal);
    qp.row_segment_mut(0, 0, 1)[0] += 1.0;
    assert!(!qp.reuses_factors());
    assert_eq!(qp.solve(&warm).status, QpStatus::Optimal);
    assert!(qp.reuses_factors());
    // A row whose nonzero range grows: the row data must be rescanned.
    for x in qp.row_segment_mut(1, 0, 6) {
        *x = 1.0;
    }
    let mut reference = fresh_copy(&qp);
    assert_eq!(qp.solve(&warm).status, QpStatus::Optimal);
    assert_eq!(reference.solve(&warm).status, QpStatus::Optimal);
    assert_close(qp.solution(), reference.solution(), 1e-9);
    qp.reset(6, 12).unwrap();
    assert!(!qp.reuses_factors());
    let mut qp = random_qp(&mut rng, 6, 12);
    assert_eq!(qp.solve(&warm).status, QpStatus::Optimal);
    assert!(qp.hessian_is_positive_definite());
    assert!(
        !qp.reuses_factors(),
        "the Cholesky test overwrote the factor"
    );
    assert_eq!(qp.solve(&warm).status, QpStatus::Optimal);
    qp.forget_working_set();
    assert!(!qp.reuses_factors());
}

#[test]
fn copy_problem_from_reproduces_every_datum() {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(14);
    let source = random_qp(&mut rng, 7, 20);
    let mut copy = std::boxed::Box::new(Small::new());
    // Start from another shape, so that nothing is left over by chance.
    copy.reset(3, 5).unwrap();
    copy.copy_problem_from(&source).unwrap();
    assert_eq!((copy.variables(), copy.rows()), (7, 20));
    assert_eq!(copy.hessian(), source.hessian());
    assert_eq!(copy.linear(), source.linear());
    assert_eq!(copy.bounds(), source.bounds());
    for i in 0..20 {
        assert_eq!(copy.row(i), source.row(i), "row {i}");
        let (lower, upper, weight) = copy.row_limits();
        let (_, row_lower, row_upper, softness) = copy.row(i);
        let row_weight = match softness {
            Softness::Soft { l1_weight } => l1_weight,
            Softness::Hard => 0.0,
        };
        assert_eq!(
            (lower[i], upper[i], weight[i]),
            (row_lower, row_upper, row_weight)
        );
    }
    assert_eq!(copy.row_limits().0.len(), 20);
}

/// A random positive definite H with the condensed MPC's block pattern
/// (every block above the diagonal in a block column the same), from the
/// generator of the factor's own tests.
fn random_patterned_hessian(rng: &mut rand_chacha::ChaCha8Rng, qp: &mut Small) {
    use super::semiseparable::tests::{Lcg, patterned};
    use rand::Rng;
    let nc = qp.variables() / 3;
    let h = patterned(nc, &mut Lcg(rng.random()), 0.5);
    qp.hessian_mut().copy_from_slice(&h);
}

/// Solves with the block-semiseparable factor match the dense solver's,
/// after a new H and after new limits on the kept factor.
#[test]
fn the_semiseparable_factor_solves_as_the_dense_one() {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(19);
    let warm = QpSettings::default();
    let (mut compared, mut reused) = (0, 0);
    for case in 0..300 {
        let n = 3 * (1 + case % 4);
        let mut qp = random_qp(&mut rng, n, 4 * n);
        qp.solve(&warm);
        qp.reset_except_rows();
        random_patterned_hessian(&mut rng, &mut qp);
        fill_limits(&mut rng, &mut qp);
        assert!(qp.hessian_is_positive_definite(), "case {case}");
        assert!(qp.factor_semiseparable_hessian(), "case {case}");
        compared += usize::from(solve_matches_a_fresh_copy(&mut qp, &warm, case));
        if qp.reuses_factors() {
            reused += 1;
            renew_limits(&mut rng, &mut qp);
            compared += usize::from(solve_matches_a_fresh_copy(&mut qp, &warm, case));
        }
    }
    assert!(
        compared > 400 && reused > 150,
        "{compared} compared, {reused} reused"
    );
}

/// The objective the solve reports skips the soft rows its bookkeeping
/// proves satisfied; recomputed from x over every soft row (on the same
/// nonzero ranges, so with the same rounding), it must be the same number:
/// a skipped row that was violated would show. Warm sequences (new limits,
/// new H) exercise stale slacks.
#[test]
fn the_reported_objective_is_the_objective_recomputed_over_all_rows() {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
    let warm = QpSettings::default();
    let (mut compared, mut cut_short) = (0, 0);
    for case in 0..200 {
        let n = 3 + case % 10;
        let mut qp = random_qp(&mut rng, n, 4 * n);
        for round in 0..4 {
            if round % 2 == 1 {
                renew_limits(&mut rng, &mut qp);
            } else if round > 0 {
                qp.reset_except_rows();
                random_hessian(&mut rng, &mut qp);
                fill_limits(&mut rng, &mut qp);
            }
            // Cut short now and then: stopped early, inactive rows can be
            // violated, and then they must not be skipped.
            let settings = QpSettings {
                max_iterations: if case % 3 == 0 { 1 + round as u32 } else { 200 },
                ..warm
            };
            let report = qp.solve(&settings);
            if !matches!(report.status, QpStatus::Optimal | QpStatus::IterationLimit) {
                continue;
            }
            cut_short += usize::from(report.status == QpStatus::IterationLimit);
            let m = qp.rows();
            let ranges = (
                &qp.scratch.row_first.as_flattened()[..m],
                &qp.scratch.row_end.as_flattened()[..m],
            );
            let full = qp
                .problem()
                .objective_on_ranges(qp.solution(), Some(ranges), |_| false);
            assert_eq!(report.objective, full, "case {case} round {round}");
            compared += 1;
        }
    }
    assert!(
        compared > 600 && cut_short > 100,
        "{compared} compared, {cut_short} cut short"
    );
}

#[test]
fn an_interrupted_solve_keeps_its_working_set_and_the_next_one_finishes_it() {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(29);
    let warm = QpSettings::default();
    let mut interrupted = 0;
    for case in 0..200 {
        let n = 4 + case % 9;
        let mut qp = random_qp(&mut rng, n, 4 * n);
        let mut reference = fresh_copy(&qp);
        let want = reference.solve(&warm);
        if want.status != QpStatus::Optimal || want.iterations < 3 {
            continue;
        }
        // Stopped before its third iteration.
        let mut asked = 0;
        let mut stop = || {
            asked += 1;
            asked > 2
        };
        let cut = qp.solve_interruptible(&warm, &mut stop);
        assert_eq!(cut.status, QpStatus::IterationLimit, "case {case}");
        assert_eq!(cut.iterations, 2, "case {case}");
        interrupted += 1;
        // The same data again: the warm start resumes from the kept set
        // and ends where a fresh solve does.
        assert!(solve_matches_a_fresh_copy(&mut qp, &warm, case));
        // A stop that never fires changes nothing.
        let mut again = fresh_copy(&reference);
        let same = again.solve_interruptible(&warm, &mut || false);
        assert_eq!(same, want, "case {case}");
    }
    assert!(
        interrupted > 100,
        "only {interrupted} cases were interrupted"
    );
}
