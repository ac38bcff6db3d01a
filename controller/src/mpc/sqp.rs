//! The SQP loop: build the QP at the current iterate, solve it with a
//! pluggable backend, test the KKT conditions, globalize with a backtracking
//! line search on the L1 merit function.

use nalgebra::Vector3;

use crate::kinematics::{LinkFrames, sphere_centre};
use crate::qp::{QpBackend, QpReport, QpSettings, QpStatus, QpWorkspace};
use crate::robot::NUM_JOINTS;

use super::formulation::{self, Derivatives, Evaluation, Setup, Stages, clamp};
use super::hooks::{Clock, SqpObserver};
use super::outcome::{NlpValues, SolveError, SolveReport, SolveStatus};
use super::params::ParamsError;
use super::problem::{MpcInput, MpcProblem, SolverSettings};
use super::workspace::MpcWorkspace;

mod qp_model;
mod state;
mod step;
#[cfg(test)]
mod tests;

use qp_model::{build_qp, qp_at_iterate, renew_hessian};
use state::{Iterate, SolvedQp};
use step::take_step;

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

/// Stores `u` as the next solve's warm start if it is finite; returns the
/// warm start's length (0 for none).
fn store_warm_start(u: &[[f64; 3]], warm: &mut [[f64; 3]]) -> usize {
    if u.iter().flatten().all(|x| x.is_finite()) {
        warm.copy_from_slice(u);
        u.len()
    } else {
        0
    }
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
            ParamsError::HorizonExceedsCapacity {
                prediction: nc,
                capacity: N,
            },
        ));
    };
    let warm_started = settings.warm_start && *warm_len == nc;
    initial_iterate(&mut setup, settings, warm_started, warm, *warm_damping, u);
    stages.forget_distances();
    let eval: Evaluation = formulation::evaluate(&setup, u, stages, Derivatives::Hessian);
    let merit = eval.merit(rho);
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
    let mut it = Iterate::new(
        u,
        trial,
        (eval, merit),
        saved_row_multipliers.as_flattened_mut(),
        saved_bound_multipliers.as_flattened_mut(),
        (setup.rows(), n),
    )?;
    // A time budget may stop the first QP too, since a safe answer exists
    // without it (see `Fallback`).
    let at_rest = input.previous_command == [0.0; 3] && input.command_before_previous == [0.0; 3];
    let fallback = if at_rest {
        Fallback::Rest
    } else if warm_started && *stale_steps < MAX_STALE_STEPS {
        Fallback::StoredPlan
    } else {
        Fallback::Braking
    };
    let scratch = scratch.as_flattened_mut();
    loop {
        qp_at_iterate(&setup, it.u, stages, qp, qp_rows_for, report.sqp_iterations)?;
        if let Some(status) = stop_before_qp(&mut report, &it, qp, scratch, settings, clock, start)
        {
            report.status = status;
            break;
        }
        let iteration = report.sqp_iterations;
        if iteration > 0 && !it.keep_hessian {
            // Steps are evaluated without the curvature: where the KKT test
            // above ends the solve, it is never needed. Here it is.
            renew_hessian(&setup, it.u, stages, qp);
        }
        observer.qp_built(iteration, qp);
        let (qp_report, stopped) = match settings.time_budget_ns {
            Some(budget) => qp_within_budget(backend, qp, &qp_settings, clock, start, budget),
            _ => (backend.solve(qp, &qp_settings), false),
        };
        report.sqp_iterations = iteration + 1;
        report.qp_iterations = report.qp_iterations.saturating_add(qp_report.iterations);
        observer.qp_solved(iteration, qp, &qp_report);
        if stopped && qp_report.status == QpStatus::IterationLimit {
            report.status = if iteration > 0 {
                // A step was taken: the iterate is the answer, as when the
                // SQP stops before an iteration.
                SolveStatus::TimeBudget
            } else {
                fall_back(&setup, stages, &mut it, fallback, stale_steps);
                SolveStatus::BudgetFallback
            };
            break;
        }
        if iteration == 0 {
            *stale_steps = 0;
        }
        if qp_report.status != QpStatus::Optimal || qp.solution().len() != n {
            report.status = SolveStatus::QpFailure(qp_report.status);
            if iteration == 0 && fallback == Fallback::Braking {
                // Moving without a plan, the iterate is the previous
                // command held: brake instead of following it blind.
                fall_back(&setup, stages, &mut it, fallback, stale_steps);
            }
            break;
        }
        report.kkt_residual =
            kkt_residual(qp, qp.row_multipliers(), qp.bound_multipliers(), scratch);
        if report.kkt_residual <= settings.tolerance {
            report.status = SolveStatus::Converged;
            break;
        }
        let solved = SolvedQp {
            iteration,
            kkt_residual: report.kkt_residual,
            qp,
        };
        if let Some(status) = take_step(&mut setup, settings, &solved, stages, &mut it, observer) {
            report.status = status;
            break;
        }
    }
    report.cost = it.eval.cost;
    report.max_constraint_violation = it.eval.max_violation;
    let (command, clamped) = clamp_to_box(&it.u[0], &setup.velocity_max);
    report.command_clamped = clamped;
    *warm_damping = setup.regularization;
    *warm_len = store_warm_start(it.u, warm);
    Ok((command, report))
}

/// The first iterate: the previous solution as it was (not shifted by one
/// step) with the damping it ended with, or the previous command held, made
/// hard-feasible.
///
/// Unshifted: in closed loop the optimal plan is close to stationary in
/// horizon-relative time. The shifted plan's largest error sat at the end
/// of the control horizon (the last input, held to N_p, differs from the
/// one before it), where the first QP then stepped by 0.02-0.04 rad/s and
/// the next iterate's KKT residual was above the tolerance. Blends between
/// the two (the unshifted weight rising along the horizon) were no better.
///
/// The damping carries over with the plan: consecutive samples pose nearly
/// the same problem, and where the last one needed damping (near the
/// singularity, the model flat along the self-motion) an undamped first
/// step ran to the velocity box and back, three QPs of about 50 iterations
/// each.
fn initial_iterate(
    setup: &mut Setup,
    settings: &SolverSettings,
    warm_started: bool,
    warm: &[[f64; 3]],
    warm_damping: f64,
    u: &mut [[f64; 3]],
) {
    if warm_started {
        u.copy_from_slice(warm);
        setup.regularization = warm_damping.max(settings.regularization);
    } else {
        u.fill(setup.previous_in_box.into());
    }
    setup.project_hard(u);
}

/// Why the SQP stops before this iteration's QP, if it does: the KKT test
/// at the iterate with the multipliers carried from the last QP (its
/// residual goes into `report`), the iteration cap, a stall (see
/// [`Iterate::stalled`]), or a time budget that the mean iteration so far
/// says the next one would overrun.
fn stop_before_qp<const N: usize>(
    report: &mut SolveReport,
    it: &Iterate,
    qp: &QpWorkspace<N>,
    scratch: &mut [f64],
    settings: &SolverSettings,
    clock: &mut impl Clock,
    start: u64,
) -> Option<SolveStatus> {
    if it.have_multipliers {
        report.kkt_residual = kkt_residual(qp, it.row_multipliers, it.bound_multipliers, scratch);
        if report.kkt_residual <= settings.tolerance {
            return Some(SolveStatus::Converged);
        }
    }
    let iteration = report.sqp_iterations;
    if iteration >= settings.max_sqp_iterations {
        return Some(SolveStatus::IterationLimit);
    }
    if it.stalled {
        return Some(SolveStatus::LineSearchFailure);
    }
    if let (Some(budget), true) = (settings.time_budget_ns, iteration > 0) {
        let elapsed = clock.now_ns().saturating_sub(start);
        let mean = elapsed / u64::from(iteration);
        if elapsed.saturating_add(mean) > budget {
            return Some(SolveStatus::TimeBudget);
        }
    }
    None
}

/// The answer when a time budget stops the first QP, where no step was
/// taken: one that needs no QP and is hard-feasible.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Fallback {
    /// At rest (a zero command history): the zero plan, which keeps the
    /// robot at rest.
    Rest,
    /// Moving, after a solve that did not fall back itself: its plan one
    /// sample on, its last input held (at most [`MAX_STALE_STEPS`] samples
    /// in a row, so that an old plan is not followed further).
    StoredPlan,
    /// Moving without a plan to follow (a reset workspace, a restart, or
    /// right after a fallback): every joint slows by one acceleration step
    /// per sample from the previous command, down to rest.
    ///
    /// Why: without an answer here this first QP has to finish, and from a
    /// reset workspace while moving it takes up to 500 active-set
    /// iterations (1.8 ms on the reference machine against a 150 µs
    /// budget, `adversarial`).
    Braking,
}

/// Replaces the iterate by the [`Fallback`]'s plan, its evaluation
/// following it.
fn fall_back<const N: usize>(
    setup: &Setup,
    stages: &mut Stages<N>,
    it: &mut Iterate,
    fallback: Fallback,
    stale_steps: &mut u32,
) {
    match fallback {
        Fallback::Rest => {
            // Zero history: the zero plan is hard-feasible.
            if it.u.iter().flatten().any(|&x| x != 0.0) {
                it.u.fill([0.0; 3]);
                it.eval = formulation::evaluate(setup, it.u, stages, Derivatives::None);
            }
            *stale_steps = 0;
        }
        Fallback::StoredPlan => {
            it.u.copy_within(1.., 0);
            setup.project_hard(it.u);
            it.eval = formulation::evaluate(setup, it.u, stages, Derivatives::None);
            *stale_steps += 1;
        }
        Fallback::Braking => {
            setup.braking_plan(it.u);
            it.eval = formulation::evaluate(setup, it.u, stages, Derivatives::None);
            *stale_steps = stale_steps.saturating_add(1);
        }
    }
}
