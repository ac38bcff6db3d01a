//! The QP solver on arbitrary data: it never panics, and whatever it
//! reports, x and the multipliers stay finite.

use controller::qp::{QpSettings, QpStatus, QpWorkspace, Softness};
use proptest::prelude::*;

/// Small capacity keeps the cases fast: n ≤ 12, m ≤ 48.
const N: usize = 4;

/// Any f64 with the awkward values well represented.
fn awkward_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -10.0..10.0f64,
        1 => Just(0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(1e300),
        1 => Just(-1e-300),
        1 => any::<f64>(),
    ]
}

fn softness() -> impl Strategy<Value = Softness> {
    prop_oneof![
        Just(Softness::Hard),
        awkward_f64().prop_map(|l1_weight| Softness::Soft { l1_weight }),
    ]
}

/// One row: coefficients, limits and softness.
type RowData = (Vec<f64>, f64, f64, Softness);

/// n, H, f, lb, ub and the rows of one problem.
type ProblemData = (usize, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<RowData>);

fn problem() -> impl Strategy<Value = ProblemData> {
    (0usize..=14, 0usize..=50).prop_flat_map(|(n, m)| {
        (
            Just(n),
            prop::collection::vec(awkward_f64(), n * n),
            prop::collection::vec(awkward_f64(), n),
            prop::collection::vec(awkward_f64(), n),
            prop::collection::vec(awkward_f64(), n),
            prop::collection::vec(
                (
                    prop::collection::vec(awkward_f64(), n),
                    awkward_f64(),
                    awkward_f64(),
                    softness(),
                ),
                m,
            ),
        )
    })
}

/// Makes H symmetric positive definite half of the time, so the solver
/// also gets past the Cholesky test with garbage elsewhere.
fn maybe_convexify(h: &mut [f64], n: usize, convexify: bool) {
    if !convexify {
        return;
    }
    for i in 0..n {
        for j in 0..n {
            let v = if h[i * n + j].is_finite() {
                h[i * n + j].clamp(-1.0, 1.0)
            } else {
                0.0
            };
            h[i * n + j] = v;
            h[j * n + i] = v;
        }
        h[i * n + i] = n as f64 + 1.0;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 600, ..ProptestConfig::default() })]

    #[test]
    fn garbage_never_panics_and_never_yields_nan(
        (n, mut h, f, lb, ub, rows) in problem(),
        convexify in any::<bool>(),
        warm_start in any::<bool>(),
        max_iterations in prop_oneof![Just(0u32), Just(3u32), Just(1000u32)],
    ) {
        let mut qp = Box::new(QpWorkspace::<N>::new());
        let m = rows.len();
        let accepted = qp.reset(n, m);
        if n > 3 * N || m > 12 * N {
            prop_assert!(accepted.is_err());
            return Ok(());
        }
        prop_assert!(accepted.is_ok());
        maybe_convexify(&mut h, n, convexify);
        let settings = QpSettings { max_iterations, warm_start, ..QpSettings::default() };
        // Twice, so the second solve warm-starts from whatever the first left.
        for _ in 0..2 {
            qp.hessian_mut().copy_from_slice(&h);
            qp.linear_mut().copy_from_slice(&f);
            let (lower, upper) = qp.bounds_mut();
            lower.copy_from_slice(&lb);
            upper.copy_from_slice(&ub);
            for (i, (a, low, high, soft)) in rows.iter().enumerate() {
                qp.row_mut(i).copy_from_slice(a);
                // Invalid limits are rejected and leave the row unconstrained.
                let _ = qp.set_row_limits(i, *low, *high, *soft);
            }
            let report = qp.solve(&settings);
            prop_assert!(qp.solution().iter().all(|v| v.is_finite()), "{:?}", report);
            prop_assert!(qp.row_multipliers().iter().all(|v| v.is_finite()));
            prop_assert!(qp.bound_multipliers().iter().all(|v| v.is_finite()));
            prop_assert!(report.iterations <= max_iterations);
            if report.status == QpStatus::Optimal {
                prop_assert!(!report.objective.is_nan());
            }
        }
    }
}

/// The case proptest found: x = −f/H = −5e299 is finite, but the objective
/// `½·2·x² + f·x` is ∞ − ∞. It must not be reported as an optimal NaN.
#[test]
fn an_objective_that_overflows_is_a_numerical_failure_not_an_optimum() {
    use controller::qp::QpError;
    let mut qp = Box::new(QpWorkspace::<N>::new());
    qp.reset(1, 0).expect("one variable fits");
    qp.hessian_mut()[0] = 2.0;
    qp.linear_mut()[0] = 1e300;
    let (lower, upper) = qp.bounds_mut();
    lower[0] = f64::NEG_INFINITY;
    upper[0] = 0.0;
    let report = qp.solve(&QpSettings::default());
    assert_eq!(report.status, QpStatus::NotConvex);
    assert_eq!(qp.last_error(), Some(QpError::NumericalFailure));
    assert!(qp.solution().iter().all(|v| v.is_finite()));
}
