//! The SQP loop: build the QP at the current iterate, solve it with a
//! pluggable backend, test the KKT conditions, globalize with a backtracking
//! line search on the L1 merit function.

use nalgebra::Vector3;

use crate::kinematics::{LinkFrames, sphere_centre};
use crate::qp::{QpBackend, QpReport, QpSettings, QpStatus, QpWorkspace, Softness};
use crate::robot::NUM_JOINTS;

use super::formulation::{
    self, Derivatives, Evaluation, HessianModel, QpParts, QpSink, Setup, Stages, clamp,
};
use super::{
    Clock, MpcInput, MpcProblem, MpcWorkspace, NlpValues, SolveError, SolveReport, SolveStatus,
    SolverSettings, SqpObserver,
};

/// Sufficient-decrease fraction of the Armijo test on the merit function.
const ARMIJO_FRACTION: f64 = 1e-4;

/// Ratio of achieved to predicted merit decrease below which the
/// Levenberg-Marquardt damping grows, and above which it shrinks.
const LM_POOR_RATIO: f64 = 0.25;
const LM_GOOD_RATIO: f64 = 0.75;
/// The first SQP iteration whose Hessian the next QP may keep. Not the
/// first (0): it steps from the warm start, far enough that its Hessian is
/// a poor model at the next iterate (keeping it turned 2009 of 4800
/// closed-loop solves with two QPs into 1313, most now needing three; with
/// the unshifted warm start, 12 movements at the tuned ξ took 2.05 instead
/// of 1.92 SQP iterations per solve).
const FIRST_KEPT_HESSIAN: u32 = 1;

/// A step keeps the Hessian only if the KKT residual at its QP is below
/// this fraction of the previous QP's: the local phase, where the model
/// barely changes from one iterate to the next. Cold starts take many large
/// steps in which it does change; keeping it regardless made 96 of 500
/// random cold-started baseline instances run into the iteration cap
/// (`tuner/tests/mpc_vs_clarabel.rs`). With 0.1 the closed-loop benchmark
/// (16 000 solves at the baseline ξ) takes 3.63 SQP and 17.2 QP iterations
/// per solve, against 3.62 and 17.7 with a new Hessian every step, in 6 %
/// fewer instructions (0.03 gave the same iterations; 0.5 and 0.3 let
/// random cold starts into the cap again).
const KEEP_CONTRACTION: f64 = 0.1;

/// Relative size of the merit's rounding error (a sum of a few hundred
/// terms, and `ρ·violation` with ρ = 1e4 can dominate it). Near a solution
/// the predicted decrease falls below it and the Armijo test compares
/// rounding noise: the line search then halved the step to nothing, the
/// damping grew on the "poor" step, and one random cold start (merit 66,
/// KKT residual 3e-4) crept into the iteration cap instead of converging
/// in 4 iterations. A trial whose merit is within this of the required
/// decrease is accepted.
const MERIT_ROUNDING: f64 = 1e-12;

/// Where the exact Hessian (or the exact tracking one) is not positive
/// definite, the shifts `δ` tried, in turn, before the next model: the QP
/// gets `H + δ·I`. Up to [`SHIFT_BEFORE_CLIPPING`] while the barrier's
/// projection is still to come, up to the last one after it.
const HESSIAN_SHIFTS: [f64; 4] = [1e-4, 1e-3, 1e-2, 1e-1];
/// The largest shift of the exact Hessian where projecting the barrier's
/// curvature comes next: a clipped negative eigenvalue is a better model
/// than a large shift of it (at the tuned ξ, shifting up to 0.1 first took
/// 1.72 → 1.82 SQP iterations per solve and 3 → 28 solves to the cap).
const SHIFT_BEFORE_CLIPPING: f64 = 1e-2;

/// A full step that achieved more than this times the predicted merit
/// decrease came from a model too curved along it (for a quadratic merit
/// the ratio is `2 − T/M`, true over model curvature): the step is then
/// extended to the minimum of the quadratic through the merit at 0 and 1.
const EXTRAPOLATION_RATIO: f64 = 1.8;
/// The ratio above which two full steps in a row are extended as well:
/// with it the tuned ξ's closed loop took p99.9 from 459 to 365 µs (p99
/// 157 → 165, the probes' cost on short solves), the baseline's max from
/// 23 to 17 SQP iterations.
const EXTRAPOLATION_STREAK_RATIO: f64 = 1.5;
/// The longest extension, in steps.
const MAX_EXTRAPOLATION: f64 = 10.0;
/// The shortest extension worth a probe, in steps beyond the full one.
const MIN_EXTENSION: f64 = 0.5;
/// A row value (rad/s) below which the step leaves a row where it was.
const STILL_ROW: f64 = 1e-12;

/// Growth and shrink factor of the damping.
const LM_FACTOR: f64 = 3.0;
/// Smallest damping once it is switched on, and its cap (the Hessian's
/// scale is `Q·|J_e|²`, about 0.1..100).
const LM_DAMPING_START: f64 = 1e-1;
const LM_DAMPING_MAX: f64 = 1e3;

impl<const N: usize> QpSink for QpWorkspace<N> {
    fn hessian_mut(&mut self) -> &mut [f64] {
        QpWorkspace::hessian_mut(self)
    }
    fn linear_mut(&mut self) -> &mut [f64] {
        QpWorkspace::linear_mut(self)
    }
    fn bounds_mut(&mut self) -> (&mut [f64], &mut [f64]) {
        QpWorkspace::bounds_mut(self)
    }
    fn row_segment_mut(&mut self, i: usize, first: usize, end: usize) -> &mut [f64] {
        QpWorkspace::row_segment_mut(self, i, first, end)
    }
    fn set_row_limits(&mut self, i: usize, lower: f64, upper: f64, soft: Option<f64>) -> bool {
        let softness = match soft {
            Some(l1_weight) => Softness::Soft { l1_weight },
            None => Softness::Hard,
        };
        QpWorkspace::set_row_limits(self, i, lower, upper, softness).is_ok()
    }
}

fn finite3(v: &[f64; 3], field: &'static str) -> Result<(), SolveError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(SolveError::NonFiniteInput { field })
    }
}

/// Checks everything a solve depends on, in the order a caller would fix
/// it: settings, parameters, robot, input numbers, then the state.
pub(super) fn validate<const N: usize>(
    problem: &MpcProblem,
    input: &MpcInput,
    settings: &SolverSettings,
) -> Result<(), SolveError> {
    settings.validate()?;
    problem
        .params
        .validate::<N>()
        .map_err(SolveError::InvalidParams)?;
    problem.robot.validate().map_err(SolveError::InvalidRobot)?;
    if let Some(layers) = &problem.layers {
        layers
            .check(&problem.esdf, problem.robot)
            .map_err(SolveError::EsdfLayers)?;
    }
    finite3(&input.q, "q")?;
    finite3(&input.reference_velocity, "reference_velocity")?;
    finite3(&input.previous_command, "previous_command")?;
    finite3(&input.command_before_previous, "command_before_previous")?;
    let limits = &problem.robot.limits;
    if let Some(joint) = (0..NUM_JOINTS)
        .find(|&j| !(input.q[j] >= limits.position_min[j] && input.q[j] <= limits.position_max[j]))
    {
        return Err(SolveError::StateOutsideLimits { joint });
    }
    let frames = LinkFrames::new(problem.robot, &input.q);
    for (sphere, s) in problem.robot.spheres.iter().enumerate() {
        let centre = sphere_centre(&frames, s);
        if !problem.esdf.covers(&centre) {
            return Err(SolveError::EsdfDoesNotCoverRobot { sphere });
        }
        // The layers, checked above against this table and robot, are its
        // spline at the sphere heights: the model the solve then uses, and a
        // third of the 3D query's work (1 % of a typical solve).
        let distance = match &problem.layers {
            Some(layers) => layers.planar(sphere, centre.x, centre.y).distance,
            None => problem.esdf.distance(&centre),
        };
        if distance < 0.0 {
            return Err(SolveError::StartsInCollision { sphere });
        }
    }
    Ok(())
}

pub(super) fn setup<'a>(
    problem: &'a MpcProblem<'a>,
    input: &MpcInput,
    settings: &SolverSettings,
) -> Setup<'a> {
    let mut setup = Setup::new(
        problem.robot,
        &problem.esdf,
        problem.layers.as_ref(),
        &problem.params,
        input.q,
        input.reference_velocity,
        input.previous_command,
        input.command_before_previous,
        settings.soft_penalty,
        settings.regularization,
    );
    setup.hessian_model = settings.hessian_model;
    setup
}

/// Evaluates the NLP at `u` and, with `qp`, builds the QP there.
pub(super) fn evaluate_at<const N: usize>(
    problem: &MpcProblem,
    input: &MpcInput,
    settings: &SolverSettings,
    u: &[[f64; 3]],
    workspace: &mut MpcWorkspace<N>,
    build: bool,
) -> Result<NlpValues, SolveError> {
    validate::<N>(problem, input, settings)?;
    let nc = problem.params.control_horizon;
    if u.len() != nc {
        return Err(SolveError::IterateLength {
            expected: nc,
            found: u.len(),
        });
    }
    if !u.iter().flatten().all(|x| x.is_finite()) {
        return Err(SolveError::NonFiniteInput { field: "iterate" });
    }
    let setup = setup(problem, input, settings);
    workspace.stages.forget_distances();
    let level = if build {
        Derivatives::Hessian
    } else {
        Derivatives::None
    };
    let eval = formulation::evaluate(&setup, u, &mut workspace.stages, level);
    if build {
        workspace.qp_rows_for = (0, 0);
        build_qp(&setup, u, &workspace.stages, &mut workspace.qp, false)?;
        workspace.qp_rows_for = (setup.np, setup.nc);
    }
    Ok(NlpValues {
        cost: eval.cost,
        merit: eval.merit(settings.soft_penalty),
        max_constraint_violation: eval.max_violation,
    })
}

/// Builds the QP at `u`: Hessian (settled to a positive definite model),
/// gradient, bounds and rows. With `keep_rows` the QP holds the rows of a
/// complete build with the same horizons, and only the end-effector rows
/// (`J_e(q_0)`) are rewritten, which the QP then rescans alone: the
/// position, acceleration and jerk rows depend on N_p and N_c only, and
/// rewriting and rescanning all 189 rows at the baseline ξ was 2.9 % of the
/// closed loop's instructions (2.5 % at the tuned ξ; callgrind, 12
/// movements), about 1-2 % of its time.
fn build_qp<const N: usize>(
    setup: &Setup,
    u: &[[f64; 3]],
    stages: &Stages<N>,
    qp: &mut QpWorkspace<N>,
    keep_rows: bool,
) -> Result<(), SolveError> {
    if keep_rows {
        // The Hessian is written whole below (`QpParts::hessian`).
        qp.reset_except_rows_and_hessian();
    } else {
        qp.reset(setup.variables(), setup.rows())
            .map_err(SolveError::QpSetup)?;
    }
    let parts = if keep_rows {
        QpParts {
            hessian: true,
            rows: false,
            end_effector_rows: true,
        }
    } else {
        QpParts::ALL
    };
    if !formulation::build_qp(setup, u, stages, qp, parts) {
        return Err(SolveError::NumericalOverflow);
    }
    settle_hessian_model(setup, stages, qp);
    Ok(())
}

/// Steps down the [`HessianModel`]s from the one the QP was just given
/// until its Hessian is positive definite: the QP must be convex. The test
/// is the QP's Cholesky factorization for the Hessian's block pattern
/// ([`QpWorkspace::factor_semiseparable_hessian`]), which its next solve
/// then uses, so the model that passes costs no second one.
///
/// Why exact: near the C-arm's singularity (the arm across the rail) the
/// Gauss-Newton model is nearly flat along the self-motion, and the SQP
/// crept along it for 20-30 iterations, the whole tail of the closed-loop
/// benchmark; and where the barrier's curvature is negative, its
/// projection makes the model too curved and the steps too short (a linear
/// rate of 0.76 over 20 full steps, traced at the tuned ξ). On 12
/// closed-loop movements (callgrind, benches/README.md at 24daa1d) the exact
/// tracking Hessian took the baseline ξ from 4.00 to 2.81 SQP iterations
/// per solve (with the damping carried over); the exact barrier then took
/// it to 2.56 and the tuned ξ from 2.88 to 2.51, −1 % and −7 %
/// instructions: the exact Hessian passes in four QPs of five, and of the
/// rest two in three need Gauss-Newton.
fn settle_hessian_model<const N: usize>(
    setup: &Setup,
    stages: &Stages<N>,
    qp: &mut QpWorkspace<N>,
) {
    let mut model = setup.hessian_model;
    while !qp.factor_semiseparable_hessian() {
        if model == HessianModel::GaussNewton {
            // The QP's own factorization then reports it.
            return;
        }
        let clipping_next = model == HessianModel::Exact && stages.barrier_clipped(setup.np);
        let cap = if clipping_next {
            SHIFT_BEFORE_CLIPPING
        } else {
            f64::INFINITY
        };
        if shift_to_positive_definite(qp, cap) {
            return;
        }
        model = match model {
            // Without a clipped stage the two are the same matrix.
            HessianModel::Exact if stages.barrier_clipped(setup.np) => HessianModel::ExactTracking,
            _ => HessianModel::GaussNewton,
        };
        formulation::hessian(setup, stages, qp.hessian_mut(), model);
    }
}

/// Adds the [`HESSIAN_SHIFTS`] up to `cap` to the QP's Hessian diagonal in
/// turn until its factorization passes; true if one did (H then holds the
/// shifted matrix, factored). Otherwise H holds the last shift tried, and
/// the caller writes the next model over it.
///
/// Why: near the C-arm's singularity the exact tracking Hessian is slightly
/// indefinite along the self-motion, and the Gauss-Newton model that came
/// next is flat there: its steps ran far along it, the line search cut
/// them, the damping jumped to 0.1 and decayed again, a cycle that held
/// two closed-loop solves at the 30-iteration cap. Shifting the exact
/// model instead (an inertia correction, as IPOPT's), the baseline ξ's
/// closed loop took 1.63 → 1.53 SQP iterations per solve.
fn shift_to_positive_definite<const N: usize>(qp: &mut QpWorkspace<N>, cap: f64) -> bool {
    let n = qp.variables();
    let mut applied = 0.0;
    for &shift in HESSIAN_SHIFTS.iter().filter(|&&s| s <= cap) {
        let h = qp.hessian_mut();
        for i in 0..n {
            if let Some(x) = h.get_mut(i * n + i) {
                *x += shift - applied;
            }
        }
        applied = shift;
        if qp.factor_semiseparable_hessian() {
            return true;
        }
    }
    false
}

/// `trial = u + step·d`, moved onto the hard constraint set: the points
/// the line search and the step extension evaluate.
fn step_along(setup: &Setup, u: &[[f64; 3]], d: &[f64], step: f64, trial: &mut [[f64; 3]]) {
    for (t, (uj, dj)) in trial.iter_mut().zip(u.iter().zip(d.chunks_exact(3))) {
        for i in 0..3 {
            t[i] = uj[i] + step * dj[i];
        }
    }
    setup.project_hard(trial);
}

/// The step, in units of a full step that achieved `achieved` times the
/// predicted merit decrease, to the minimum of the quadratic through the
/// merit at 0 (slope `−2·predicted`, the QP model's) and at 1: `1/(2 − r)`,
/// at most [`MAX_EXTRAPOLATION`].
fn extrapolated_step(achieved: f64) -> f64 {
    let curvature = 2.0 - achieved;
    if curvature > 1.0 / MAX_EXTRAPOLATION {
        1.0 / curvature
    } else {
        MAX_EXTRAPOLATION
    }
}

/// How far, in multiples of the QP's step `d`, the step can go before a
/// row or bound of the QP (linearized at the point `d` starts from) reaches
/// its limit: the ratio test of the extension. Rows the step does not
/// move (those active before and after it, to rounding) do not limit it.
fn extension_room<const N: usize>(qp: &QpWorkspace<N>, d: &[f64]) -> f64 {
    let room = |value: f64, lower: f64, upper: f64| {
        if value > STILL_ROW {
            upper / value
        } else if value < -STILL_ROW {
            lower / value
        } else {
            f64::INFINITY
        }
    };
    let (lower, upper, _) = qp.row_limits();
    let mut smallest = f64::INFINITY;
    for (i, (&lo, &hi)) in lower.iter().zip(upper).enumerate() {
        let (first, coefficients) = qp.row_support(i);
        let value: f64 = coefficients
            .iter()
            .zip(d.get(first..).unwrap_or(&[]))
            .map(|(a, x)| a * x)
            .sum();
        smallest = smallest.min(room(value, lo, hi));
    }
    let (lower, upper) = qp.bounds();
    for ((&dj, &lo), &hi) in d.iter().zip(lower).zip(upper) {
        smallest = smallest.min(room(dj, lo, hi));
    }
    smallest
}

/// Renews the QP built at an earlier iterate of the same solve for `u`:
/// gradient, bounds and row limits. The row coefficients stay (they do not
/// depend on u), and so do the Hessian and the QP's factorizations until
/// [`renew_hessian`] replaces them.
fn update_qp<const N: usize>(
    setup: &Setup,
    u: &[[f64; 3]],
    stages: &Stages<N>,
    qp: &mut QpWorkspace<N>,
) -> Result<(), SolveError> {
    qp.reset_limits();
    let parts = QpParts {
        hessian: false,
        rows: false,
        end_effector_rows: false,
    };
    if !formulation::build_qp(setup, u, stages, qp, parts) {
        return Err(SolveError::NumericalOverflow);
    }
    Ok(())
}

/// The Hessian at `u` for the next QP: the curvature pass over the terms
/// the evaluation there stored, then the Hessian of the configured model,
/// settled to one that is positive definite.
fn renew_hessian<const N: usize>(
    setup: &Setup,
    u: &[[f64; 3]],
    stages: &mut Stages<N>,
    qp: &mut QpWorkspace<N>,
) {
    formulation::curvature(setup, u, stages);
    formulation::hessian(setup, stages, qp.hessian_mut(), setup.hessian_model);
    settle_hessian_model(setup, stages, qp);
}

/// KKT residual of the NLP at the point the QP was built at, with the given
/// multipliers (the QP's, or those of the previous QP): the largest of
/// - stationarity `‖∇f + Σ_i y_i·a_i + z‖_∞` (exact cost gradient, rows are
///   the exact constraint gradients at this point),
/// - violation of hard rows and bounds (soft rows may be violated: that is
///   the L1 penalty problem),
/// - complementarity: a multiplier times the distance to the side it claims
///   is active, and `(ρ − |y|)·violation` for violated soft rows, whose
///   multiplier must sit at the penalty weight.
fn kkt_residual<const N: usize>(
    qp: &QpWorkspace<N>,
    row_multipliers: &[f64],
    bound_multipliers: &[f64],
    scratch: &mut [f64],
) -> f64 {
    let n = qp.variables();
    let Some(stationarity) = scratch.get_mut(..n) else {
        return f64::INFINITY;
    };
    for (s, f) in stationarity.iter_mut().zip(qp.linear()) {
        *s = *f;
    }
    let (lb, ub) = qp.bounds();
    let mut worst = 0.0f64;
    let z = bound_multipliers;
    for (s, ((&zj, &l), &u)) in stationarity.iter_mut().zip(z.iter().zip(lb).zip(ub)) {
        *s += zj;
        worst = worst.max(l).max(-u);
        worst = worst.max(if zj > 0.0 {
            zj * u.max(0.0)
        } else {
            -zj * (-l).max(0.0)
        });
    }
    if row_multipliers.len() < qp.rows() || z.len() < n {
        return f64::INFINITY;
    }
    let (lowers, uppers, weights) = qp.row_limits();
    let rows = row_multipliers
        .iter()
        .zip(lowers.iter().zip(uppers).zip(weights));
    for (i, (&yi, ((&lower, &upper), &weight))) in rows.enumerate() {
        // Most rows are inactive; their term is zero.
        if yi != 0.0 {
            let (offset, a) = qp.row_support(i);
            for (s, aij) in stationarity.iter_mut().skip(offset).zip(a) {
                *s += yi * aij;
            }
        }
        let violation = lower.max(-upper).max(0.0);
        let side = if yi > 0.0 {
            yi * upper.max(0.0)
        } else {
            -yi * (-lower).max(0.0)
        };
        worst = worst.max(side);
        // A soft row's violation is consistent with a multiplier at ±ρ.
        worst = worst.max(if weight > 0.0 {
            (weight - yi.abs()).max(0.0) * violation
        } else {
            violation
        });
    }
    stationarity.iter().fold(worst, |acc, s| {
        if s.is_nan() {
            f64::INFINITY
        } else {
            acc.max(s.abs())
        }
    })
}

/// Predicted decrease of the merit's quadratic model along the QP step:
/// `m(0) − m(d)`, `m(d) = ∇fᵀd + ½dᵀHd + Σ_soft ρ_i·viol_i(d)`.
///
/// `m(d)` is the QP's objective at its solution, which the backend reports
/// (the built-in solver and the reference both evaluate exactly that sum), so
/// only `m(0)`, the soft rows' violation at `d = 0`, is summed here: the
/// dense `dᵀHd` was 3.5 % of a typical solve's instructions.
fn predicted_decrease<const N: usize>(qp: &QpWorkspace<N>) -> f64 {
    let (lowers, uppers, weights) = qp.row_limits();
    let mut at_zero = 0.0;
    for ((&lower, &upper), &rho) in lowers.iter().zip(uppers).zip(weights) {
        if rho > 0.0 {
            at_zero += rho * lower.max(-upper).max(0.0);
        }
    }
    at_zero - qp.objective()
}

/// The next, shorter step after the trial at `step` changed the merit by
/// `change` (rejected): the minimizer of the quadratic through the merit at
/// 0 with slope `−predicted` (the model's decrease per unit step) and the
/// trial, kept within a tenth and a half of `step` (Nocedal and Wright's
/// safeguarded interpolation); half where that quadratic has no minimum.
///
/// Against halving: steps of 1/8 and 1/16 took four or five trials, each an
/// evaluation. On 12 closed-loop movements at the baseline ξ the solves took
/// 3 % fewer instructions (2.76 instead of 2.81 SQP iterations per solve,
/// p99 11 instead of 14).
fn backtrack(step: f64, change: f64, predicted: f64) -> f64 {
    let curvature = change + step * predicted;
    let next = if change.is_finite() && curvature > 0.0 && predicted > 0.0 {
        step * step * predicted / (2.0 * curvature)
    } else {
        0.5 * step
    };
    next.clamp(0.1 * step, 0.5 * step)
}

fn clamp_to_box(u: &[f64; 3], bound: &Vector3<f64>) -> ([f64; 3], bool) {
    let mut out = *u;
    let mut changed = false;
    for i in 0..3 {
        let c = if u[i].is_nan() {
            0.0
        } else {
            clamp(u[i], -bound[i], bound[i])
        };
        changed |= c != u[i];
        out[i] = c;
    }
    (out, changed)
}

/// Consecutive samples a time budget may answer with the stored plan
/// advanced (see [`SolverSettings::time_budget_ns`]).
const MAX_STALE_STEPS: u32 = 1;

/// A QP that the solve's budget may stop (see
/// [`SolverSettings::time_budget_ns`]): stopped before an active-set
/// iteration that the QP's mean iteration so far predicts would end past
/// `budget` after `start`. Returns the report and whether it stopped. Out
/// of line: only budgeted solves take it.
#[inline(never)]
fn qp_within_budget<const N: usize>(
    backend: &mut impl QpBackend<N>,
    qp: &mut QpWorkspace<N>,
    settings: &QpSettings,
    clock: &mut impl Clock,
    start: u64,
    budget: u64,
) -> (QpReport, bool) {
    let qp_start = clock.now_ns();
    let mut checks = 0u64;
    let mut stopped = false;
    let mut stop = || {
        let now = clock.now_ns();
        let mean = now.saturating_sub(qp_start) / checks.max(1);
        checks += 1;
        stopped = now.saturating_sub(start).saturating_add(mean) > budget;
        stopped
    };
    let report = backend.solve_interruptible(qp, settings, &mut stop);
    (report, stopped)
}

/// The SQP. See the module documentation for the method.
pub(super) fn solve<const N: usize>(
    problem: &MpcProblem,
    input: &MpcInput,
    settings: &SolverSettings,
    workspace: &mut MpcWorkspace<N>,
    backend: &mut impl QpBackend<N>,
    clock: &mut impl Clock,
    observer: &mut impl SqpObserver<N>,
) -> Result<([f64; 3], SolveReport), SolveError> {
    validate::<N>(problem, input, settings)?;
    let start = match settings.time_budget_ns {
        Some(_) => clock.now_ns(),
        None => 0,
    };
    let mut setup = setup(problem, input, settings);
    let nc = setup.nc;
    let rho = settings.soft_penalty;
    let MpcWorkspace {
        qp,
        stages,
        iterate,
        trial,
        warm,
        warm_len,
        warm_damping,
        stale_steps,
        qp_rows_for,
        scratch,
        saved_row_multipliers,
        saved_bound_multipliers,
    } = workspace;
    let (Some(u), Some(trial), Some(warm)) = (
        iterate.get_mut(..nc),
        trial.get_mut(..nc),
        warm.get_mut(..nc),
    ) else {
        // Unreachable after validation (N_c ≤ N_p ≤ N); kept for totality.
        return Err(SolveError::InvalidParams(
            super::ParamsError::HorizonExceedsCapacity {
                prediction: nc,
                capacity: N,
            },
        ));
    };
    // Initial iterate: the previous solution as it was (not shifted by one
    // step), or the previous command held, made hard-feasible. In closed
    // loop the optimal plan is close to stationary in horizon-relative time:
    // the shifted plan's largest error sat at the end of the control horizon
    // (the last input, held to N_p, differs from the one before it), where
    // the first QP then stepped by 0.02-0.04 rad/s and the next iterate's
    // KKT residual was 5e-5..2e-4, above the tolerance. Unshifted, the
    // closed loop at the baseline ξ (40 movements) takes 1.62 instead of
    // 2.35 SQP iterations per solve (median one QP, p99 6 instead of 9);
    // blends between the two (the unshifted weight rising along the
    // horizon) came in between.
    let warm_started = settings.warm_start && *warm_len == nc;
    if warm_started {
        u.copy_from_slice(warm);
        // The damping carries over with the plan: consecutive samples pose
        // nearly the same problem, and where the last one needed damping
        // (near the singularity, the model flat along the self-motion) an
        // undamped first step ran to the velocity box and back, three QPs of
        // about 50 iterations each. Carried, the closed loop at the baseline
        // ξ took 2.66 instead of 3.02 SQP iterations per solve (p99 12
        // instead of 14); carrying a third or a tenth of it gave 2.73 and 2.87.
        setup.regularization = warm_damping.max(settings.regularization);
    } else {
        u.fill(setup.previous_in_box.into());
    }
    setup.project_hard(u);
    stages.forget_distances();
    let mut eval: Evaluation = formulation::evaluate(&setup, u, stages, Derivatives::Hessian);
    let mut merit = eval.merit(rho);
    if !merit.is_finite() {
        return Err(SolveError::NumericalOverflow);
    }
    let qp_settings = QpSettings {
        max_iterations: settings.max_qp_iterations,
        tolerance: settings.qp_tolerance,
        warm_start: settings.warm_start,
    };
    let mut report = SolveReport {
        status: SolveStatus::IterationLimit,
        sqp_iterations: 0,
        qp_iterations: 0,
        cost: eval.cost,
        kkt_residual: f64::INFINITY,
        max_constraint_violation: eval.max_violation,
        command_clamped: false,
    };
    let n = setup.variables();
    let m = setup.rows();
    // Multipliers of the last QP, carried to the next iterate: with them the
    // KKT test at that iterate needs only the QP's data, not its solution,
    // so the final, confirming QP solve is saved.
    let saved_rows = saved_row_multipliers.as_flattened_mut();
    let saved_bounds = saved_bound_multipliers.as_flattened_mut();
    let (Some(saved_rows), Some(saved_bounds)) =
        (saved_rows.get_mut(..m), saved_bounds.get_mut(..n))
    else {
        return Err(SolveError::QpSetup(crate::qp::QpError::LengthMismatch));
    };
    saved_rows.fill(0.0);
    saved_bounds.fill(0.0);
    let mut have_multipliers = false;
    // Whether this iteration's QP keeps the last one's Hessian (see below).
    let mut keep_hessian = false;
    let mut previous_kkt = f64::INFINITY;
    // Set after a poor step taken at the damping's cap: the solve then stops
    // at the next iterate unless that converged. Such solves (a joint at its
    // limit, the KKT residual stuck at 1.1e-5 against a tolerance of 1e-5,
    // steps of 1e-8 that the line search cut a thousandfold) ground on to
    // the 30-iteration cap, 17 iterations after the damping got there: 4 ms
    // of the tuned ξ's closed loop for a command that no longer changed.
    let mut stalled = false;
    let mut previous_too_curved = false;
    // A time budget may stop the first QP too where a safe answer exists
    // without it: at rest (no command in the history) the initial
    // iterate's command, which keeps the robot at rest; moving, the stored
    // plan advanced by one sample, at most MAX_STALE_STEPS samples in a row.
    let at_rest = input.previous_command == [0.0; 3] && input.command_before_previous == [0.0; 3];
    let may_stop_first_qp = at_rest || (warm_started && *stale_steps < MAX_STALE_STEPS);
    loop {
        if report.sqp_iterations == 0 {
            // Cleared until the build below completes.
            let horizons = core::mem::take(qp_rows_for);
            let same = horizons == (setup.np, setup.nc)
                && qp.variables() == setup.variables()
                && qp.rows() == setup.rows();
            build_qp(&setup, u, stages, qp, same)?;
            *qp_rows_for = (setup.np, setup.nc);
        } else {
            update_qp(&setup, u, stages, qp)?;
        }
        if have_multipliers {
            report.kkt_residual =
                kkt_residual(qp, saved_rows, saved_bounds, scratch.as_flattened_mut());
            if report.kkt_residual <= settings.tolerance {
                report.status = SolveStatus::Converged;
                break;
            }
        }
        let iteration = report.sqp_iterations;
        if iteration >= settings.max_sqp_iterations {
            report.status = SolveStatus::IterationLimit;
            break;
        }
        if stalled {
            report.status = SolveStatus::LineSearchFailure;
            break;
        }
        if let (Some(budget), true) = (settings.time_budget_ns, iteration > 0) {
            let elapsed = clock.now_ns().saturating_sub(start);
            let mean = elapsed / u64::from(iteration);
            if elapsed.saturating_add(mean) > budget {
                report.status = SolveStatus::TimeBudget;
                break;
            }
        }
        if iteration > 0 && !keep_hessian {
            // Steps are evaluated without the curvature: where the KKT test
            // above ends the solve, it is never needed. Here it is. On the
            // closed loop (40 movements) 60 % of the solves at the baseline
            // ξ and 48 % at the tuned ξ end at the first step's iterate; the
            // separate pass made the baseline's solves 6 % fewer
            // instructions (12 movements, callgrind) and the tuned ξ's the
            // same.
            renew_hessian(&setup, u, stages, qp);
        }
        observer.qp_built(iteration, qp);
        let (qp_report, stopped) = match settings.time_budget_ns {
            Some(budget) if iteration > 0 || may_stop_first_qp => {
                qp_within_budget(backend, qp, &qp_settings, clock, start, budget)
            }
            _ => (backend.solve(qp, &qp_settings), false),
        };
        report.sqp_iterations = iteration + 1;
        report.qp_iterations = report.qp_iterations.saturating_add(qp_report.iterations);
        observer.qp_solved(iteration, qp, &qp_report);
        if stopped && qp_report.status == QpStatus::IterationLimit {
            if iteration > 0 {
                // A step was taken: the iterate is the answer, as when the
                // SQP stops before an iteration.
                report.status = SolveStatus::TimeBudget;
                break;
            }
            report.status = SolveStatus::BudgetFallback;
            if at_rest {
                // Zero history: the zero plan is hard-feasible.
                if u.iter().flatten().any(|&x| x != 0.0) {
                    u.fill([0.0; 3]);
                    eval = formulation::evaluate(&setup, u, stages, Derivatives::None);
                }
                *stale_steps = 0;
            } else {
                // The stored plan one sample on, its last input held.
                u.copy_within(1.., 0);
                setup.project_hard(u);
                eval = formulation::evaluate(&setup, u, stages, Derivatives::None);
                *stale_steps += 1;
            }
            break;
        }
        if iteration == 0 {
            *stale_steps = 0;
        }
        if qp_report.status != QpStatus::Optimal || qp.solution().len() != n {
            report.status = SolveStatus::QpFailure(qp_report.status);
            break;
        }
        report.kkt_residual = kkt_residual(
            qp,
            qp.row_multipliers(),
            qp.bound_multipliers(),
            scratch.as_flattened_mut(),
        );
        let d = qp.solution();
        if report.kkt_residual <= settings.tolerance {
            report.status = SolveStatus::Converged;
            break;
        }
        let predicted = predicted_decrease(qp).max(0.0);
        let previous_merit = merit;
        let previous_damping = setup.regularization;
        // In the local phase (the residual fell fast since the last QP), a
        // full step that leaves the damping as it was keeps the Hessian for
        // the next QP (see below).
        let contracting = report.kkt_residual <= KEEP_CONTRACTION * previous_kkt;
        previous_kkt = report.kkt_residual;
        let may_keep = previous_damping == settings.regularization
            && iteration >= FIRST_KEPT_HESSIAN
            && contracting;
        let mut step = 1.0;
        let mut accepted = false;
        for _ in 0..settings.max_line_search_steps {
            step_along(&setup, u, d, step, trial);
            let candidate = formulation::evaluate(&setup, trial, stages, Derivatives::Gradient);
            let candidate_merit = candidate.merit(rho);
            // Differences below the merit's rounding are no evidence
            // either way (see MERIT_ROUNDING).
            let allowance = MERIT_ROUNDING * merit.abs().max(1.0);
            if candidate_merit.is_finite()
                && candidate_merit <= merit - ARMIJO_FRACTION * step * predicted + allowance
            {
                eval = candidate;
                merit = candidate_merit;
                accepted = true;
                break;
            }
            step = backtrack(step, candidate_merit - merit, predicted);
        }
        observer.line_search_done(
            iteration,
            report.kkt_residual,
            (accepted && trial != u).then_some(step),
            if accepted { merit } else { previous_merit },
            setup.regularization,
        );
        // A step that rounding undid (or that the projection took back) is
        // no progress either: stop instead of repeating it.
        if !accepted || trial == u {
            report.status = SolveStatus::LineSearchFailure;
            break;
        }
        // Levenberg-Marquardt adaptation: where the model predicted the
        // merit badly (backtracking, or a full step that achieved less than
        // a quarter of the prediction), the convex model lacks curvature
        // and the steps zig-zag; damp the next one. A well-predicted full
        // step relaxes the damping towards the configured floor.
        // A prediction within the merit's rounding says nothing about the model.
        let achieved = if predicted > MERIT_ROUNDING * previous_merit.abs().max(1.0) {
            (previous_merit - merit) / (step * predicted)
        } else {
            1.0
        };
        let poor = step < 1.0 || achieved < LM_POOR_RATIO;
        if poor {
            // Never below the configured floor, even one above the cap.
            let floor = settings.regularization;
            let cap = LM_DAMPING_MAX.max(floor);
            // A poor step at the cap: the model cannot be made to predict
            // the merit, and the steps are too short to matter (see
            // `stalled`).
            stalled = setup.regularization >= cap;
            setup.regularization =
                (setup.regularization * LM_FACTOR).clamp(LM_DAMPING_START.max(floor), cap);
        } else if achieved > LM_GOOD_RATIO {
            setup.regularization = (setup.regularization / LM_FACTOR).max(settings.regularization);
        }
        // Keeping the Hessian (a chord step): the model is the previous
        // one, so the next QP reuses its factorizations and the evaluation
        // skips the curvature, while the KKT test stays exact (the gradient
        // and the rows are renewed). Only in the local phase, after a full
        // step that the damping rule accepted as it was; otherwise the
        // Hessian is rebuilt at the next iterate once its KKT test has
        // failed.
        keep_hessian = may_keep && !poor && setup.regularization == previous_damping;
        u.copy_from_slice(trial);
        // Multipliers move with the primal step: y ← y + t·(y_QP − y).
        for (saved, fresh) in saved_rows.iter_mut().zip(qp.row_multipliers()) {
            *saved += step * (fresh - *saved);
        }
        for (saved, fresh) in saved_bounds.iter_mut().zip(qp.bound_multipliers()) {
            *saved += step * (fresh - *saved);
        }
        have_multipliers = true;
        // A ratio above the streak threshold twice running is the linear
        // rate of a too curved model too (22/177: 23 full steps at a rate
        // of 0.77, each achieving 1.77 times the prediction).
        let too_curved = step == 1.0 && achieved > EXTRAPOLATION_STREAK_RATIO;
        let streak = too_curved && previous_too_curved;
        previous_too_curved = too_curved;
        if (step == 1.0 && achieved > EXTRAPOLATION_RATIO) || streak {
            // Too curved a model (a shifted one, or a clipped barrier) gives
            // full steps that each cover a fraction of the way: one
            // closed-loop solve ran 30 of them at a linear rate of 0.87.
            // Not past the first row or bound the step moves towards: the
            // jerk rows are tight, and probes ten steps out crossed them
            // (a soft violation of 1e-2, a penalty of 100; only 26 of 600
            // probes succeeded at the baseline ξ before this test). Probed
            // at the cost's level only: a failed probe must leave the
            // stage data of the iterate as they are.
            let extension = extrapolated_step(achieved).min(extension_room(qp, d)) - 1.0;
            if extension >= MIN_EXTENSION {
                step_along(&setup, u, d, extension, trial);
                let probe = formulation::evaluate(&setup, trial, stages, Derivatives::None);
                if probe.merit(rho) < merit - MERIT_ROUNDING * merit.abs().max(1.0) {
                    eval = formulation::evaluate(&setup, trial, stages, Derivatives::Gradient);
                    merit = eval.merit(rho);
                    u.copy_from_slice(trial);
                    keep_hessian = false;
                }
            }
        }
    }
    report.cost = eval.cost;
    report.max_constraint_violation = eval.max_violation;
    let (command, clamped) = clamp_to_box(&u[0], &setup.velocity_max);
    report.command_clamped = clamped;
    *warm_damping = setup.regularization;
    if u.iter().flatten().all(|x| x.is_finite()) {
        warm.copy_from_slice(u);
        *warm_len = nc;
    } else {
        *warm_len = 0;
    }
    Ok((command, report))
}

#[cfg(test)]
mod tests {
    use super::{
        HESSIAN_SHIFTS, MAX_EXTRAPOLATION, backtrack, extension_room, extrapolated_step,
        shift_to_positive_definite,
    };
    use crate::qp::{QpWorkspace, Softness};

    #[test]
    fn the_extension_stops_at_the_first_limit_the_step_moves_towards() {
        let mut qp = QpWorkspace::<4>::new();
        qp.reset(3, 3).unwrap();
        // x0 ∈ [−1, 0.5]; x0 + x1 ≤ 0.3 (soft); x2 held at its (zero) limit.
        qp.row_mut(0)[0] = 1.0;
        qp.row_mut(1)[..2].copy_from_slice(&[1.0, 1.0]);
        qp.row_mut(2)[2] = 1.0;
        qp.set_row_limits(0, -1.0, 0.5, Softness::Hard).unwrap();
        qp.set_row_limits(1, f64::NEG_INFINITY, 0.3, Softness::Soft { l1_weight: 1e4 })
            .unwrap();
        qp.set_row_limits(2, -1e-17, 1e-17, Softness::Hard).unwrap();
        {
            let (lb, ub) = qp.bounds_mut();
            lb.fill(-2.0);
            ub.fill(2.0);
        }
        // Row 1 allows 0.3 / 0.1 = 3 steps, row 0 five, the bounds more;
        // row 2 is left where it is (1e-17 against 1e-13 of movement).
        let room = extension_room(&qp, &[0.1, 0.0, 1e-13]);
        assert!((room - 3.0).abs() < 1e-12, "{room}");
        // Backwards: row 0's lower limit after ten steps, the bound of x1
        // after four.
        let room = extension_room(&qp, &[-0.1, -0.5, 0.0]);
        assert!((room - 4.0).abs() < 1e-12, "{room}");
        // A step onto a limit leaves no room.
        assert_eq!(extension_room(&qp, &[0.5, -0.2, 0.0]), 1.0);
        // Nothing moving, nothing limiting.
        assert_eq!(extension_room(&qp, &[0.0; 3]), f64::INFINITY);
    }

    #[test]
    fn the_extrapolated_step_is_the_minimum_of_a_quadratic_merit() {
        // φ(t) = φ0 − 2p·t + c·t²: the QP model predicts p for t = 1 (its
        // slope is −2p), and the minimum is at p / c.
        let p = 0.3;
        for c in [0.31, 0.2, 0.1, 0.05, 0.04] {
            let achieved = (2.0 * p - c) / p;
            let minimum = p / c;
            let got = extrapolated_step(achieved);
            assert!(
                (got - minimum.min(MAX_EXTRAPOLATION)).abs() < 1e-12,
                "c {c}: {got} against {minimum}"
            );
        }
        // Flat or concave along the step: the cap.
        for achieved in [2.0, 2.5, f64::INFINITY] {
            assert_eq!(extrapolated_step(achieved), MAX_EXTRAPOLATION);
        }
    }

    #[test]
    fn the_hessian_is_shifted_just_enough_to_be_positive_definite() {
        // Two 3 × 3 blocks, block diagonal (the condensed pattern with the
        // blocks above the diagonal zero), one slightly negative pivot.
        let diagonal = |h: &[f64]| -> [f64; 6] { core::array::from_fn(|i| h[i * 6 + i]) };
        let set = |qp: &mut QpWorkspace<4>, d: [f64; 6]| {
            qp.reset(6, 0).unwrap();
            let h = qp.hessian_mut();
            for (i, x) in d.into_iter().enumerate() {
                h[i * 6 + i] = x;
            }
        };
        let mut qp = QpWorkspace::<4>::new();
        let start = [2.0, 2.0, -5e-4, 2.0, 1.0, 2.0];
        set(&mut qp, start);
        assert!(!qp.factor_semiseparable_hessian());
        assert!(shift_to_positive_definite(&mut qp, f64::INFINITY));
        // 1e-4 is not enough, 1e-3 is.
        let shifted = diagonal(qp.hessian());
        for (got, was) in shifted.iter().zip(start) {
            assert!((got - (was + 1e-3)).abs() < 1e-15, "{shifted:?}");
        }
        // Below the cap no shift is enough.
        set(&mut qp, start);
        assert!(!shift_to_positive_definite(&mut qp, 1e-4));
        // Nor is the largest for a clearly indefinite matrix.
        set(&mut qp, [2.0, -1.0, 2.0, 2.0, 2.0, 2.0]);
        assert!(!shift_to_positive_definite(&mut qp, f64::INFINITY));
        let last = HESSIAN_SHIFTS[HESSIAN_SHIFTS.len() - 1];
        assert!((diagonal(qp.hessian())[1] - (-1.0 + last)).abs() < 1e-15);
    }

    #[test]
    fn backtracking_finds_the_minimum_of_a_quadratic_merit_within_its_safeguards() {
        // φ(t) = φ0 − p·t + c·t², minimum at t* = p / (2c).
        let p = 2.0;
        for c in [2.5, 5.0, 8.0, 40.0, 1e3] {
            let change = -p + c; // φ(1) − φ0
            let minimum = p / (2.0 * c);
            let next = backtrack(1.0, change, p);
            assert!(
                (next - minimum.clamp(0.1, 0.5)).abs() < 1e-12,
                "c {c}: {next}"
            );
        }
        // From a shorter step the same quadratic, scaled.
        let (c, step) = (8.0, 0.5);
        let change = -p * step + c * step * step;
        assert!((backtrack(step, change, p) - p / (2.0 * c)).abs() < 1e-12);
    }

    #[test]
    fn backtracking_halves_without_a_usable_model() {
        for (change, predicted) in [
            (f64::NAN, 1.0),
            (f64::INFINITY, 1.0),
            (-3.0, 1.0),
            (1.0, 0.0),
        ] {
            assert_eq!(
                backtrack(0.5, change, predicted),
                0.25,
                "{change} {predicted}"
            );
        }
    }
}
