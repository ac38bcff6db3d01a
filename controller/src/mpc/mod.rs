//! The MPC shared controller (paper eqs. 1-6) and its SQP solver.
//!
//! # Problem
//! Decision variables are the joint velocities `u_0..u_{N_c-1}` (3·N_c
//! numbers); later inputs hold `u_{N_c-1}`. The state follows the
//! integrator `q_{k+1} = q_k + Ts·u_k` from the measured `q_0`. The cost is
//!
//! `α·Σ_{k<N_c} ‖J_e(q_k)·u_k − ẋ_d‖²_Q + (1−α)·Σ_{k=1..N_p} Σ_m c1 / (1 + exp(c2·(sd_m(q_k) − r_m)))`
//!
//! with `sd_m` the ESDF distance at sphere `m`'s centre and `r_m` its radius
//! (the paper's `c3 = r_cs`).
//!
//! # Method, and why
//! The dynamics are linear, so the states can be eliminated exactly
//! ("condensing"): `q_k` is an affine function of `u` and the QP has only
//! 3·N_c variables. All nonlinearity sits in the cost (through `J_e(q_k)` and
//! the barrier); every constraint is linear in u. That makes an SQP on a
//! small dense QP the natural method:
//! - tracking is a least-squares term, so the Gauss-Newton Hessian `2·GᵀQG`
//!   (including the dependence of `J_e` on earlier inputs through `q_k`) is
//!   PSD and exact at zero residual; the gradient is exact. The residual is
//!   not small wherever the limits keep the robot from following the user,
//!   and near the C-arm's singularity (the arm across the rail, where rail
//!   and arm move the end effector alike) Gauss-Newton is nearly flat along
//!   the self-motion, where the SQP creeps. So the QP gets the exact
//!   tracking Hessian, with the residual's curvature (`Σ_i w_i·∇²(J_e u_k)_i`,
//!   closed form, same block pattern), wherever the whole Hessian is then
//!   positive definite, and Gauss-Newton elsewhere (the test is the QP's
//!   Cholesky factorization for the Hessian's block pattern, which it then
//!   uses);
//! - the barrier's curvature is exact and then convexified per stage: the
//!   Hessian of `Σ_m B(sd_m(q_k))` in `q_k` (sigmoid curvature, the ESDF
//!   spline's Hessian and the kinematic chain's second derivatives), with
//!   its negative eigenvalues set to zero (closed form, 3×3). Against the
//!   Gauss-Newton model `max(B'', 0)·∇sd ∇sdᵀ` it keeps the curvature that
//!   rotating links and curved obstacles add. Where the projection changed
//!   a stage, the QP first gets the unprojected curvature: a clipped
//!   negative eigenvalue makes the model too curved and the steps too
//!   short. Where the exact Hessian is not positive definite, the SQP first
//!   shifts it, `H + δ·I` with `δ` = 1e-4, 1e-3, 1e-2 (an inertia correction
//!   as in IPOPT), then steps down [`HessianModel`] (exact tracking with the
//!   projected barrier, shifted up to 0.1, then Gauss-Newton): Gauss-Newton
//!   is flat along the self-motion near the C-arm's singularity, a shifted
//!   exact model is not (see `settle_hessian_model` in `sqp/qp_model.rs`;
//!   [`SolverSettings::hessian_model`] caps the model);
//! - a small Levenberg-Marquardt term makes the Hessian positive definite,
//!   and grows where the model is poor (see below).
//!
//! Because `∂q_k/∂u` is `Ts` times a block selector, all contributions sum as
//! suffix sums over stages and the Hessian is filled in `O(N_p + N_c²)` 3×3
//! blocks. The QP (dense, condensed) goes to a [`QpBackend`], by default the
//! built-in dual active-set solver [`BuiltinQp`], warm started with the last
//! working set; a dual active-set method suits this size (tens of variables,
//! a few hundred rows, few active) and re-solves cheaply from a warm start.
//! Steps are globalized by a backtracking Armijo line search on the exact L1
//! merit `cost + ρ·Σ soft violations`. The first iterate is the previous
//! solution as it was, not shifted by one step (or the previous command
//! held): see below.
//!
//! Where the exact Hessian is indefinite, the convex model neglects the
//! barrier's concave parts and possibly the tracking residual's curvature.
//! Where they matter (the user pushes into an obstacle, or two ways around
//! it compete) a plain SQP zig-zags: the step `u_0` flips sign from one
//! iteration to the next and the KKT residual stalls. The damping therefore
//! adapts as in Levenberg-Marquardt methods: after a step the line search
//! had to shorten, or one that achieved less than a quarter of the
//! predicted merit decrease, it grows threefold (from at least 0.1, at most
//! 1e3); after a full step achieving more than three quarters it shrinks
//! threefold, down to [`SolverSettings::regularization`]. A warm-started
//! solve starts from the damping the last one ended with (consecutive
//! samples pose nearly the same problem). H stays SPD and the convergence
//! test uses the exact gradient, so the solution is unchanged; only the path
//! is. The factor is 3 because with 10 the damping of some cold starts
//! oscillates between two values a decade apart, one too short, one too
//! long.
//!
//! A model too curved along the step (a shifted one, or a clipped barrier)
//! shows in a full step achieving more than 1.8 times the predicted
//! decrease, or more than 1.5 times twice running: the SQP then probes the
//! minimum of the quadratic through the merit at 0 and 1 (at most ten steps
//! out, and not past the first row or bound of the QP that the step moves
//! towards) and takes it if the merit is lower there (`EXTRAPOLATION_RATIO`
//! in `sqp/step.rs`). Such a model otherwise converges at a slow linear
//! rate, each full step covering a fraction of the way.
//!
//! In the local phase (from the second SQP step on, once the KKT residual
//! falls tenfold per step), a full step that leaves the damping as it was
//! keeps the Hessian for the next QP (a chord step): the constraints are
//! linear in u, so the QP's rows do not change either, and the QP solver
//! reuses its Cholesky factor and the working set's factorization
//! ([`crate::qp::QpWorkspace::reset_limits`]) and no curvature pass runs
//! (see below). The gradient, the row limits and with them the KKT test are
//! exact at every iterate, so the solution is that of a full SQP; only the
//! model of later steps is older (see `KEEP_CONTRACTION` in `sqp/step.rs`).
//!
//! A step's trial points are evaluated without the curvature blocks (the
//! barrier's exact Hessian per stage, the tracking residual's second
//! order): the evaluation stores each sphere's ESDF derivatives, the
//! sigmoid's slope and bend and the stage's link frames, and where the KKT
//! test at the accepted point fails, a separate curvature pass builds the
//! blocks from them without reading the ESDF or redoing the kinematics.
//! Where the first step's iterate passes the test, its Hessian is never
//! built.
//!
//! The iterate and the QP's working set are carried unshifted from one
//! sample to the next: in closed loop the optimal plan is close to
//! stationary in horizon-relative time (limits at the end of the horizon,
//! the held last input), so the same indices are mostly right, while a
//! shifted plan has its largest error at the end of the control horizon,
//! where the first QP then has to correct it.
//!
//! The measured effect of these choices is in `benches/README.md`.
//!
//! # Constraints
//! - velocity `|u_k| ≤ v_max`: variable bounds, hard;
//! - acceleration `|u_k − u_{k−1}| ≤ a_max·Ts`, `k < N_c`: hard. `u_{−1}` is
//!   the last applied command *clamped into the velocity box*: then holding
//!   it satisfies both hard sets, so they are never jointly infeasible. The
//!   first step is folded into the bounds of `u_0`;
//! - jerk `|u_k − 2u_{k−1} + u_{k−2}| ≤ j_max·Ts²`, `k < N_c`, with the last
//!   two applied commands as history: soft, because jerk-limited braking can
//!   conflict with the acceleration history;
//! - joint positions `q_min ≤ q_k ≤ q_max`, `k = 1..N_p`: soft, rows scaled
//!   by `1/Ts` so that every row reads in velocity units;
//! - end-effector velocity `|J_e(q_0)·u_k| ≤ ee_velocity_max`, `k < N_c`,
//!   with the Jacobian at the measured state `q_0`: soft. Exact for the
//!   command that is applied (`u_0`), an approximation for later stages, and
//!   linear in u. With `J_e(q_k)` the rows would be nonlinear, and their
//!   curvature, weighted by multipliers up to ρ, would be missing from the
//!   Hessian: wherever the bound is active the SQP would creep.
//!
//! The command history (`u_{−1}`, `u_{−2}`) enters the acceleration and jerk
//! rows clamped into the velocity box: a command outside it was never
//! feasible, and a huge one would overflow the rows.
//!
//! Soft rows carry an exact L1 penalty `ρ` ([`SolverSettings::soft_penalty`]),
//! exact whenever `ρ` exceeds the constraint's multiplier. With rows in
//! velocity units the multipliers are bounded by the cost's sensitivity to a
//! velocity change, at most a few hundred for the tuner's parameter box
//! (Q ≤ 10, c1 ≤ 20, c2 ≤ 50), so the default `1e4` is exact in practice.
//! The iterate is kept inside the hard set throughout; since every hard
//! constraint is linear the QP is feasible at `d = 0`.
//!
//! # Convergence and limits
//! The solve stops when the NLP's KKT residual (stationarity of the
//! Lagrangian with the exact gradient and the QP multipliers, hard
//! violation, complementarity) at the iterate is below
//! [`SolverSettings::tolerance`]; otherwise at the SQP iteration cap, on a QP
//! failure, when the line search cannot decrease the merit (or a step is
//! still poor with the damping at its cap), or when the
//! time budget would be exceeded by one more iteration of the mean length so
//! far (measured with a caller's [`Clock`]). It returns the best iterate
//! found (the merit decreases monotonically, up to its rounding: the line
//! search accepts a trial within `1e-12·|merit|` of the required decrease,
//! since below that it would compare noise) and its `u_0`, except where the
//! budget ran out in the first QP: then the answer is one that needs no
//! step (see [`SolverSettings::time_budget_ns`]).
//!
//! After a step the KKT residual is first measured at the new iterate with
//! the multipliers of the QP that led there (moved by the step length), as
//! acados does: the QP rows of the new iterate are needed anyway, and when
//! that test passes the confirming QP solve is saved.
//!
//! # Memory
//! [`MpcWorkspace<N>`] holds all storage, allocated once by the caller (on
//! the heap with [`MpcWorkspace::init_in_place`], or in a static). Nearly
//! all of it is the [`QpWorkspace<N>`] with its dense `3N × 3N` matrices and
//! `12N × 3N` rows (1093296 bytes for `N = 40`, see [`crate::qp`]). For
//! `N = 40` the whole workspace is 1178776 bytes (1.12 MiB):
//! its own storage takes 85480 bytes on top of the QP (stage Jacobians and
//! link frames, tracking and barrier curvature blocks, the per-sphere terms
//! the curvature pass reads (35840 bytes), cached sphere distances,
//! iterates, multipliers and the warm start), checked with `size_of` by the
//! test `workspace_size_is_documented`. Size it with the
//! largest horizon used.

mod formulation;
mod hooks;
mod outcome;
mod params;
mod problem;
mod sqp;
mod workspace;

pub use formulation::HessianModel;
pub use hooks::{Clock, NoClock, NoObserver, SqpObserver};
pub use outcome::{NlpValues, SolveError, SolveReport, SolveStatus};
pub use params::{DEFAULT_BLENDING, MAX_BARRIER_OFFSET, MpcParams, ParamsError};
pub use problem::{MpcInput, MpcProblem, SolverSettings};
pub use workspace::MpcWorkspace;

use crate::qp::{BuiltinQp, QpBackend};
use crate::robot::RobotModel;

/// Computes the next joint-velocity command with the built-in QP solver and
/// no time budget. See [`solve_with`].
pub fn solve<const N: usize>(
    problem: &MpcProblem,
    input: &MpcInput,
    settings: &SolverSettings,
    workspace: &mut MpcWorkspace<N>,
) -> Result<([f64; 3], SolveReport), SolveError> {
    sqp::solve(
        problem,
        input,
        settings,
        workspace,
        &mut BuiltinQp,
        &mut NoClock,
        &mut NoObserver,
    )
}

/// Computes the next joint-velocity command `u_0` with a chosen QP backend,
/// clock (for [`SolverSettings::time_budget_ns`]) and observer.
///
/// The command always lies in the velocity box and is finite. On `Err` the
/// caller should apply [`safe_command`].
pub fn solve_with<const N: usize>(
    problem: &MpcProblem,
    input: &MpcInput,
    settings: &SolverSettings,
    workspace: &mut MpcWorkspace<N>,
    backend: &mut impl QpBackend<N>,
    clock: &mut impl Clock,
    observer: &mut impl SqpObserver<N>,
) -> Result<([f64; 3], SolveReport), SolveError> {
    sqp::solve(
        problem, input, settings, workspace, backend, clock, observer,
    )
}

/// Evaluates the NLP at the input sequence `u` (length `N_c`), for
/// diagnostics and tests.
pub fn evaluate<const N: usize>(
    problem: &MpcProblem,
    input: &MpcInput,
    settings: &SolverSettings,
    u: &[[f64; 3]],
    workspace: &mut MpcWorkspace<N>,
) -> Result<NlpValues, SolveError> {
    sqp::evaluate_at(problem, input, settings, u, workspace, false)
}

/// Evaluates the NLP at `u` and builds the SQP's QP there, readable with
/// [`MpcWorkspace::qp`]: its linear term is the exact cost gradient, its
/// Hessian the convexified Gauss-Newton one, its rows the linearized
/// constraints in the step `d = u⁺ − u`.
pub fn linearize<const N: usize>(
    problem: &MpcProblem,
    input: &MpcInput,
    settings: &SolverSettings,
    u: &[[f64; 3]],
    workspace: &mut MpcWorkspace<N>,
) -> Result<NlpValues, SolveError> {
    sqp::evaluate_at(problem, input, settings, u, workspace, true)
}

/// The fallback command when [`solve`] returns an error: the previous
/// command clamped into the velocity box, then moved one acceleration step
/// (`a_max·Ts`) toward zero per joint, stopping at zero. A non-finite
/// previous component becomes zero. The result is always finite and inside
/// the velocity box.
pub fn safe_command(robot: &RobotModel, previous_command: &[f64; 3]) -> [f64; 3] {
    let limits = &robot.limits;
    let mut out = [0.0; 3];
    for (i, slot) in out.iter_mut().enumerate() {
        let v_max = limits.velocity_max[i];
        let step = limits.acceleration_max[i] * robot.sample_time;
        let p = previous_command[i];
        if !(p.is_finite() && v_max.is_finite() && step.is_finite()) {
            continue;
        }
        *slot = formulation::braked(p, v_max, step);
    }
    out
}
