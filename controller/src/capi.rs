//! C ABI of the controller (feature `capi`), declared in
//! `controller/include/mpc_controller.h`.
//!
//! # Memory
//! The caller owns all memory. The workspace is an opaque block of
//! [`MPC_WORKSPACE_SIZE`] bytes (a fixed reservation) aligned to [`MPC_WORKSPACE_ALIGN`] (a
//! `static` buffer, say) that [`mpc_init`] initializes in place; nothing is
//! allocated on either side. The horizon capacity is fixed at
//! [`MPC_HORIZON_CAPACITY`] = 40 so that the size is a constant. The ESDF
//! table is borrowed, not copied: its bytes must stay valid and unchanged
//! for as long as the workspace is used.
//!
//! # Errors
//! Every function returns a status code (`MPC_OK` = 0, see the `MPC_*`
//! constants). Every pointer is checked for null and every length and enum
//! code is validated. Unwinding across the boundary is impossible rather
//! than caught: the controller never panics on any input (and `catch_unwind`
//! is not available without `std`). When [`mpc_solve`] fails, it still
//! writes a command: the controller's documented safe command (the previous
//! command decelerated within the limits, see [`crate::mpc::safe_command`]),
//! or zero velocity when not even the workspace or the input is usable.
//!
//! # Building the static library
//! The feature does not add a `staticlib` crate type to `Cargo.toml`: cargo
//! builds every listed crate type on every build, and a `no_std` staticlib
//! needs a panic handler, which the plain `rlib` must not define (a Rust
//! firmware brings its own). Build it on demand instead:
//!
//! ```text
//! cargo rustc -p controller --lib --release --features capi --crate-type staticlib
//! ```
//!
//! On a hosted target the library links `std`, which supplies the panic
//! handler and the unwinding runtime; on a bare-metal target (`target_os =
//! "none"`) this module supplies a panic handler that halts, which never
//! runs since the controller does not panic. Link the archive on Linux with
//! `-lpthread -ldl -lm` (the `std` runtime's dependencies). Built in this
//! workspace for x86-64 Linux, the archive uses AVX2 and FMA (the
//! workspace's `.cargo/config.toml`); for a CPU without them, build it with
//! `RUSTFLAGS=` (baseline x86-64) or `RUSTFLAGS="-C target-cpu=<cpu>"`.

#[cfg(not(target_os = "none"))]
extern crate std;

use core::mem::{MaybeUninit, align_of, size_of};
use core::ptr::addr_of_mut;

use crate::esdf::EsdfView;
use crate::mpc::{
    Clock, MpcInput, MpcParams, MpcProblem, MpcWorkspace, NoObserver, SolveError, SolveReport,
    SolveStatus, SolverSettings, safe_command, solve, solve_with,
};
use crate::qp::{BuiltinQp, QpStatus};
use crate::robot::{CollisionSphere, JointLimits, Link, MAX_SPHERES, NUM_JOINTS, RobotModel};

/// Horizon capacity `N` of the C ABI's workspace: `N_p ≤ 40`.
pub const MPC_HORIZON_CAPACITY: usize = 40;

/// Most collision spheres an [`MpcRobot`] holds.
pub const MPC_MAX_SPHERES: usize = MAX_SPHERES;

/// Size in bytes of the opaque workspace the caller provides: 1.25 MiB
/// reserved, of which the current solver uses 1179912 bytes (1.13 MiB,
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
/// A QP subproblem failed ([`MpcReport::qp_failure`] tells how).
pub const MPC_SOLVE_QP_FAILURE: i32 = 3;
/// The line search found no decrease of the merit function, or only poor
/// steps with the damping at its cap; the command is the best iterate's.
pub const MPC_SOLVE_LINE_SEARCH_FAILURE: i32 = 4;
/// No solve happened: the last [`mpc_solve`] returned an error.
pub const MPC_SOLVE_NOT_SOLVED: i32 = 5;
/// The time budget ran out in the first QP: the command is zero at rest,
/// else the last plan advanced by one sample (never twice in a row).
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
type Solver = MpcWorkspace<MPC_HORIZON_CAPACITY>;

/// A monotonic clock for [`mpc_set_time_budget`]: nanoseconds since any
/// fixed origin, from the `user` pointer given with it.
pub type MpcClockFn = Option<unsafe extern "C" fn(user: *mut core::ffi::c_void) -> u64>;

/// The caller's clock and its `user` pointer, as the solver's [`Clock`].
#[derive(Clone, Copy)]
struct CallerClock {
    read: unsafe extern "C" fn(user: *mut core::ffi::c_void) -> u64,
    user: *mut core::ffi::c_void,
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
const WORKSPACE_MAGIC: u64 = u64::from_le_bytes(*b"MPCWSv01");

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
struct CWorkspace {
    magic: u64,
    last_report: Option<MpcReport>,
    params: MpcParams,
    settings: SolverSettings,
    /// The clock of the time budget, when one is set.
    clock: Option<CallerClock>,
    robot: RobotModel,
    esdf: EsdfView<'static>,
    solver: Solver,
}

impl MpcCParams {
    fn from_params(p: &MpcParams) -> Self {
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

    fn to_params(self) -> MpcParams {
        MpcParams {
            prediction_horizon: self.prediction_horizon as usize,
            control_horizon: self.control_horizon as usize,
            tracking_weights: self.tracking_weights,
            barrier_scale: self.barrier_scale,
            barrier_steepness: self.barrier_steepness,
            blending: self.blending,
        }
    }
}

impl MpcRobot {
    /// The Rust model, or `None` if the sphere count, a link code or any
    /// number is invalid.
    fn to_model(self) -> Option<RobotModel> {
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
    fn to_input(self) -> MpcInput {
        MpcInput {
            q: self.q,
            reference_velocity: self.reference_velocity,
            previous_command: self.previous_command,
            command_before_previous: self.command_before_previous,
        }
    }
}

impl MpcReport {
    fn solved(report: &SolveReport) -> Self {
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

    fn failed(result: i32, error_index: usize) -> Self {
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
fn error_code(error: &SolveError) -> (i32, usize) {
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

/// The initialized workspace behind `ws`, or the status code why not.
///
/// # Safety
/// `ws` is null or points to at least [`MPC_WORKSPACE_SIZE`] readable and
/// writable bytes that no one else accesses during the call.
unsafe fn workspace_ref<'w>(ws: *mut core::ffi::c_void) -> Result<&'w mut CWorkspace, i32> {
    if ws.is_null() {
        return Err(MPC_ERROR_NULL_POINTER);
    }
    if !(ws as usize).is_multiple_of(MPC_WORKSPACE_ALIGN) {
        return Err(MPC_ERROR_WORKSPACE_MISALIGNED);
    }
    let ws = ws.cast::<CWorkspace>();
    // SAFETY: aligned, non-null and (by the contract) large enough; a u64
    // has no invalid bit patterns, and `magic` sits at offset 0 (repr(C)).
    let magic = unsafe { addr_of_mut!((*ws).magic).read() };
    if magic != WORKSPACE_MAGIC {
        return Err(MPC_ERROR_NOT_INITIALIZED);
    }
    // SAFETY: the magic is only ever written after every field was
    // initialized by `mpc_init`, and the caller grants exclusive access.
    Ok(unsafe { &mut *ws })
}

/// Initializes the workspace in place for a robot and an ESDF table, with
/// the paper's baseline parameters ([`mpc_set_params`] changes them) and
/// default solver settings. Any previous content is discarded.
///
/// Returns `MPC_OK`, `MPC_ERROR_NULL_POINTER`, `MPC_ERROR_WORKSPACE_TOO_SMALL`,
/// `MPC_ERROR_WORKSPACE_MISALIGNED`, `MPC_ERROR_INVALID_ROBOT` or
/// `MPC_ERROR_INVALID_ESDF`. On error a large enough, aligned workspace is
/// marked uninitialized, so later calls refuse it.
///
/// # Safety
/// - `workspace` is null or points to `workspace_size` writable bytes, and
///   `workspace_size` is honest;
/// - `robot` is null or points to a readable [`MpcRobot`];
/// - `esdf` is null or points to `esdf_len` readable bytes that stay valid
///   and unmodified until the workspace is initialized again or no longer
///   used (the workspace borrows them);
/// - no other thread uses the workspace during any call.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpc_init(
    workspace: *mut core::ffi::c_void,
    workspace_size: usize,
    robot: *const MpcRobot,
    esdf: *const u8,
    esdf_len: usize,
) -> i32 {
    if workspace.is_null() {
        return MPC_ERROR_NULL_POINTER;
    }
    if workspace_size < MPC_WORKSPACE_SIZE {
        return MPC_ERROR_WORKSPACE_TOO_SMALL;
    }
    if !(workspace as usize).is_multiple_of(MPC_WORKSPACE_ALIGN) {
        return MPC_ERROR_WORKSPACE_MISALIGNED;
    }
    let ws = workspace.cast::<CWorkspace>();
    // SAFETY: non-null, aligned and large enough (checked above).
    unsafe { addr_of_mut!((*ws).magic).write(0) };
    if robot.is_null() || esdf.is_null() {
        return MPC_ERROR_NULL_POINTER;
    }
    if esdf_len > isize::MAX as usize {
        return MPC_ERROR_INVALID_ESDF;
    }
    // SAFETY: non-null, u8 has alignment 1, the caller guarantees the bytes
    // live as long as the workspace uses them (hence 'static here).
    let table: &'static [u8] = unsafe { core::slice::from_raw_parts(esdf, esdf_len) };
    let Ok(view) = EsdfView::from_bytes(table) else {
        return MPC_ERROR_INVALID_ESDF;
    };
    // SAFETY: non-null, and the caller guarantees a readable MpcRobot; every
    // field is a plain number, so any bit pattern is a valid value.
    let robot = unsafe { robot.read_unaligned() };
    let Some(model) = robot.to_model() else {
        return MPC_ERROR_INVALID_ROBOT;
    };
    // SAFETY: each write targets a field of the aligned, large enough block;
    // `write` does not read or drop the old (possibly uninitialized) value.
    unsafe {
        // In place: a workspace-sized temporary would overflow small stacks.
        let solver = addr_of_mut!((*ws).solver).cast::<MaybeUninit<Solver>>();
        Solver::init_in_place(&mut *solver);
        addr_of_mut!((*ws).esdf).write(view);
        addr_of_mut!((*ws).robot).write(model);
        addr_of_mut!((*ws).settings).write(SolverSettings::default());
        addr_of_mut!((*ws).clock).write(None);
        addr_of_mut!((*ws).params).write(MpcParams::baseline());
        addr_of_mut!((*ws).last_report).write(None);
        addr_of_mut!((*ws).magic).write(WORKSPACE_MAGIC);
    }
    MPC_OK
}

/// Sets the tuning parameters ξ and α after validating them against the
/// capacity of 40 (nothing is clamped) and forgets the warm start.
///
/// Returns `MPC_OK`, `MPC_ERROR_NULL_POINTER`, `MPC_ERROR_NOT_INITIALIZED`,
/// `MPC_ERROR_WORKSPACE_MISALIGNED` or `MPC_ERROR_INVALID_PARAMS` (the old
/// parameters stay).
///
/// # Safety
/// `workspace` is null or a workspace block as for [`mpc_init`]; `params`
/// is null or points to a readable [`MpcCParams`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpc_set_params(
    workspace: *mut core::ffi::c_void,
    params: *const MpcCParams,
) -> i32 {
    // SAFETY: forwarded contract.
    let ws = match unsafe { workspace_ref(workspace) } {
        Ok(ws) => ws,
        Err(code) => return code,
    };
    if params.is_null() {
        return MPC_ERROR_NULL_POINTER;
    }
    // SAFETY: non-null and readable by the contract; plain numbers.
    let params = unsafe { params.read_unaligned() }.to_params();
    if params.validate::<MPC_HORIZON_CAPACITY>().is_err() {
        return MPC_ERROR_INVALID_PARAMS;
    }
    ws.params = params;
    ws.solver.forget_warm_start();
    MPC_OK
}

/// Writes the parameters in use to `out_params`.
///
/// # Safety
/// `workspace` as for [`mpc_set_params`]; `out_params` is null or points to
/// a writable [`MpcCParams`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpc_get_params(
    workspace: *mut core::ffi::c_void,
    out_params: *mut MpcCParams,
) -> i32 {
    // SAFETY: forwarded contract.
    let ws = match unsafe { workspace_ref(workspace) } {
        Ok(ws) => ws,
        Err(code) => return code,
    };
    if out_params.is_null() {
        return MPC_ERROR_NULL_POINTER;
    }
    // SAFETY: non-null and writable by the contract.
    unsafe { out_params.write_unaligned(MpcCParams::from_params(&ws.params)) };
    MPC_OK
}

/// Writes the paper's baseline ξ = [25, 13, 1, 1, 1, 5, 20], α = 0.5, or
/// with `paper_tuned` ≠ 0 its tuned ξ = [21, 5, 3.047, 0.62117, 5.9981,
/// 7.3219, 20.138], to `out_params`. Needs no workspace.
///
/// # Safety
/// `out_params` is null or points to a writable [`MpcCParams`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpc_paper_params(paper_tuned: i32, out_params: *mut MpcCParams) -> i32 {
    if out_params.is_null() {
        return MPC_ERROR_NULL_POINTER;
    }
    let params = if paper_tuned != 0 {
        MpcParams::paper_tuned()
    } else {
        MpcParams::baseline()
    };
    // SAFETY: non-null and writable by the contract.
    unsafe { out_params.write_unaligned(MpcCParams::from_params(&params)) };
    MPC_OK
}

/// Computes the next joint-velocity command and writes it to
/// `out_command` (3 doubles).
///
/// Returns `MPC_OK` when the solver produced the command (read the report
/// for convergence; every solver status gives a usable command inside the
/// velocity box), or an error code after writing the safe command: the
/// previous command decelerated by one acceleration step when the
/// workspace and input are usable, zero velocity otherwise. Only a null
/// `out_command` leaves nothing written (`MPC_ERROR_NULL_POINTER`).
///
/// # Safety
/// `workspace` as for [`mpc_set_params`]; `input` is null or points to a
/// readable [`MpcCInput`]; `out_command` is null or points to 3 writable
/// doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpc_solve(
    workspace: *mut core::ffi::c_void,
    input: *const MpcCInput,
    out_command: *mut f64,
) -> i32 {
    if out_command.is_null() {
        return MPC_ERROR_NULL_POINTER;
    }
    let write = |command: [f64; 3]| {
        for (i, value) in command.into_iter().enumerate() {
            // SAFETY: non-null and 3 doubles writable by the contract.
            unsafe { out_command.add(i).write_unaligned(value) };
        }
    };
    // SAFETY: forwarded contract.
    let ws = match unsafe { workspace_ref(workspace) } {
        Ok(ws) => ws,
        Err(code) => {
            write([0.0; 3]);
            return code;
        }
    };
    if input.is_null() {
        write([0.0; 3]);
        ws.last_report = Some(MpcReport::failed(MPC_ERROR_NULL_POINTER, 0));
        return MPC_ERROR_NULL_POINTER;
    }
    // SAFETY: non-null and readable by the contract; plain numbers.
    let input = unsafe { input.read_unaligned() }.to_input();
    // No layers: they need memory beyond the fixed-size workspace.
    let problem = MpcProblem {
        robot: &ws.robot,
        esdf: ws.esdf,
        layers: None,
        params: ws.params,
    };
    let solved = match ws.clock {
        Some(mut clock) => solve_with(
            &problem,
            &input,
            &ws.settings,
            &mut ws.solver,
            &mut BuiltinQp,
            &mut clock,
            &mut NoObserver,
        ),
        None => solve(&problem, &input, &ws.settings, &mut ws.solver),
    };
    match solved {
        Ok((command, report)) => {
            write(command);
            ws.last_report = Some(MpcReport::solved(&report));
            MPC_OK
        }
        Err(error) => {
            write(safe_command(&ws.robot, &input.previous_command));
            let (code, index) = error_code(&error);
            ws.last_report = Some(MpcReport::failed(code, index));
            code
        }
    }
}

/// Gives every later [`mpc_solve`] a wall-time budget of `budget_ns`
/// nanoseconds, measured with `clock(user)` (see the Rust
/// `SolverSettings::time_budget_ns`: the solve stops before an iteration
/// that would overrun, and where no step fits, answers with
/// `MPC_SOLVE_BUDGET_FALLBACK`: zero at rest, else the last plan advanced
/// one sample). A zero `budget_ns` or a null `clock` removes the budget.
///
/// Returns `MPC_OK`, `MPC_ERROR_NULL_POINTER`, `MPC_ERROR_NOT_INITIALIZED`
/// or `MPC_ERROR_WORKSPACE_MISALIGNED`.
///
/// # Safety
/// `workspace` as for [`mpc_set_params`]; while the budget is set,
/// `clock` may be called with `user` from the thread that calls
/// [`mpc_solve`], is monotonic and does not unwind.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpc_set_time_budget(
    workspace: *mut core::ffi::c_void,
    budget_ns: u64,
    clock: MpcClockFn,
    user: *mut core::ffi::c_void,
) -> i32 {
    // SAFETY: forwarded contract.
    let ws = match unsafe { workspace_ref(workspace) } {
        Ok(ws) => ws,
        Err(code) => return code,
    };
    match clock {
        Some(read) if budget_ns > 0 => {
            ws.settings.time_budget_ns = Some(budget_ns);
            ws.clock = Some(CallerClock { read, user });
        }
        _ => {
            ws.settings.time_budget_ns = None;
            ws.clock = None;
        }
    }
    MPC_OK
}

/// Writes the report of the last [`mpc_solve`] to `out_report`.
///
/// Returns `MPC_OK`, `MPC_ERROR_NULL_POINTER`, `MPC_ERROR_NOT_INITIALIZED`,
/// `MPC_ERROR_WORKSPACE_MISALIGNED` or `MPC_ERROR_NO_REPORT` (no solve yet).
///
/// # Safety
/// `workspace` as for [`mpc_set_params`]; `out_report` is null or points to
/// a writable [`MpcReport`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpc_last_report(
    workspace: *mut core::ffi::c_void,
    out_report: *mut MpcReport,
) -> i32 {
    // SAFETY: forwarded contract.
    let ws = match unsafe { workspace_ref(workspace) } {
        Ok(ws) => ws,
        Err(code) => return code,
    };
    if out_report.is_null() {
        return MPC_ERROR_NULL_POINTER;
    }
    let Some(report) = ws.last_report else {
        return MPC_ERROR_NO_REPORT;
    };
    // SAFETY: non-null and writable by the contract.
    unsafe { out_report.write_unaligned(report) };
    MPC_OK
}

/// Forgets the warm start, e.g. after the robot was moved by hand.
///
/// # Safety
/// `workspace` as for [`mpc_set_params`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn mpc_reset_warm_start(workspace: *mut core::ffi::c_void) -> i32 {
    // SAFETY: forwarded contract.
    match unsafe { workspace_ref(workspace) } {
        Ok(ws) => {
            ws.solver.forget_warm_start();
            MPC_OK
        }
        Err(code) => code,
    }
}

/// [`MPC_WORKSPACE_SIZE`] at run time, to check a header against the
/// linked library.
#[unsafe(no_mangle)]
pub extern "C" fn mpc_workspace_size() -> usize {
    MPC_WORKSPACE_SIZE
}

/// [`MPC_WORKSPACE_ALIGN`] at run time.
#[unsafe(no_mangle)]
pub extern "C" fn mpc_workspace_align() -> usize {
    MPC_WORKSPACE_ALIGN
}

/// Halts: the C program linking a bare-metal build has no panic handler,
/// and the controller never panics, so this is never reached.
#[cfg(all(target_os = "none", not(test)))]
#[panic_handler]
fn halt_on_panic(_info: &core::panic::PanicInfo) -> ! {
    loop {
        core::hint::spin_loop();
    }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use core::mem::offset_of;
    use std::boxed::Box;
    use std::string::String;
    use std::vec::Vec;

    use super::*;

    /// The header next to this crate, read at compile time so that a stale
    /// header fails this test.
    const HEADER: &str = include_str!("../include/mpc_controller.h");

    #[test]
    fn the_documented_workspace_use_is_its_size() {
        let used = std::format!("{} bytes", size_of::<CWorkspace>());
        let docs = include_str!("capi.rs");
        assert!(
            docs.contains(&std::format!("uses {used}")),
            "update MPC_WORKSPACE_SIZE's docs: {used}"
        );
        assert!(
            HEADER.contains(&std::format!("({used} are used")),
            "update the header: {used}"
        );
    }

    /// The integer a `#define NAME value` or an enum entry `NAME = value`
    /// gives `name` in the header.
    fn header_value(name: &str) -> i64 {
        for line in HEADER.lines() {
            let line = line.trim();
            let rest = if let Some(rest) = line.strip_prefix("#define ") {
                rest.strip_prefix(name).filter(|r| r.starts_with(' '))
            } else {
                line.strip_prefix(name)
                    .map(str::trim_start)
                    .and_then(|r| r.strip_prefix('='))
            };
            if let Some(rest) = rest {
                let digits: String = rest
                    .trim()
                    .chars()
                    .take_while(|c| c.is_ascii_digit() || *c == '-')
                    .collect();
                return digits
                    .parse()
                    .unwrap_or_else(|_| panic!("{name} in the header is not a number: {rest}"));
            }
        }
        panic!("{name} is not defined in the header");
    }

    #[test]
    fn header_sizes_and_codes_match_the_library() {
        assert_eq!(
            header_value("MPC_WORKSPACE_SIZE"),
            MPC_WORKSPACE_SIZE as i64
        );
        assert_eq!(
            header_value("MPC_WORKSPACE_ALIGN"),
            MPC_WORKSPACE_ALIGN as i64
        );
        assert_eq!(
            header_value("MPC_HORIZON_CAPACITY"),
            MPC_HORIZON_CAPACITY as i64
        );
        assert_eq!(header_value("MPC_MAX_SPHERES"), MPC_MAX_SPHERES as i64);
        for (name, value) in [
            ("MPC_OK", MPC_OK),
            ("MPC_ERROR_NULL_POINTER", MPC_ERROR_NULL_POINTER),
            (
                "MPC_ERROR_WORKSPACE_TOO_SMALL",
                MPC_ERROR_WORKSPACE_TOO_SMALL,
            ),
            (
                "MPC_ERROR_WORKSPACE_MISALIGNED",
                MPC_ERROR_WORKSPACE_MISALIGNED,
            ),
            ("MPC_ERROR_NOT_INITIALIZED", MPC_ERROR_NOT_INITIALIZED),
            ("MPC_ERROR_INVALID_ROBOT", MPC_ERROR_INVALID_ROBOT),
            ("MPC_ERROR_INVALID_ESDF", MPC_ERROR_INVALID_ESDF),
            ("MPC_ERROR_INVALID_PARAMS", MPC_ERROR_INVALID_PARAMS),
            ("MPC_ERROR_NON_FINITE_INPUT", MPC_ERROR_NON_FINITE_INPUT),
            (
                "MPC_ERROR_STATE_OUTSIDE_LIMITS",
                MPC_ERROR_STATE_OUTSIDE_LIMITS,
            ),
            (
                "MPC_ERROR_STARTS_IN_COLLISION",
                MPC_ERROR_STARTS_IN_COLLISION,
            ),
            (
                "MPC_ERROR_ESDF_DOES_NOT_COVER_ROBOT",
                MPC_ERROR_ESDF_DOES_NOT_COVER_ROBOT,
            ),
            ("MPC_ERROR_NUMERICAL_OVERFLOW", MPC_ERROR_NUMERICAL_OVERFLOW),
            ("MPC_ERROR_NO_REPORT", MPC_ERROR_NO_REPORT),
            ("MPC_ERROR_INTERNAL", MPC_ERROR_INTERNAL),
            ("MPC_SOLVE_CONVERGED", MPC_SOLVE_CONVERGED),
            ("MPC_SOLVE_ITERATION_LIMIT", MPC_SOLVE_ITERATION_LIMIT),
            ("MPC_SOLVE_TIME_BUDGET", MPC_SOLVE_TIME_BUDGET),
            ("MPC_SOLVE_QP_FAILURE", MPC_SOLVE_QP_FAILURE),
            (
                "MPC_SOLVE_LINE_SEARCH_FAILURE",
                MPC_SOLVE_LINE_SEARCH_FAILURE,
            ),
            ("MPC_SOLVE_NOT_SOLVED", MPC_SOLVE_NOT_SOLVED),
            ("MPC_SOLVE_BUDGET_FALLBACK", MPC_SOLVE_BUDGET_FALLBACK),
            ("MPC_QP_NONE", MPC_QP_NONE),
            ("MPC_QP_ITERATION_LIMIT", MPC_QP_ITERATION_LIMIT),
            ("MPC_QP_INFEASIBLE", MPC_QP_INFEASIBLE),
            ("MPC_QP_NOT_CONVEX", MPC_QP_NOT_CONVEX),
        ] {
            assert_eq!(header_value(name), i64::from(value), "{name}");
        }
        for (name, value) in [
            ("MPC_LINK_CARRIAGE", MPC_LINK_CARRIAGE),
            ("MPC_LINK_ARM", MPC_LINK_ARM),
            ("MPC_LINK_C_ARM", MPC_LINK_C_ARM),
        ] {
            assert_eq!(header_value(name), i64::from(value), "{name}");
        }
    }

    /// The layout the header's `_Static_assert`s state, field by field.
    #[test]
    fn repr_c_layouts_match_the_header() {
        assert_eq!(size_of::<MpcSphere>(), 40);
        assert_eq!(offset_of!(MpcSphere, link), 0);
        assert_eq!(offset_of!(MpcSphere, offset), 8);
        assert_eq!(offset_of!(MpcSphere, radius), 32);

        assert_eq!(size_of::<MpcRobot>(), 840);
        assert_eq!(offset_of!(MpcRobot, rail_origin), 0);
        assert_eq!(offset_of!(MpcRobot, rail_angle), 16);
        assert_eq!(offset_of!(MpcRobot, arm_length), 24);
        assert_eq!(offset_of!(MpcRobot, c_arm_reach), 32);
        assert_eq!(offset_of!(MpcRobot, position_min), 40);
        assert_eq!(offset_of!(MpcRobot, position_max), 64);
        assert_eq!(offset_of!(MpcRobot, velocity_max), 88);
        assert_eq!(offset_of!(MpcRobot, acceleration_max), 112);
        assert_eq!(offset_of!(MpcRobot, jerk_max), 136);
        assert_eq!(offset_of!(MpcRobot, ee_velocity_max), 160);
        assert_eq!(offset_of!(MpcRobot, sample_time), 184);
        assert_eq!(offset_of!(MpcRobot, sphere_count), 192);
        assert_eq!(offset_of!(MpcRobot, spheres), 200);

        assert_eq!(size_of::<MpcCParams>(), 56);
        assert_eq!(offset_of!(MpcCParams, prediction_horizon), 0);
        assert_eq!(offset_of!(MpcCParams, control_horizon), 4);
        assert_eq!(offset_of!(MpcCParams, tracking_weights), 8);
        assert_eq!(offset_of!(MpcCParams, barrier_scale), 32);
        assert_eq!(offset_of!(MpcCParams, barrier_steepness), 40);
        assert_eq!(offset_of!(MpcCParams, blending), 48);

        assert_eq!(size_of::<MpcCInput>(), 96);
        assert_eq!(offset_of!(MpcCInput, q), 0);
        assert_eq!(offset_of!(MpcCInput, reference_velocity), 24);
        assert_eq!(offset_of!(MpcCInput, previous_command), 48);
        assert_eq!(offset_of!(MpcCInput, command_before_previous), 72);

        assert_eq!(size_of::<MpcReport>(), 56);
        assert_eq!(offset_of!(MpcReport, result), 0);
        assert_eq!(offset_of!(MpcReport, solve_status), 4);
        assert_eq!(offset_of!(MpcReport, qp_failure), 8);
        assert_eq!(offset_of!(MpcReport, error_index), 12);
        assert_eq!(offset_of!(MpcReport, sqp_iterations), 16);
        assert_eq!(offset_of!(MpcReport, qp_iterations), 20);
        assert_eq!(offset_of!(MpcReport, cost), 24);
        assert_eq!(offset_of!(MpcReport, kkt_residual), 32);
        assert_eq!(offset_of!(MpcReport, max_constraint_violation), 40);
        assert_eq!(offset_of!(MpcReport, command_clamped), 48);
    }

    /// A heap block of the workspace's size and alignment, as a C caller's
    /// static buffer would be (u64 words: the alignment is 8).
    fn buffer() -> Box<[u64]> {
        assert_eq!(MPC_WORKSPACE_ALIGN, 8);
        std::vec![0u64; MPC_WORKSPACE_SIZE.div_ceil(8)].into_boxed_slice()
    }

    /// A small robot and a room-sized table with one wall at x = 6 m.
    fn robot() -> MpcRobot {
        let sphere = |link, along| MpcSphere {
            link,
            reserved: 0,
            offset: [along, 0.0, 1.0],
            radius: 0.4,
        };
        let mut spheres = [sphere(0, 0.0); MPC_MAX_SPHERES];
        spheres[1] = sphere(MPC_LINK_ARM, 0.5);
        spheres[2] = sphere(MPC_LINK_C_ARM, 1.0);
        MpcRobot {
            rail_origin: [1.0, 3.0],
            rail_angle: 0.0,
            arm_length: 1.0,
            c_arm_reach: 1.0,
            position_min: [0.0, -3.0, -3.0],
            position_max: [4.0, 3.0, 3.0],
            velocity_max: [0.3, 0.5, 0.5],
            acceleration_max: [0.5, 1.0, 1.0],
            jerk_max: [5.0, 10.0, 10.0],
            ee_velocity_max: [0.3, 0.3, 0.5],
            sample_time: 0.05,
            sphere_count: 3,
            reserved: 0,
            spheres,
        }
    }

    fn table() -> Vec<u8> {
        use crate::esdf::{EsdfHeader, HEADER_LEN, checksum};
        let header = EsdfHeader {
            dims: [45, 35, 3],
            origin: [-1.0, -1.0, 0.8],
            voxel_size: 0.2,
        };
        let mut out = std::vec![0u8; header.file_len().unwrap()];
        out[..HEADER_LEN].copy_from_slice(&header.encode());
        for i in 0..45 * 35 * 3 {
            let x = -1.0 + 0.2 * (i % 45) as f64;
            let at = HEADER_LEN + 4 * i;
            out[at..at + 4].copy_from_slice(&((6.0 - x) as f32).to_le_bytes());
        }
        let n = out.len();
        let crc = checksum(&out[..n - 4]);
        out[n - 4..].copy_from_slice(&crc.to_le_bytes());
        out
    }

    fn input(q: [f64; 3]) -> MpcCInput {
        MpcCInput {
            q,
            reference_velocity: [0.1, 0.0, 0.0],
            previous_command: [0.0; 3],
            command_before_previous: [0.0; 3],
        }
    }

    #[test]
    fn init_checks_pointers_size_alignment_and_data() {
        let mut ws = buffer();
        let p = ws.as_mut_ptr().cast::<core::ffi::c_void>();
        let robot = robot();
        let table = table();
        let init = |p, size, robot: &MpcRobot, table: &[u8]| unsafe {
            mpc_init(p, size, robot, table.as_ptr(), table.len())
        };
        assert_eq!(
            init(core::ptr::null_mut(), MPC_WORKSPACE_SIZE, &robot, &table),
            MPC_ERROR_NULL_POINTER
        );
        assert_eq!(
            init(p, MPC_WORKSPACE_SIZE - 1, &robot, &table),
            MPC_ERROR_WORKSPACE_TOO_SMALL
        );
        let misaligned = unsafe { p.cast::<u8>().add(1) }.cast();
        assert_eq!(
            init(misaligned, MPC_WORKSPACE_SIZE, &robot, &table),
            MPC_ERROR_WORKSPACE_MISALIGNED
        );
        let null_robot = unsafe {
            mpc_init(
                p,
                MPC_WORKSPACE_SIZE,
                core::ptr::null(),
                table.as_ptr(),
                table.len(),
            )
        };
        assert_eq!(null_robot, MPC_ERROR_NULL_POINTER);
        assert_eq!(
            init(p, MPC_WORKSPACE_SIZE, &robot, &table[..table.len() - 1]),
            MPC_ERROR_INVALID_ESDF
        );
        for broken in [
            MpcRobot {
                sphere_count: 0,
                ..robot
            },
            MpcRobot {
                sphere_count: 17,
                ..robot
            },
            MpcRobot {
                sample_time: f64::NAN,
                ..robot
            },
            MpcRobot {
                spheres: [MpcSphere {
                    link: 3,
                    ..robot.spheres[0]
                }; MPC_MAX_SPHERES],
                ..robot
            },
        ] {
            assert_eq!(
                init(p, MPC_WORKSPACE_SIZE, &broken, &table),
                MPC_ERROR_INVALID_ROBOT
            );
        }
        // A failed init leaves the workspace refused, not half-used.
        let mut command = [f64::NAN; 3];
        let status = unsafe { mpc_solve(p, &input([1.0, 0.0, 0.0]), command.as_mut_ptr()) };
        assert_eq!(status, MPC_ERROR_NOT_INITIALIZED);
        assert_eq!(command, [0.0; 3]);
        assert_eq!(init(p, MPC_WORKSPACE_SIZE, &robot, &table), MPC_OK);
    }

    #[test]
    fn solve_tracks_reports_and_falls_back_to_the_safe_command() {
        let mut ws = buffer();
        let p = ws.as_mut_ptr().cast::<core::ffi::c_void>();
        let robot = robot();
        let table = table();
        let status =
            unsafe { mpc_init(p, MPC_WORKSPACE_SIZE, &robot, table.as_ptr(), table.len()) };
        assert_eq!(status, MPC_OK);
        let mut report = MpcReport::failed(0, 0);
        assert_eq!(
            unsafe { mpc_last_report(p, &mut report) },
            MPC_ERROR_NO_REPORT
        );

        // With the arm and C-arm folded along the rail, ẋ is q1's rate alone;
        // after a few steps the command approaches the reference.
        let mut q = [1.0, 0.0, 0.0];
        let (mut previous, mut before) = ([0.0; 3], [0.0; 3]);
        for _ in 0..40 {
            let step = MpcCInput {
                previous_command: previous,
                command_before_previous: before,
                ..input(q)
            };
            let mut command = [f64::NAN; 3];
            assert_eq!(unsafe { mpc_solve(p, &step, command.as_mut_ptr()) }, MPC_OK);
            assert_eq!(unsafe { mpc_last_report(p, &mut report) }, MPC_OK);
            assert_eq!(report.result, MPC_OK);
            assert_ne!(report.solve_status, MPC_SOLVE_NOT_SOLVED);
            assert!(report.cost.is_finite());
            for (q, u) in q.iter_mut().zip(command) {
                *q += robot.sample_time * u;
            }
            (before, previous) = (previous, command);
        }
        assert!((previous[0] - 0.1).abs() < 1e-3, "{previous:?}");

        // Bad input: the safe command is the previous one slowed by a_max·Ts.
        let bad = MpcCInput {
            reference_velocity: [f64::NAN, 0.0, 0.0],
            previous_command: [0.1, 0.0, 0.0],
            ..input(q)
        };
        let mut command = [f64::NAN; 3];
        let status = unsafe { mpc_solve(p, &bad, command.as_mut_ptr()) };
        assert_eq!(status, MPC_ERROR_NON_FINITE_INPUT);
        assert!(
            (command[0] - (0.1 - 0.5 * 0.05)).abs() < 1e-12,
            "{command:?}"
        );
        assert_eq!(unsafe { mpc_last_report(p, &mut report) }, MPC_OK);
        assert_eq!(report.result, MPC_ERROR_NON_FINITE_INPUT);
        assert_eq!(report.solve_status, MPC_SOLVE_NOT_SOLVED);

        let outside = input([5.0, 0.0, 0.0]);
        let status = unsafe { mpc_solve(p, &outside, command.as_mut_ptr()) };
        assert_eq!(status, MPC_ERROR_STATE_OUTSIDE_LIMITS);
        assert_eq!(unsafe { mpc_last_report(p, &mut report) }, MPC_OK);
        assert_eq!(report.error_index, 0);

        let status = unsafe { mpc_solve(p, core::ptr::null(), command.as_mut_ptr()) };
        assert_eq!(status, MPC_ERROR_NULL_POINTER);
        assert_eq!(command, [0.0; 3]);
        let status = unsafe { mpc_solve(p, &outside, core::ptr::null_mut()) };
        assert_eq!(status, MPC_ERROR_NULL_POINTER);
    }

    /// A clock that advances 1 µs per reading of the counter behind `user`.
    unsafe extern "C" fn ticking(user: *mut core::ffi::c_void) -> u64 {
        // SAFETY: the test passes a pointer to its own u64.
        let now = unsafe { &mut *user.cast::<u64>() };
        *now += 1_000;
        *now
    }

    #[test]
    fn a_time_budget_with_the_callers_clock_bounds_the_solve() {
        let mut ws = buffer();
        let p = ws.as_mut_ptr().cast::<core::ffi::c_void>();
        let (robot, table) = (robot(), table());
        let status =
            unsafe { mpc_init(p, MPC_WORKSPACE_SIZE, &robot, table.as_ptr(), table.len()) };
        assert_eq!(status, MPC_OK);
        let mut now = 0u64;
        let user = (&raw mut now).cast::<core::ffi::c_void>();
        let mut report = MpcReport::failed(0, 0);
        let mut command = [f64::NAN; 3];
        let at_rest = input([1.0, 0.0, 0.0]);
        // No time at all: from rest the answer is to stay there.
        assert_eq!(
            unsafe { mpc_set_time_budget(p, 1, Some(ticking), user) },
            MPC_OK
        );
        assert_eq!(
            unsafe { mpc_solve(p, &at_rest, command.as_mut_ptr()) },
            MPC_OK
        );
        assert_eq!(unsafe { mpc_last_report(p, &mut report) }, MPC_OK);
        assert_eq!(report.solve_status, MPC_SOLVE_BUDGET_FALLBACK);
        assert_eq!(command, [0.0; 3]);
        assert!(now > 0, "the caller's clock was read");
        // Removed (a zero budget), the same solve moves the robot.
        assert_eq!(
            unsafe { mpc_set_time_budget(p, 0, Some(ticking), user) },
            MPC_OK
        );
        let readings = now;
        assert_eq!(
            unsafe { mpc_solve(p, &at_rest, command.as_mut_ptr()) },
            MPC_OK
        );
        assert_eq!(unsafe { mpc_last_report(p, &mut report) }, MPC_OK);
        assert_eq!(report.solve_status, MPC_SOLVE_CONVERGED);
        assert!(command[0] > 0.0, "{command:?}");
        assert_eq!(now, readings, "no clock without a budget");
        // A null clock removes it too; a null workspace is refused.
        assert_eq!(unsafe { mpc_set_time_budget(p, 1_000, None, user) }, MPC_OK);
        assert_eq!(
            unsafe { mpc_solve(p, &at_rest, command.as_mut_ptr()) },
            MPC_OK
        );
        assert_eq!(now, readings);
        assert_eq!(
            unsafe { mpc_set_time_budget(core::ptr::null_mut(), 1, Some(ticking), user) },
            MPC_ERROR_NULL_POINTER
        );
    }

    #[test]
    fn params_are_validated_not_clamped() {
        let mut ws = buffer();
        let p = ws.as_mut_ptr().cast::<core::ffi::c_void>();
        let (robot, table) = (robot(), table());
        let mut params = MpcCParams::from_params(&MpcParams::baseline());
        assert_eq!(
            unsafe { mpc_set_params(p, &params) },
            MPC_ERROR_NOT_INITIALIZED
        );
        let status =
            unsafe { mpc_init(p, MPC_WORKSPACE_SIZE, &robot, table.as_ptr(), table.len()) };
        assert_eq!(status, MPC_OK);
        assert_eq!(unsafe { mpc_paper_params(1, &mut params) }, MPC_OK);
        assert_eq!(params.to_params(), MpcParams::paper_tuned());
        assert_eq!(unsafe { mpc_set_params(p, &params) }, MPC_OK);
        for broken in [
            MpcCParams {
                prediction_horizon: 41,
                ..params
            },
            MpcCParams {
                control_horizon: 0,
                ..params
            },
            MpcCParams {
                barrier_scale: -1.0,
                ..params
            },
            MpcCParams {
                blending: f64::INFINITY,
                ..params
            },
        ] {
            assert_eq!(
                unsafe { mpc_set_params(p, &broken) },
                MPC_ERROR_INVALID_PARAMS
            );
        }
        let mut read = MpcCParams::from_params(&MpcParams::baseline());
        assert_eq!(unsafe { mpc_get_params(p, &mut read) }, MPC_OK);
        assert_eq!(read.to_params(), MpcParams::paper_tuned());
        assert_eq!(
            unsafe { mpc_set_params(p, core::ptr::null()) },
            MPC_ERROR_NULL_POINTER
        );
    }
}
