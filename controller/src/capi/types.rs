//! The C ABI's vocabulary: the workspace's capacity, size and alignment,
//! the status and link codes, the C-layout mirrors of the robot, parameters,
//! input and report with their conversions, the workspace behind the opaque
//! pointer, and the caller's clock.

use core::mem::{align_of, size_of};

use crate::esdf::EsdfView;
use crate::mpc::{
    Clock, MpcInput, MpcParams, MpcWorkspace, SolveError, SolveReport, SolveStatus, SolverSettings,
};
use crate::qp::QpStatus;
use crate::robot::{CollisionSphere, JointLimits, Link, MAX_SPHERES, NUM_JOINTS, RobotModel};

/// Horizon capacity `N` of the C ABI's workspace: `N_p ≤ 40`.
pub const MPC_HORIZON_CAPACITY: usize = 40;

/// Most collision spheres an [`MpcRobot`] holds.
pub const MPC_MAX_SPHERES: usize = MAX_SPHERES;

/// Size in bytes of the opaque workspace the caller provides: 1.25 MiB
/// reserved, of which the current solver uses 1179920 bytes (1.13 MiB,
/// checked by the test `the_documented_workspace_use_is_its_size`). A fixed
/// reservation keeps the ABI (and C code compiled against an older header)
/// stable while the solver's storage changes; a compile-time assertion
/// below fails the build if it ever outgrows the reservation.
pub const MPC_WORKSPACE_SIZE: usize = 1_310_720;

const _: () = assert!(
    size_of::<CWorkspace>() <= MPC_WORKSPACE_SIZE,
    "the workspace outgrew MPC_WORKSPACE_SIZE: raise it here and in the header"
);

/// Alignment in bytes the workspace memory must have.
pub const MPC_WORKSPACE_ALIGN: usize = align_of::<CWorkspace>();

// Status codes returned by every function.
/// Success.
pub const MPC_OK: i32 = 0;
/// A pointer argument is null.
pub const MPC_ERROR_NULL_POINTER: i32 = 1;
/// The workspace size given to [`mpc_init`] is below [`MPC_WORKSPACE_SIZE`].
pub const MPC_ERROR_WORKSPACE_TOO_SMALL: i32 = 2;
/// The workspace pointer is not aligned to [`MPC_WORKSPACE_ALIGN`].
pub const MPC_ERROR_WORKSPACE_MISALIGNED: i32 = 3;
/// The workspace was not (successfully) initialized by [`mpc_init`].
pub const MPC_ERROR_NOT_INITIALIZED: i32 = 4;
/// The robot description is invalid (a bad number, sphere count or link code).
pub const MPC_ERROR_INVALID_ROBOT: i32 = 5;
/// The ESDF bytes are not a valid table (header, length, checksum or a
/// non-finite value).
pub const MPC_ERROR_INVALID_ESDF: i32 = 6;
/// The parameters are out of range (horizons, weights, blending).
pub const MPC_ERROR_INVALID_PARAMS: i32 = 7;
/// A number of the solve input is NaN or infinite.
pub const MPC_ERROR_NON_FINITE_INPUT: i32 = 8;
/// The measured joint position is outside its limits.
pub const MPC_ERROR_STATE_OUTSIDE_LIMITS: i32 = 9;
/// A collision sphere starts inside an obstacle.
pub const MPC_ERROR_STARTS_IN_COLLISION: i32 = 10;
/// A collision sphere lies outside the ESDF grid.
pub const MPC_ERROR_ESDF_DOES_NOT_COVER_ROBOT: i32 = 11;
/// The cost overflows for these inputs (absurd reference or weights).
pub const MPC_ERROR_NUMERICAL_OVERFLOW: i32 = 12;
/// [`mpc_last_report`] was called before any [`mpc_solve`].
pub const MPC_ERROR_NO_REPORT: i32 = 13;
/// An internal inconsistency (a bug); the safe command was applied.
pub const MPC_ERROR_INTERNAL: i32 = 14;

// How a solve ended ([`MpcReport::solve_status`]).
/// The KKT residual reached the tolerance.
pub const MPC_SOLVE_CONVERGED: i32 = 0;
/// The SQP iteration cap was reached first.
pub const MPC_SOLVE_ITERATION_LIMIT: i32 = 1;
/// The time budget stopped the solve.
pub const MPC_SOLVE_TIME_BUDGET: i32 = 2;
/// A QP subproblem failed ([`MpcReport::qp_failure`] tells how); the
/// command is the best iterate, or braking where the first QP failed while
/// moving without a stored plan.
pub const MPC_SOLVE_QP_FAILURE: i32 = 3;
/// The line search found no decrease of the merit function, or only poor
/// steps with the damping at its cap; the command is the best iterate's.
pub const MPC_SOLVE_LINE_SEARCH_FAILURE: i32 = 4;
/// No solve happened: the last [`mpc_solve`] returned an error.
pub const MPC_SOLVE_NOT_SOLVED: i32 = 5;
/// The time budget ran out in the first QP: the command is zero at rest,
/// else the last plan advanced by one sample (never twice in a row), else
/// the previous command one acceleration step slower per joint (braking).
pub const MPC_SOLVE_BUDGET_FALLBACK: i32 = 6;

// Why a QP failed ([`MpcReport::qp_failure`]).
/// No QP failure.
pub const MPC_QP_NONE: i32 = 0;
/// The QP hit its iteration cap.
pub const MPC_QP_ITERATION_LIMIT: i32 = 1;
/// The QP's hard constraints admit no point.
pub const MPC_QP_INFEASIBLE: i32 = 2;
/// The QP was not a finite convex problem.
pub const MPC_QP_NOT_CONVEX: i32 = 3;

// Link codes of [`MpcSphere::link`].
/// The carriage on the rail (moved by `q1`).
pub const MPC_LINK_CARRIAGE: u32 = 0;
/// The arm turned by `q2`.
pub const MPC_LINK_ARM: u32 = 1;
/// The C-arm turned by `q3`.
pub const MPC_LINK_C_ARM: u32 = 2;

/// The solver workspace of the C ABI's capacity.
pub(super) type Solver = MpcWorkspace<MPC_HORIZON_CAPACITY>;

/// A monotonic clock for [`mpc_set_time_budget`]: nanoseconds since any
/// fixed origin, from the `user` pointer given with it.
pub type MpcClockFn = Option<unsafe extern "C" fn(user: *mut core::ffi::c_void) -> u64>;

/// The caller's clock and its `user` pointer, as the solver's [`Clock`].
#[derive(Clone, Copy)]
pub(super) struct CallerClock {
    pub(super) read: unsafe extern "C" fn(user: *mut core::ffi::c_void) -> u64,
    pub(super) user: *mut core::ffi::c_void,
}

impl Clock for CallerClock {
    fn now_ns(&mut self) -> u64 {
        // SAFETY: the contract of `mpc_set_time_budget`: the function may be
        // called with `user` from the solving thread while it is set.
        unsafe { (self.read)(self.user) }
    }
}

/// Marks an initialized workspace ("MPCWSv01" read as a little-endian
/// `u64`), so that a zeroed or stale buffer is refused instead of used.
pub(super) const WORKSPACE_MAGIC: u64 = u64::from_le_bytes(*b"MPCWSv01");

/// A collision sphere, C layout (mirror of [`CollisionSphere`]).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MpcSphere {
    /// `MPC_LINK_CARRIAGE`, `MPC_LINK_ARM` or `MPC_LINK_C_ARM`.
    pub link: u32,
    /// Explicit padding, ignored.
    pub reserved: u32,
    /// Offset in the link frame: along, left (m) and absolute height (m).
    pub offset: [f64; 3],
    /// Radius (m).
    pub radius: f64,
}

/// The robot model, C layout (mirror of [`RobotModel`] and [`JointLimits`]).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MpcRobot {
    /// World (x, y) of the rail origin (m).
    pub rail_origin: [f64; 2],
    /// Rail direction from the world x axis (rad).
    pub rail_angle: f64,
    /// Distance from the `q2` axis to the `q3` axis (m).
    pub arm_length: f64,
    /// Distance from the `q3` axis to the isocentre (m).
    pub c_arm_reach: f64,
    /// Lower joint position bounds.
    pub position_min: [f64; NUM_JOINTS],
    /// Upper joint position bounds.
    pub position_max: [f64; NUM_JOINTS],
    /// Symmetric joint velocity bounds.
    pub velocity_max: [f64; NUM_JOINTS],
    /// Symmetric joint acceleration bounds.
    pub acceleration_max: [f64; NUM_JOINTS],
    /// Symmetric joint jerk bounds.
    pub jerk_max: [f64; NUM_JOINTS],
    /// End-effector velocity box (ẋ, ẏ m/s, θ̇ rad/s).
    pub ee_velocity_max: [f64; 3],
    /// Controller sample time Ts (s).
    pub sample_time: f64,
    /// Number of valid entries in `spheres`, 1..=16.
    pub sphere_count: u32,
    /// Explicit padding, ignored.
    pub reserved: u32,
    /// Collision spheres; entries past `sphere_count` are ignored.
    pub spheres: [MpcSphere; MPC_MAX_SPHERES],
}

/// The tuning parameters ξ and α, C layout (mirror of [`MpcParams`]).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MpcCParams {
    /// N_p, 1..=40.
    pub prediction_horizon: u32,
    /// N_c, 1..=N_p.
    pub control_horizon: u32,
    /// Q diagonal (ẋ, ẏ, θ̇), positive.
    pub tracking_weights: [f64; 3],
    /// c_1, positive.
    pub barrier_scale: f64,
    /// c_2, positive.
    pub barrier_steepness: f64,
    /// α in [0, 1].
    pub blending: f64,
}

/// The measurement and user input of one step, C layout (mirror of
/// [`MpcInput`]).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MpcCInput {
    /// Measured joint positions.
    pub q: [f64; 3],
    /// User reference velocity of the end-effector (ẋ, ẏ, θ̇).
    pub reference_velocity: [f64; 3],
    /// The command applied in the last step.
    pub previous_command: [f64; 3],
    /// The command applied the step before.
    pub command_before_previous: [f64; 3],
}

/// What the last solve did, C layout (mirror of [`SolveReport`] plus the
/// call's status code).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MpcReport {
    /// The status code the last [`mpc_solve`] returned.
    pub result: i32,
    /// An `MPC_SOLVE_*` code.
    pub solve_status: i32,
    /// An `MPC_QP_*` code, not `MPC_QP_NONE` only with `MPC_SOLVE_QP_FAILURE`.
    pub qp_failure: i32,
    /// The joint (`MPC_ERROR_STATE_OUTSIDE_LIMITS`) or sphere
    /// (`MPC_ERROR_STARTS_IN_COLLISION`, `MPC_ERROR_ESDF_DOES_NOT_COVER_ROBOT`)
    /// the error names, 0-based; 0 otherwise.
    pub error_index: u32,
    /// QP subproblems solved.
    pub sqp_iterations: u32,
    /// Total QP iterations.
    pub qp_iterations: u32,
    /// NLP cost at the returned iterate (NaN when not solved).
    pub cost: f64,
    /// KKT residual (NaN when not solved).
    pub kkt_residual: f64,
    /// Largest constraint violation in natural units (NaN when not solved).
    pub max_constraint_violation: f64,
    /// 1 if the command had to be clamped into the velocity box (a bug).
    pub command_clamped: u32,
    /// Explicit padding, always 0.
    pub reserved: u32,
}

/// The workspace behind the opaque pointer. `repr(C)` keeps `magic` at
/// offset 0, where [`workspace_ref`] reads it before trusting the rest.
#[repr(C)]
pub(super) struct CWorkspace {
    pub(super) magic: u64,
    pub(super) last_report: Option<MpcReport>,
    pub(super) params: MpcParams,
    pub(super) settings: SolverSettings,
    /// The clock of the time budget, when one is set.
    pub(super) clock: Option<CallerClock>,
    pub(super) robot: RobotModel,
    pub(super) esdf: EsdfView<'static>,
    pub(super) solver: Solver,
}

impl MpcCParams {
    pub(super) fn from_params(p: &MpcParams) -> Self {
        MpcCParams {
            // Validated parameters are at most the capacity, far below u32::MAX.
            prediction_horizon: u32::try_from(p.prediction_horizon).unwrap_or(u32::MAX),
            control_horizon: u32::try_from(p.control_horizon).unwrap_or(u32::MAX),
            tracking_weights: p.tracking_weights,
            barrier_scale: p.barrier_scale,
            barrier_steepness: p.barrier_steepness,
            blending: p.blending,
        }
    }

    /// The Rust parameters, with the barrier offset (set through
    /// [`MpcCSolverTuning`]) that this struct does not carry.
    pub(super) fn to_params(self, barrier_offset: f64) -> MpcParams {
        MpcParams {
            prediction_horizon: self.prediction_horizon as usize,
            control_horizon: self.control_horizon as usize,
            tracking_weights: self.tracking_weights,
            barrier_scale: self.barrier_scale,
            barrier_steepness: self.barrier_steepness,
            blending: self.blending,
            barrier_offset,
        }
    }
}

/// The tunable numbers beyond ξ and α, C layout: the barrier offset and
/// the solver settings that trade compute time against solution quality.
/// A separate struct, so that [`MpcCParams`] (and C code compiled against
/// it) stays as it was; [`mpc_default_solver_tuning`](super::mpc_default_solver_tuning)
/// gives the defaults.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MpcCSolverTuning {
    /// SQP iteration cap, at least 1 (default 30).
    pub max_sqp_iterations: u32,
    /// Iteration cap of each QP, at least 1 (default 500).
    pub max_qp_iterations: u32,
    /// c_3 − r_cs in metres, within ±1 (default 0: the paper's c_3 = r_cs).
    pub barrier_offset: f64,
    /// L1 penalty ρ of the soft rows, positive (default 1e4).
    pub soft_penalty: f64,
    /// Levenberg-Marquardt floor, not negative (default 1e-8).
    pub regularization: f64,
    /// Optimality tolerance of each QP, positive (default 1e-10).
    pub qp_tolerance: f64,
    /// KKT tolerance of the SQP, positive (default 1e-5).
    pub kkt_tolerance: f64,
}

impl MpcCSolverTuning {
    pub(super) fn from_parts(params: &MpcParams, settings: &SolverSettings) -> Self {
        MpcCSolverTuning {
            max_sqp_iterations: settings.max_sqp_iterations,
            max_qp_iterations: settings.max_qp_iterations,
            barrier_offset: params.barrier_offset,
            soft_penalty: settings.soft_penalty,
            regularization: settings.regularization,
            qp_tolerance: settings.qp_tolerance,
            kkt_tolerance: settings.tolerance,
        }
    }

    /// `settings` with this struct's fields written in.
    pub(super) fn apply_to(&self, settings: &SolverSettings) -> SolverSettings {
        SolverSettings {
            max_sqp_iterations: self.max_sqp_iterations,
            max_qp_iterations: self.max_qp_iterations,
            soft_penalty: self.soft_penalty,
            regularization: self.regularization,
            qp_tolerance: self.qp_tolerance,
            tolerance: self.kkt_tolerance,
            ..*settings
        }
    }
}

impl MpcRobot {
    /// The Rust model, or `None` if the sphere count, a link code or any
    /// number is invalid.
    pub(super) fn to_model(self) -> Option<RobotModel> {
        let count = self.sphere_count as usize;
        let mut spheres = heapless::Vec::new();
        for s in self.spheres.get(..count)? {
            let link = match s.link {
                MPC_LINK_CARRIAGE => Link::Carriage,
                MPC_LINK_ARM => Link::Arm,
                MPC_LINK_C_ARM => Link::CArm,
                _ => return None,
            };
            let sphere = CollisionSphere {
                link,
                offset: s.offset,
                radius: s.radius,
            };
            spheres.push(sphere).ok()?;
        }
        let model = RobotModel {
            rail_origin: self.rail_origin,
            rail_angle: self.rail_angle,
            arm_length: self.arm_length,
            c_arm_reach: self.c_arm_reach,
            spheres,
            limits: JointLimits {
                position_min: self.position_min,
                position_max: self.position_max,
                velocity_max: self.velocity_max,
                acceleration_max: self.acceleration_max,
                jerk_max: self.jerk_max,
            },
            ee_velocity_max: self.ee_velocity_max,
            sample_time: self.sample_time,
        };
        model.validate().ok()?;
        Some(model)
    }
}

impl MpcCInput {
    pub(super) fn to_input(self) -> MpcInput {
        MpcInput {
            q: self.q,
            reference_velocity: self.reference_velocity,
            previous_command: self.previous_command,
            command_before_previous: self.command_before_previous,
        }
    }
}

impl MpcReport {
    pub(super) fn solved(report: &SolveReport) -> Self {
        let (solve_status, qp_failure) = match report.status {
            SolveStatus::Converged => (MPC_SOLVE_CONVERGED, MPC_QP_NONE),
            SolveStatus::IterationLimit => (MPC_SOLVE_ITERATION_LIMIT, MPC_QP_NONE),
            SolveStatus::TimeBudget => (MPC_SOLVE_TIME_BUDGET, MPC_QP_NONE),
            SolveStatus::BudgetFallback => (MPC_SOLVE_BUDGET_FALLBACK, MPC_QP_NONE),
            SolveStatus::LineSearchFailure => (MPC_SOLVE_LINE_SEARCH_FAILURE, MPC_QP_NONE),
            SolveStatus::QpFailure(qp) => (
                MPC_SOLVE_QP_FAILURE,
                match qp {
                    QpStatus::Optimal => MPC_QP_NONE,
                    QpStatus::IterationLimit => MPC_QP_ITERATION_LIMIT,
                    QpStatus::Infeasible => MPC_QP_INFEASIBLE,
                    QpStatus::NotConvex => MPC_QP_NOT_CONVEX,
                },
            ),
        };
        MpcReport {
            result: MPC_OK,
            solve_status,
            qp_failure,
            error_index: 0,
            sqp_iterations: report.sqp_iterations,
            qp_iterations: report.qp_iterations,
            cost: report.cost,
            kkt_residual: report.kkt_residual,
            max_constraint_violation: report.max_constraint_violation,
            command_clamped: u32::from(report.command_clamped),
            reserved: 0,
        }
    }

    pub(super) fn failed(result: i32, error_index: usize) -> Self {
        MpcReport {
            result,
            solve_status: MPC_SOLVE_NOT_SOLVED,
            qp_failure: MPC_QP_NONE,
            error_index: u32::try_from(error_index).unwrap_or(u32::MAX),
            sqp_iterations: 0,
            qp_iterations: 0,
            cost: f64::NAN,
            kkt_residual: f64::NAN,
            max_constraint_violation: f64::NAN,
            command_clamped: 0,
            reserved: 0,
        }
    }
}

/// The status code of a solve error and the index it names.
pub(super) fn error_code(error: &SolveError) -> (i32, usize) {
    match *error {
        SolveError::NonFiniteInput { .. } => (MPC_ERROR_NON_FINITE_INPUT, 0),
        SolveError::StateOutsideLimits { joint } => (MPC_ERROR_STATE_OUTSIDE_LIMITS, joint),
        SolveError::StartsInCollision { sphere } => (MPC_ERROR_STARTS_IN_COLLISION, sphere),
        SolveError::EsdfDoesNotCoverRobot { sphere } => {
            (MPC_ERROR_ESDF_DOES_NOT_COVER_ROBOT, sphere)
        }
        SolveError::InvalidParams(_) => (MPC_ERROR_INVALID_PARAMS, 0),
        SolveError::InvalidRobot(_) => (MPC_ERROR_INVALID_ROBOT, 0),
        SolveError::NumericalOverflow => (MPC_ERROR_NUMERICAL_OVERFLOW, 0),
        SolveError::InvalidSettings { .. }
        | SolveError::IterateLength { .. }
        | SolveError::QpSetup(_)
        // The C interface never passes layers.
        | SolveError::EsdfLayers(_) => (MPC_ERROR_INTERNAL, 0),
    }
}
