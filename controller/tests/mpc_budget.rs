//! The SQP's time budget on the synthetic room: where it stops a solve, what
//! it answers with, and how the next solve resumes.

// Per-joint loops index several arrays at once.
#![allow(clippy::needless_range_loop)]

mod mpc_support;

use std::cell::Cell;
use std::rc::Rc;

use controller::mpc::{
    MpcInput, MpcParams, MpcWorkspace, NoClock, SolveStatus, SolverSettings, SqpObserver,
    safe_command, solve, solve_with,
};
use controller::qp::{BuiltinQp, QpReport, QpWorkspace};
use mpc_support::*;

#[test]
fn time_budget_stops_before_the_next_iteration_would_exceed_it() {
    let robot = robot();
    let table = room_table();
    let problem = problem(&robot, &table, MpcParams::baseline());
    let mut ws = workspace();
    // One step after rest toward a far reference still needs several
    // iterations (at rest the first QP could stop at the budget too).
    let mut input = at_rest([3.0, 0.0, 0.0], [0.25, 0.1, 0.3]);
    let settings = SolverSettings {
        warm_start: false,
        ..SolverSettings::default()
    };
    let (u, _) = solve(&problem, &input, &settings, &mut *ws).unwrap();
    apply_command(&mut input, &robot, u);
    let (_, free) = solve(&problem, &input, &settings, &mut *ws).unwrap();
    assert!(free.sqp_iterations >= 3, "{free:?}");
    // One tick per reading outside the first QP: after two iterations,
    // elapsed 2 + mean 1 > 2.5.
    let budget = SolverSettings {
        time_budget_ns: Some(2_500),
        ..settings
    };
    let (u, report) = solve_first_qp_free(&problem, &input, &budget, &mut ws);
    assert_eq!(report.status, SolveStatus::TimeBudget);
    assert_eq!(report.sqp_iterations, 2);
    assert!(u.iter().all(|x| x.is_finite()));
}

/// Each SQP iteration's QP iterations.
#[derive(Default)]
struct QpIterations(Vec<u32>);

impl SqpObserver<N> for QpIterations {
    fn qp_solved(&mut self, _iteration: u32, _qp: &QpWorkspace<N>, report: &QpReport) {
        self.0.push(report.iterations);
    }
}

/// A clock whose readings cost nothing during the first QP of a solve,
/// as if it were instant, so that a budget binds in a later QP or before
/// a later SQP iteration (the first QP of a moving solve may stop at the
/// budget as well; other tests look at that). [`FirstQpMarker`] tells it
/// when the first QP runs.
struct FreeFirstQp {
    in_first_qp: Rc<Cell<bool>>,
    inner: Ticking,
}

impl controller::mpc::Clock for FreeFirstQp {
    fn now_ns(&mut self) -> u64 {
        if self.in_first_qp.get() {
            self.inner.now
        } else {
            self.inner.now_ns()
        }
    }
}

/// Marks the first QP of a solve for [`FreeFirstQp`].
struct FirstQpMarker(Rc<Cell<bool>>);

impl SqpObserver<N> for FirstQpMarker {
    fn qp_built(&mut self, iteration: u32, _qp: &QpWorkspace<N>) {
        if iteration == 0 {
            self.0.set(true);
        }
    }
    fn qp_solved(&mut self, iteration: u32, _qp: &QpWorkspace<N>, _report: &QpReport) {
        if iteration == 0 {
            self.0.set(false);
        }
    }
}

/// A solve timed by a per-microsecond [`Ticking`] clock that stands still
/// during the first QP.
fn solve_first_qp_free(
    problem: &controller::mpc::MpcProblem,
    input: &MpcInput,
    settings: &SolverSettings,
    ws: &mut MpcWorkspace<N>,
) -> ([f64; 3], controller::mpc::SolveReport) {
    let in_first_qp = Rc::new(Cell::new(false));
    let mut clock = FreeFirstQp {
        in_first_qp: Rc::clone(&in_first_qp),
        inner: Ticking::per_microsecond(),
    };
    solve_timed(
        problem,
        input,
        settings,
        ws,
        &mut clock,
        &mut FirstQpMarker(in_first_qp),
    )
}

/// A solve timed by `clock` with the built-in QP.
fn solve_ticking(
    problem: &controller::mpc::MpcProblem,
    input: &MpcInput,
    settings: &SolverSettings,
    ws: &mut MpcWorkspace<N>,
    clock: &mut Ticking,
) -> ([f64; 3], controller::mpc::SolveReport) {
    solve_timed(
        problem,
        input,
        settings,
        ws,
        clock,
        &mut controller::mpc::NoObserver,
    )
}

/// A solve with the built-in QP, timed by `clock` and watched by `observer`.
fn solve_timed(
    problem: &controller::mpc::MpcProblem,
    input: &MpcInput,
    settings: &SolverSettings,
    ws: &mut MpcWorkspace<N>,
    clock: &mut impl controller::mpc::Clock,
    observer: &mut impl SqpObserver<N>,
) -> ([f64; 3], controller::mpc::SolveReport) {
    solve_with(
        problem,
        input,
        settings,
        ws,
        &mut BuiltinQp,
        clock,
        observer,
    )
    .unwrap()
}

#[test]
fn a_budget_spent_in_the_first_qp_at_rest_keeps_the_robot_there_and_the_next_solve_resumes() {
    let robot = robot();
    let table = room_table();
    let problem = problem(&robot, &table, MpcParams::baseline());
    let input = at_rest([3.0, 0.0, 0.0], [0.25, 0.1, 0.3]);
    let settings = SolverSettings::default();
    let mut fresh = workspace();
    let mut free_qps = QpIterations::default();
    let (free_u, _) = solve_with(
        &problem,
        &input,
        &settings,
        &mut *fresh,
        &mut BuiltinQp,
        &mut NoClock,
        &mut free_qps,
    )
    .unwrap();
    assert!(free_qps.0[0] > 12, "{:?}", free_qps.0);
    // One tick per clock reading: the first QP stops after about 8
    // iterations (elapsed plus its mean iteration beyond 10 ticks).
    let mut ws = workspace();
    let budget = SolverSettings {
        time_budget_ns: Some(10_000),
        ..settings
    };
    let mut clock = Ticking::per_microsecond();
    let (u, report) = solve_ticking(&problem, &input, &budget, &mut ws, &mut clock);
    assert_eq!(report.status, SolveStatus::BudgetFallback);
    assert_eq!(u, [0.0; 3]);
    assert_eq!(report.sqp_iterations, 1);
    assert!(
        (1..free_qps.0[0]).contains(&report.qp_iterations),
        "{report:?}"
    );
    // Still at rest, so the same QP: resumed, it needs the iterations that
    // were left, and the solve ends where the uninterrupted one did.
    let mut resumed = QpIterations::default();
    let (again_u, again) = solve_with(
        &problem,
        &input,
        &settings,
        &mut *ws,
        &mut BuiltinQp,
        &mut NoClock,
        &mut resumed,
    )
    .unwrap();
    assert_eq!(again.status, SolveStatus::Converged);
    assert!(
        resumed.0[0] < free_qps.0[0],
        "{:?} vs {:?}",
        resumed.0,
        free_qps.0
    );
    for (a, b) in again_u.iter().zip(&free_u) {
        assert!((a - b).abs() <= 1e-7, "{again_u:?} vs {free_u:?}");
    }
}

#[test]
fn a_budget_that_runs_out_in_a_later_qp_answers_with_the_iterate_so_far() {
    let robot = robot();
    let table = room_table();
    let problem = problem(&robot, &table, MpcParams::baseline());
    // One step after rest, without a warm start: several QPs; the clock
    // stands still in the first, so the budget binds in the second.
    let mut input = at_rest([3.0, 0.0, 0.0], [0.25, 0.1, 0.3]);
    let settings = SolverSettings {
        warm_start: false,
        ..SolverSettings::default()
    };
    let mut ws = workspace();
    let (u, _) = solve(&problem, &input, &settings, &mut *ws).unwrap();
    apply_command(&mut input, &robot, u);
    let mut qps = QpIterations::default();
    solve_with(
        &problem,
        &input,
        &settings,
        &mut *ws,
        &mut BuiltinQp,
        &mut NoClock,
        &mut qps,
    )
    .unwrap();
    assert!(qps.0.len() >= 2 && qps.0[1] > 1, "{:?}", qps.0);
    let one_step = SolverSettings {
        max_sqp_iterations: 1,
        ..settings
    };
    let (after_one_step, _) = solve(&problem, &input, &one_step, &mut *ws).unwrap();
    // One tick per reading outside the first QP: the SQP's check before
    // its second iteration passes (elapsed 1 + mean 1 ≤ 5); the second QP
    // starts at 3, runs one active-set iteration (4 + 1 ≤ 5) and stops
    // before the next (the mean since its start is 2: 4 + 2 > 5).
    let budget = SolverSettings {
        time_budget_ns: Some(5_000),
        ..settings
    };
    let (u, report) = solve_first_qp_free(&problem, &input, &budget, &mut ws);
    assert_eq!(report.status, SolveStatus::TimeBudget);
    assert_eq!(report.sqp_iterations, 2);
    assert_eq!(report.qp_iterations, qps.0[0] + 1);
    assert_eq!(u, after_one_step);
}

#[test]
fn moving_a_budget_fallback_follows_the_last_plan_one_sample_then_brakes() {
    let robot = robot();
    let table = room_table();
    let problem = problem(&robot, &table, MpcParams::baseline());
    let mut ws = workspace();
    let mut input = at_rest([3.0, 0.0, 0.0], [0.25, 0.1, 0.3]);
    for _ in 0..3 {
        let (u, _) = solve(&problem, &input, &SolverSettings::default(), &mut *ws).unwrap();
        apply_command(&mut input, &robot, u);
    }
    // No time at all: every clock reading is past the budget.
    let budget = SolverSettings {
        time_budget_ns: Some(1),
        ..SolverSettings::default()
    };
    let mut clock = Ticking::per_microsecond();
    let plan = ws.last_solution().to_vec();
    let (u, report) = solve_ticking(&problem, &input, &budget, &mut ws, &mut clock);
    // The stored plan one sample on (inside the hard limits already).
    assert_eq!(report.status, SolveStatus::BudgetFallback);
    assert_eq!(report.qp_iterations, 0);
    for (a, b) in u.iter().zip(&plan[1]) {
        assert!((a - b).abs() <= 1e-12, "{u:?} vs {:?}", plan[1]);
    }
    apply_command(&mut input, &robot, u);
    // Never that plan twice in a row: from then on the robot brakes, one
    // acceleration step per sample, and every solve stays within the
    // budget's reach (no QP iteration at all).
    let mut speed = u;
    for sample in 1..14 {
        let (u, report) = solve_ticking(&problem, &input, &budget, &mut ws, &mut clock);
        assert_eq!(
            report.status,
            SolveStatus::BudgetFallback,
            "sample {sample}"
        );
        assert_eq!(report.qp_iterations, 0, "sample {sample}");
        let expected = safe_command(&robot, &speed);
        for (a, b) in u.iter().zip(&expected) {
            assert!(
                (a - b).abs() <= 1e-12,
                "sample {sample}: {u:?} vs {expected:?}"
            );
        }
        speed = u;
        apply_command(&mut input, &robot, u);
    }
    // Twelve steps stop any joint from the velocity box's edge.
    assert_eq!(speed, [0.0; 3]);
}

#[test]
fn moving_without_a_plan_a_stopped_or_failed_first_qp_brakes() {
    let robot = robot();
    let table = room_table();
    let problem = problem(&robot, &table, MpcParams::baseline());
    let mut ws = workspace();
    // A restart while moving: a reset workspace and a command history at
    // speed, one acceleration step apart.
    let previous = [0.2, -0.4, 0.35];
    let mut before = previous;
    before[1] += 0.03;
    let input = MpcInput {
        q: [3.0, 0.0, 0.0],
        reference_velocity: [-0.1, 0.1, -0.2],
        previous_command: previous,
        command_before_previous: before,
    };
    let budget = SolverSettings {
        time_budget_ns: Some(1),
        ..SolverSettings::default()
    };
    ws.reset();
    let mut clock = Ticking::per_microsecond();
    let (u, report) = solve_ticking(&problem, &input, &budget, &mut ws, &mut clock);
    assert_eq!(report.status, SolveStatus::BudgetFallback);
    assert_eq!(report.qp_iterations, 0);
    assert_eq!(u, safe_command(&robot, &previous));
    // The stored plan is the whole braking plan: hard-feasible, at rest at
    // its end.
    let plan = ws.last_solution();
    let limits = &robot.limits;
    let mut last = previous;
    for uk in plan {
        for i in 0..3 {
            let step = limits.acceleration_max[i] * robot.sample_time;
            assert!(uk[i].abs() <= limits.velocity_max[i]);
            assert!((uk[i] - last[i]).abs() <= step + 1e-12, "{plan:?}");
        }
        last = *uk;
    }
    assert_eq!(plan[plan.len() - 1], [0.0; 3], "{plan:?}");
    // Without the budget the same restart solves.
    ws.reset();
    let (_, free) = solve(&problem, &input, &SolverSettings::default(), &mut *ws).unwrap();
    assert_eq!(free.status, SolveStatus::Converged, "{free:?}");
    // A first QP that fails there (one active-set iteration allowed) brakes
    // too, instead of holding the previous command.
    ws.reset();
    let starved = SolverSettings {
        max_qp_iterations: 1,
        ..SolverSettings::default()
    };
    let (u, failed) = solve(&problem, &input, &starved, &mut *ws).unwrap();
    assert!(
        matches!(failed.status, SolveStatus::QpFailure(_)),
        "{failed:?}"
    );
    assert_eq!(u, safe_command(&robot, &previous));
    // At rest it holds the robot there, as before.
    ws.reset();
    let rest = at_rest([3.0, 0.0, 0.0], [-0.1, 0.1, -0.2]);
    let (u, failed) = solve(&problem, &rest, &starved, &mut *ws).unwrap();
    assert!(
        matches!(failed.status, SolveStatus::QpFailure(_)),
        "{failed:?}"
    );
    assert_eq!(u, [0.0; 3]);
}
