//! What a solve answers: its status and report, the errors for which no
//! solve was attempted, and the NLP's values at a point.

use crate::esdf_layers::EsdfLayersError;
use crate::qp::{QpError, QpStatus};
use crate::robot::RobotError;

use super::params::ParamsError;

/// How a solve ended. Every status comes with a usable command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolveStatus {
    /// The KKT residual reached [`SolverSettings::tolerance`](crate::mpc::SolverSettings::tolerance).
    Converged,
    /// The SQP iteration cap was reached first.
    IterationLimit,
    /// One more iteration, or one more active-set iteration of a QP after
    /// the first step, would have exceeded the time budget; the command is
    /// the best iterate's, after at least one QP step.
    TimeBudget,
    /// The time budget ran out in the first QP, so no step was taken, and
    /// the command is the answer that needs none: at rest (a zero command
    /// history) zero, so that the robot stays at rest; moving, the last
    /// solve's plan advanced by one sample (never two solves in a row, so
    /// an old plan is never followed further), or where there is no such
    /// plan, every joint one acceleration step slower than the previous
    /// command (braking to rest). The QP's working set is
    /// kept, and the next solve resumes from it (see
    /// [`SolverSettings::time_budget_ns`](crate::mpc::SolverSettings::time_budget_ns)).
    BudgetFallback,
    /// The QP subproblem did not solve; the best iterate so far is returned
    /// (where the first QP failed while moving without a stored plan to
    /// follow, the braking plan of [`BudgetFallback`](Self::BudgetFallback)
    /// instead of the previous command held).
    QpFailure(QpStatus),
    /// No step along the QP direction decreased the merit function (at a
    /// non-smooth point of the ESDF, or at the limit of floating point), or
    /// the steps stayed poor with the damping at its cap, so that further
    /// iterations would not move the iterate (a joint at its limit, the KKT
    /// residual stuck just above the tolerance). The iterate is the best found.
    LineSearchFailure,
}

/// What a solve did, clarabel style.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveReport {
    /// How the solve ended.
    pub status: SolveStatus,
    /// QP subproblems solved.
    pub sqp_iterations: u32,
    /// Total QP iterations.
    pub qp_iterations: u32,
    /// NLP cost at the returned iterate.
    pub cost: f64,
    /// KKT residual at the returned iterate, with the multipliers of the
    /// QP solved there or, after a step, of the QP that led there (`inf`
    /// if the first QP failed).
    pub kkt_residual: f64,
    /// Largest constraint violation at the returned iterate, soft
    /// constraints included, in natural units (m, rad, m/s, rad/s).
    pub max_constraint_violation: f64,
    /// The command had to be clamped into the velocity box at the end. This
    /// is a last line of defence and indicates a bug if ever true.
    pub command_clamped: bool,
}

/// Why no solve was attempted. The caller should apply [`safe_command`](super::safe_command).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SolveError {
    /// An input number is NaN or infinite.
    NonFiniteInput {
        /// Which input.
        field: &'static str,
    },
    /// The measured joint position is outside its limits.
    StateOutsideLimits {
        /// Joint index, 0-based.
        joint: usize,
    },
    /// A sphere's centre lies inside an obstacle (negative distance, read
    /// from the layers where the problem has them), where the barrier is
    /// flat and gives no direction out.
    StartsInCollision {
        /// Sphere index.
        sphere: usize,
    },
    /// A sphere's centre lies outside the ESDF's grid.
    EsdfDoesNotCoverRobot {
        /// Sphere index.
        sphere: usize,
    },
    /// The tuning parameters are unusable.
    InvalidParams(ParamsError),
    /// The robot model is unusable.
    InvalidRobot(RobotError),
    /// A solver setting is out of range.
    InvalidSettings {
        /// Which setting.
        field: &'static str,
    },
    /// The cost or its derivatives overflow `f64` for these inputs: a
    /// reference velocity or weight far beyond physical values (say 1e150).
    NumericalOverflow,
    /// A diagnostic call got an iterate of the wrong length.
    IterateLength {
        /// `N_c`.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// The QP workspace refused the problem's dimensions (a bug: they are
    /// bounded by `N` after validation).
    QpSetup(QpError),
    /// [`MpcProblem::layers`](crate::mpc::MpcProblem::layers) were built for another robot's sphere heights
    /// or from another table than [`MpcProblem::esdf`](crate::mpc::MpcProblem::esdf).
    EsdfLayers(EsdfLayersError),
}

impl core::fmt::Display for SolveError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SolveError::NonFiniteInput { field } => write!(f, "input {field} is not finite"),
            SolveError::StateOutsideLimits { joint } => {
                write!(f, "joint {} is outside its position limits", joint + 1)
            }
            SolveError::StartsInCollision { sphere } => {
                write!(f, "collision sphere {sphere} starts inside an obstacle")
            }
            SolveError::EsdfDoesNotCoverRobot { sphere } => {
                write!(f, "collision sphere {sphere} is outside the ESDF grid")
            }
            SolveError::InvalidParams(e) => write!(f, "invalid MPC parameters: {e}"),
            SolveError::InvalidRobot(e) => write!(f, "invalid robot model: {e}"),
            SolveError::InvalidSettings { field } => {
                write!(f, "solver setting {field} is out of range")
            }
            SolveError::NumericalOverflow => {
                write!(
                    f,
                    "the cost overflows for these inputs (reference or weights too large)"
                )
            }
            SolveError::IterateLength { expected, found } => {
                write!(
                    f,
                    "iterate has {found} inputs, the control horizon is {expected}"
                )
            }
            SolveError::QpSetup(e) => write!(f, "QP setup failed: {e:?}"),
            SolveError::EsdfLayers(e) => write!(f, "ESDF layers: {e}"),
        }
    }
}

/// Values of the NLP at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NlpValues {
    /// The cost, eq. 1.
    pub cost: f64,
    /// The L1 merit: cost + ρ·Σ soft violations (in row units).
    pub merit: f64,
    /// Largest violation of any constraint, natural units.
    pub max_constraint_violation: f64,
}
