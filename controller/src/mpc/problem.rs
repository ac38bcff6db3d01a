//! What a solve is asked: the problem (robot, environment, parameters),
//! the measurement and user input of one control step, and the solver's
//! settings.

use crate::esdf::EsdfView;
use crate::esdf_layers::EsdfLayers;
use crate::robot::RobotModel;

use super::formulation::HessianModel;
use super::outcome::SolveError;
use super::params::MpcParams;

/// Everything that defines the optimization problem apart from the
/// measurement: the robot, the environment and the tuning parameters.
#[derive(Clone, Copy, Debug)]
pub struct MpcProblem<'a> {
    /// The robot model (limits, spheres, sample time).
    pub robot: &'a RobotModel,
    /// The environment's signed distance field.
    pub esdf: EsdfView<'a>,
    /// Optional layers of `esdf` at this robot's sphere heights
    /// ([`EsdfLayers::build`]): the same field with 2.3× fewer instructions
    /// per query, which saves about 20 % of a baseline solve. `None` reads
    /// the 3D table.
    pub layers: Option<EsdfLayers<'a>>,
    /// Tuning parameters ξ and α.
    pub params: MpcParams,
}

/// The measurement and user input of one control step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MpcInput {
    /// Measured joint positions `q_0`.
    pub q: [f64; 3],
    /// User reference velocity of the end-effector (ẋ, ẏ, θ̇), held over the
    /// horizon.
    pub reference_velocity: [f64; 3],
    /// The joint-velocity command applied in the last step, `u_{−1}`.
    pub previous_command: [f64; 3],
    /// The command applied the step before, `u_{−2}`.
    pub command_before_previous: [f64; 3],
}

/// Solver settings; [`Default`] documents the defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolverSettings {
    /// SQP iteration cap (QP solves per control step).
    pub max_sqp_iterations: u32,
    /// Iteration cap of each QP solve.
    pub max_qp_iterations: u32,
    /// Optimality tolerance of each QP solve.
    pub qp_tolerance: f64,
    /// KKT residual at which the SQP has converged: a `Converged` status
    /// always comes with a residual at most this.
    pub tolerance: f64,
    /// Wall-time budget of one solve in nanoseconds, measured with the
    /// caller's [`Clock`](crate::mpc::Clock); `None` for no budget.
    ///
    /// The SQP stops before an iteration that its mean iteration so far
    /// predicts would overrun, and a QP after the first step stops before
    /// an active-set iteration that the QP's mean iteration predicts would
    /// overrun; the answer is then the iterate so far
    /// ([`SolveStatus::TimeBudget`](crate::mpc::SolveStatus::TimeBudget)). The first QP stops the same way
    /// wherever an answer without any step is safe
    /// ([`SolveStatus::BudgetFallback`](crate::mpc::SolveStatus::BudgetFallback)): at rest
    /// (a zero command history), where the command is zero; while moving
    /// after a solve that did not fall back itself, the last plan advanced
    /// by one sample; while moving otherwise (a reset workspace, a restart,
    /// the solve right after a fallback), a braking plan: every joint one
    /// acceleration step slower per sample than the previous command, down
    /// to rest. The QP keeps its working set, so the next solve resumes it:
    /// at rest it meets the same QP while the reference stays, and
    /// finishes it within a few samples (the start is delayed by those).
    /// So the budget bounds every solve, up to an active-set iteration
    /// longer than the mean that predicted it and the fallback's
    /// evaluation; a machine too slow for any QP brakes the robot to rest
    /// and holds it there.
    pub time_budget_ns: Option<u64>,
    /// L1 weight ρ of every soft row (jerk, position, end-effector velocity).
    pub soft_penalty: f64,
    /// Levenberg-Marquardt term added to the Hessian diagonal: the floor
    /// of the adaptive damping (see the module documentation).
    pub regularization: f64,
    /// Trials of the line search before it gives up: the full step, then
    /// steps each a tenth to a half of the last (interpolated).
    pub max_line_search_steps: u32,
    /// Start from the previous solution (unshifted) and the QP's last working set.
    pub warm_start: bool,
    /// The most exact Hessian model the QP gets; where its Hessian is not
    /// positive definite the SQP steps down the list of [`HessianModel`]
    /// (see the module documentation). [`HessianModel::GaussNewton`] is the
    /// model of earlier versions.
    pub hessian_model: HessianModel,
}

impl Default for SolverSettings {
    /// 30 SQP iterations, 500 QP iterations (a cold start adds about one
    /// active constraint per iteration, and up to 3·N_c may be active), QP tolerance 1e-10, KKT
    /// tolerance 1e-5, no time budget, ρ = 1e4, regularization 1e-8 (small
    /// against the Hessian's scale ~Q·|J_e|², so it slows convergence
    /// negligibly), 30 line-search trials, warm start on, the exact
    /// Hessian where it is positive definite.
    fn default() -> Self {
        SolverSettings {
            max_sqp_iterations: 30,
            max_qp_iterations: 500,
            qp_tolerance: 1e-10,
            tolerance: 1e-5,
            time_budget_ns: None,
            soft_penalty: 1e4,
            regularization: 1e-8,
            max_line_search_steps: 30,
            warm_start: true,
            hessian_model: HessianModel::Exact,
        }
    }
}

impl SolverSettings {
    /// Checks every setting (what `solve` checks on each call): caps at
    /// least 1, tolerances and ρ positive and finite, the regularization
    /// finite and not negative. The error names the field.
    pub fn validate(&self) -> Result<(), SolveError> {
        let bad = |field| Err(SolveError::InvalidSettings { field });
        if self.max_sqp_iterations == 0 {
            return bad("max_sqp_iterations");
        }
        if self.max_qp_iterations == 0 {
            return bad("max_qp_iterations");
        }
        if !(self.qp_tolerance.is_finite() && self.qp_tolerance > 0.0) {
            return bad("qp_tolerance");
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return bad("tolerance");
        }
        if !(self.soft_penalty.is_finite() && self.soft_penalty > 0.0) {
            return bad("soft_penalty");
        }
        if !(self.regularization.is_finite() && self.regularization >= 0.0) {
            return bad("regularization");
        }
        if self.max_line_search_steps == 0 {
            return bad("max_line_search_steps");
        }
        Ok(())
    }
}
