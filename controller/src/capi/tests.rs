//! Checks of the C ABI against its header, its layout and its documented
//! behaviour.

extern crate std;

use core::mem::offset_of;
use std::boxed::Box;
use std::string::String;
use std::vec::Vec;

use super::*;
use core::mem::MaybeUninit;

use crate::mpc::{MpcParams, SolverSettings};

/// The header next to this crate, read at compile time so that a stale
/// header fails this test.
const HEADER: &str = include_str!("../../include/mpc_controller.h");

#[test]
fn the_documented_workspace_use_is_its_size() {
    let used = std::format!("{} bytes", size_of::<CWorkspace>());
    let docs = include_str!("types.rs");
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

    assert_eq!(size_of::<MpcCSolverTuning>(), 48);
    assert_eq!(offset_of!(MpcCSolverTuning, max_sqp_iterations), 0);
    assert_eq!(offset_of!(MpcCSolverTuning, max_qp_iterations), 4);
    assert_eq!(offset_of!(MpcCSolverTuning, barrier_offset), 8);
    assert_eq!(offset_of!(MpcCSolverTuning, soft_penalty), 16);
    assert_eq!(offset_of!(MpcCSolverTuning, regularization), 24);
    assert_eq!(offset_of!(MpcCSolverTuning, qp_tolerance), 32);
    assert_eq!(offset_of!(MpcCSolverTuning, kkt_tolerance), 40);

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

/// A workspace initialized for [`robot`] and [`table`], with the table it
/// borrows (keep both alive while the workspace is used).
fn initialized() -> (Box<[u64]>, Vec<u8>) {
    let mut ws = buffer();
    let p = ws.as_mut_ptr().cast::<core::ffi::c_void>();
    let (robot, table) = (robot(), table());
    let status = unsafe { mpc_init(p, MPC_WORKSPACE_SIZE, &robot, table.as_ptr(), table.len()) };
    assert_eq!(status, MPC_OK);
    (ws, table)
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
    let (mut ws, _table) = initialized();
    let p = ws.as_mut_ptr().cast::<core::ffi::c_void>();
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
            *q += robot().sample_time * u;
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
    let (mut ws, _table) = initialized();
    let p = ws.as_mut_ptr().cast::<core::ffi::c_void>();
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
fn moving_from_a_fresh_workspace_a_budget_with_no_time_brakes() {
    let (mut ws, _table) = initialized();
    let p = ws.as_mut_ptr().cast::<core::ffi::c_void>();
    let mut now = 0u64;
    let user = (&raw mut now).cast::<core::ffi::c_void>();
    assert_eq!(
        unsafe { mpc_set_time_budget(p, 1, Some(ticking), user) },
        MPC_OK
    );
    // A controller started while the robot moves: no stored plan.
    let moving = MpcCInput {
        previous_command: [0.2, -0.4, 0.35],
        command_before_previous: [0.2, -0.4, 0.35],
        ..input([1.0, 0.0, 0.0])
    };
    let mut command = [f64::NAN; 3];
    assert_eq!(
        unsafe { mpc_solve(p, &moving, command.as_mut_ptr()) },
        MPC_OK
    );
    let mut report = MpcReport::failed(0, 0);
    assert_eq!(unsafe { mpc_last_report(p, &mut report) }, MPC_OK);
    assert_eq!(report.solve_status, MPC_SOLVE_BUDGET_FALLBACK);
    assert_eq!(report.qp_iterations, 0);
    // One acceleration step slower per joint (0.025 m/s, 0.05 rad/s).
    let expected = [0.175, -0.35, 0.3];
    for (got, want) in command.iter().zip(expected) {
        assert!((got - want).abs() < 1e-12, "{command:?}");
    }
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
    let status = unsafe { mpc_init(p, MPC_WORKSPACE_SIZE, &robot, table.as_ptr(), table.len()) };
    assert_eq!(status, MPC_OK);
    assert_eq!(unsafe { mpc_paper_params(1, &mut params) }, MPC_OK);
    assert_eq!(params.to_params(0.0), MpcParams::paper_tuned());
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
    assert_eq!(read.to_params(0.0), MpcParams::paper_tuned());
    assert_eq!(
        unsafe { mpc_set_params(p, core::ptr::null()) },
        MPC_ERROR_NULL_POINTER
    );
}

#[test]
fn solver_tuning_is_validated_kept_by_set_params_and_changes_the_solve() {
    let mut ws = buffer();
    let p = ws.as_mut_ptr().cast::<core::ffi::c_void>();
    let (robot, table) = (robot(), table());
    let mut defaults =
        MpcCSolverTuning::from_parts(&MpcParams::baseline(), &SolverSettings::default());
    assert_eq!(
        unsafe { mpc_set_solver_tuning(p, &defaults) },
        MPC_ERROR_NOT_INITIALIZED
    );
    assert_eq!(unsafe { mpc_default_solver_tuning(&mut defaults) }, MPC_OK);
    assert_eq!(
        defaults.max_sqp_iterations,
        SolverSettings::default().max_sqp_iterations
    );
    assert_eq!(defaults.barrier_offset, 0.0);
    let status = unsafe { mpc_init(p, MPC_WORKSPACE_SIZE, &robot, table.as_ptr(), table.len()) };
    assert_eq!(status, MPC_OK);
    let mut read = defaults;
    assert_eq!(unsafe { mpc_get_solver_tuning(p, &mut read) }, MPC_OK);
    assert_eq!(read, defaults, "mpc_init sets the defaults");
    for broken in [
        MpcCSolverTuning {
            max_sqp_iterations: 0,
            ..defaults
        },
        MpcCSolverTuning {
            max_qp_iterations: 0,
            ..defaults
        },
        MpcCSolverTuning {
            barrier_offset: f64::NAN,
            ..defaults
        },
        MpcCSolverTuning {
            barrier_offset: 1.5,
            ..defaults
        },
        MpcCSolverTuning {
            soft_penalty: 0.0,
            ..defaults
        },
        MpcCSolverTuning {
            regularization: -1e-9,
            ..defaults
        },
        MpcCSolverTuning {
            qp_tolerance: f64::INFINITY,
            ..defaults
        },
        MpcCSolverTuning {
            kkt_tolerance: -1.0,
            ..defaults
        },
    ] {
        assert_eq!(
            unsafe { mpc_set_solver_tuning(p, &broken) },
            MPC_ERROR_INVALID_PARAMS,
            "{broken:?}"
        );
        assert_eq!(unsafe { mpc_get_solver_tuning(p, &mut read) }, MPC_OK);
        assert_eq!(read, defaults, "a refused tuning leaves the old one");
    }
    let tuned = MpcCSolverTuning {
        max_sqp_iterations: 1,
        barrier_offset: 0.1,
        soft_penalty: 1e3,
        ..defaults
    };
    assert_eq!(unsafe { mpc_set_solver_tuning(p, &tuned) }, MPC_OK);
    // Setting ξ keeps the barrier offset.
    let mut params = MpcCParams::from_params(&MpcParams::baseline());
    assert_eq!(unsafe { mpc_set_params(p, &params) }, MPC_OK);
    assert_eq!(unsafe { mpc_get_solver_tuning(p, &mut read) }, MPC_OK);
    assert_eq!(read, tuned);
    assert_eq!(unsafe { mpc_get_params(p, &mut params) }, MPC_OK);
    assert_eq!(
        params.to_params(0.1),
        MpcParams {
            barrier_offset: 0.1,
            ..MpcParams::baseline()
        }
    );
    // One SQP iteration from rest cannot converge a moving reference.
    let input = MpcCInput {
        q: [0.0, 0.3, 0.2],
        reference_velocity: [0.1, 0.05, 0.0],
        previous_command: [0.0; 3],
        command_before_previous: [0.0; 3],
    };
    let mut command = [0.0; 3];
    assert_eq!(
        unsafe { mpc_solve(p, &input, command.as_mut_ptr()) },
        MPC_OK
    );
    let mut report = MaybeUninit::<MpcReport>::uninit();
    assert_eq!(unsafe { mpc_last_report(p, report.as_mut_ptr()) }, MPC_OK);
    let report = unsafe { report.assume_init() };
    assert_eq!(report.sqp_iterations, 1);
    assert_eq!(
        unsafe { mpc_set_solver_tuning(p, core::ptr::null()) },
        MPC_ERROR_NULL_POINTER
    );
    assert_eq!(
        unsafe { mpc_default_solver_tuning(core::ptr::null_mut()) },
        MPC_ERROR_NULL_POINTER
    );
}
